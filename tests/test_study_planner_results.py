import pytest

from keylfd.execution.planning import DEFAULT_PLANNER
from keylfd.study.trials.monitoring import Execution
from keylfd.study.trials.planner_results import add_beyond_figures, add_planner_results
from keylfd.study.trials.trial import TrialBatch

RAN = {"executed": 1.0, "n_keyframes": 4.0, "pose_error_x_m": 0.0, "pose_error_y_m": 0.0,
       "pose_error_yaw_deg": 0.0}


def _ex(teacher, trial, success, lid):
    return Execution(teacher, "close_box", trial, 1 + trial % 3, success, -10.0, (-5.0,),
                     {**RAN, "lid_angle_deg": lid, "box_shift_m": 0.0, "box_tilt_deg": 0.0,
                      "box_max_tilt_deg": 0.0})


def test_planner_blocks_rates_and_causes():
    batches = []
    for t, wins in (("T1", (True, False)), ("T2", (False, False))):
        b = TrialBatch(t, "close_box")
        b.by_planner = {"alg1": [_ex(t, k, False, 80.0) for k in range(2)],
                        DEFAULT_PLANNER: [_ex(t, k, w, 1.0 if w else 80.0) for k, w in enumerate(wins)]}
        b.executions = list(b.by_planner["alg1"])
        batches.append(b)
    results = {"skills": {"close_box": {"executions": [e.as_dict() for b in batches for e in b.executions]}}}
    add_planner_results(results, batches)
    entry = results["skills"]["close_box"]
    assert entry["execution_planner"] == {"alg1": 0.0, DEFAULT_PLANNER: 0.25}
    assert entry["execution_by_planner"][DEFAULT_PLANNER]["per_teacher"]["T1"] == \
        {"successes": 1, "trials": 2, "rate": 0.5}
    assert entry["failure_causes"][DEFAULT_PLANNER]["overall"] == {"lid not closed": 3}
    assert entry["failure_causes"]["alg1"]["per_teacher"]["T2"] == {"lid not closed": 2}
    rows = entry["execution_by_planner"][DEFAULT_PLANNER]["executions"]
    assert [r["failure_cause"] for r in rows] == [None, "lid not closed", "lid not closed", "lid not closed"]
    assert all(e["failure_cause"] == "lid not closed" for e in entry["executions"])


def test_beyond_figures_for_the_summary():
    results = {"skills": {"pour": {}, "close_box": {}},
               "beyond": {"settings": {"tries": 3},
                          "retry": {"pour": {"overall": {"success_within_k": 0.75,
                                                         "success_by_tries": [0.5, 0.625, 0.75],
                                                         "judge": {"precision": 1.0}}}},
                          "improvement": {"skills": {"pour": {"overall": {"before": {"rate": 0.5},
                                                                          "after": {"rate": 0.625},
                                                                          "by_round": [{"round": 0}],
                                                                          "judge": {"recall": 0.5}}}}}}}
    add_beyond_figures(results)
    got = results["skills"]["pour"]["planned_beyond"]
    assert got == {"planner": DEFAULT_PLANNER, "tries": 3, "retry": 0.75,
                   "retry_by_tries": [0.5, 0.625, 0.75], "retry_judge": {"precision": 1.0},
                   "improvement": {"before": 0.5, "after": pytest.approx(0.625)},
                   "improvement_by_round": [{"round": 0}], "improvement_judge": {"recall": 0.5}}
    assert "planned_beyond" not in results["skills"]["close_box"]
