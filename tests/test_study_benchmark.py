import os

import numpy as np
import pytest

os.environ.setdefault("MUJOCO_GL", "egl")

from sklearn.metrics import roc_auc_score  # noqa: E402

from keylfd.study.trials.benchmark import (NUDGE, RUNS_PER_FAILURE, STREAM_AHEAD, VARIANTS,  # noqa: E402
                                           BenchmarkRun, benchmark_items, roc_auc, run_benchmark_item,
                                           score_benchmark, variant_keyframes)
from keylfd.study.report.summary import build_summary, summary_lines  # noqa: E402


def test_items_are_balanced_by_intent_and_seeded_by_identity():
    items = benchmark_items(["close_box", "pour"], seed=0)
    for skill, near_miss in (("close_box", "nudged"), ("pour", "rim")):
        mine = [i for i in items if i[0] == skill]
        failures = [v for v in VARIANTS[skill] if v != "expert"]
        assert near_miss in failures and len(failures) == 4
        assert len(mine) == 3 * 2 * RUNS_PER_FAILURE * len(failures) == 48
        for pose in (1, 2, 3):
            at = [i[3] for i in mine if i[1] == pose]
            assert at.count("expert") == len(at) // 2 == 8
            assert all(at.count(v) == RUNS_PER_FAILURE for v in failures)
    assert len({i[4] for i in items}) == len(items)
    assert benchmark_items(["pour"], seed=0) == [i for i in items if i[0] == "pour"]
    for skill, variants in VARIANTS.items():
        for v in variants:
            kf = variant_keyframes(skill, v)
            assert kf.ndim == 2 and kf.shape[1] == 7 and np.isfinite(kf).all()


def test_near_misses_are_the_expert_changed_at_its_end():
    from keylfd.sim.scenes import close_box, pour

    expert, nudged = variant_keyframes("close_box", "expert"), variant_keyframes("close_box", "nudged")
    np.testing.assert_array_equal(nudged[:len(expert)], expert)  # the lid closed as the expert does
    back = nudged[len(expert):] + np.r_[close_box.object_offset(), np.zeros(4)]  # box coordinates
    assert np.all(back[1:, 2] < 0.1) and np.all(back[:, 0] < -close_box.SIZE[0] / 2 + NUDGE)  # low, behind
    assert back[2, 0] - back[1, 0] > NUDGE  # the push, from clear of the wall to NUDGE past it
    expert, rim = variant_keyframes("pour", "expert"), variant_keyframes("pour", "rim")
    np.testing.assert_allclose(rim[:, 3:], expert[:, 3:])
    # moved along the bowl's y, where the opening turns (yaw 90 deg): stream onto the far rim
    shift = pour.BOWL_SIZE[0] / 2 - STREAM_AHEAD
    np.testing.assert_allclose(rim[:, :3] - expert[:, :3], np.tile([0.0, shift, 0.0], (len(rim), 1)),
                               atol=1e-12)


def test_near_misses_are_failures_by_physics_close_to_success():
    """nudged: lid shut, box upright, moved past the 3 cm allowance; rim: some beans in the bowl, too few."""
    from keylfd.sim.scenes import close_box, pour

    items = {(i[0], i[1], i[3]): i for i in benchmark_items(["close_box", "pour"], seed=0)}
    box = run_benchmark_item(items[("close_box", 1, "nudged")])
    q = box.quantities
    assert not box.success
    assert q["lid_angle_deg"] < close_box.CLOSED_DEG and q["box_tilt_deg"] < close_box.MAX_TILT_DEG
    assert close_box.MAX_SHIFT <= q["box_shift_m"] <= 2 * NUDGE
    beans = run_benchmark_item(items[("pour", 1, "rim")])
    assert not beans.success and 0.1 < beans.quantities["fraction_in_bowl"] < pour.SUCCESS_FRACTION


def test_labels_come_from_physics_expert_pours_and_an_upright_cup_does_not():
    items = {}
    for i in benchmark_items(["pour"], seed=0):
        items.setdefault((i[1], i[3]), i)  # the first run of each variant at each pose
    expert = run_benchmark_item(items[(1, "expert")])
    upright = run_benchmark_item(items[(1, "no_tilt")])
    assert expert.success and expert.quantities["fraction_in_bowl"] > 0.5
    assert not upright.success and upright.quantities["beans_in_cup"] == upright.quantities["beans_total"]
    for run in (expert, upright):  # observed as a Table-3 trial: one goal vector per observed keyframe
        assert run.observations.shape[1] == 43 and len(run.observations) >= 1


class Constant:
    """A stand-in goal model: log-likelihood = a fixed function of the observations."""

    def __init__(self, offset):
        self.offset = offset

    judge = None

    def monitor(self, obs):
        class Verdict:
            log_likelihood = float(obs[:, 0].sum()) + self.offset
            monitor = "paper"
        return Verdict()


class Judged(Constant):
    """A stand-in skill with a judge: margin = the mean of feature 1 minus 0.5 (accepted when >= 0)."""

    judge = object()

    def monitor(self, obs):
        margin = float(obs[:, 1].mean()) - 0.5
        ll = float(obs[:, 0].sum()) + self.offset

        class Verdict:
            log_likelihood = ll
            monitor = "judge"
        Verdict.margin = margin
        Verdict.success = margin >= 0
        return Verdict()


def test_scores_auc_against_sklearn_and_accuracy_by_hand():
    rng = np.random.default_rng(0)
    runs = [BenchmarkRun("pour", 1, k, "expert" if k % 2 else "no_tilt", bool(k % 3),
                         rng.normal(size=(2, 43)) + (k % 3)) for k in range(12)]
    runs.append(BenchmarkRun("pour", 2, 12, "beside", False, np.zeros((0, 43))))  # never observed: -inf
    out = score_benchmark(runs, {"A": Judged(0.0), "B": Judged(-600.0), "C": Constant(0.0)}, {"A": 1.0})
    labels = np.array([r.success for r in runs])
    margin = np.array([r.observations[:, 1].mean() - 0.5 if len(r.observations) else -np.inf for r in runs])
    for name, off in (("A", 0.0), ("B", -600.0), ("C", 0.0)):
        ll = np.array([r.observations[:, 0].sum() + off if len(r.observations) else -np.inf for r in runs])
        finite = np.where(np.isfinite(ll), ll, -1e300)
        paper = out["per_teacher"][name]["paper_monitor"]
        assert paper["auc"] == pytest.approx(roc_auc_score(labels, finite))
        n_obs = np.array([max(len(r.observations), 1) for r in runs])
        assert paper["auc_per_keyframe"] == pytest.approx(roc_auc_score(labels, finite / n_obs))
        acc = out["per_teacher"][name]["accuracy"]
        assert acc["paper"] == pytest.approx(np.mean((ll >= -500.0) == labels))
        tau_c = 1.0 if name == "A" else -500.0
        assert acc["sequence_calibrated"] == pytest.approx(np.mean((ll >= tau_c) == labels))
        if name == "C":  # no judge: nothing accepted, no judge AUC
            assert out["per_teacher"][name]["auc"] is None
            assert acc["calibrated"] == pytest.approx(np.mean(~labels))
        else:  # the judge's AUC is that of its margin, its accuracy that of its verdicts
            assert out["per_teacher"][name]["auc"] == pytest.approx(
                roc_auc_score(labels, np.where(np.isfinite(margin), margin, -1e300)))
            assert acc["calibrated"] == pytest.approx(np.mean((margin >= 0) == labels))
    assert out["median_auc"] == pytest.approx(np.median([out["per_teacher"][t]["auc"] for t in "AB"]))
    assert out["paper_monitor"]["median_auc"] == pytest.approx(
        np.median([out["per_teacher"][t]["paper_monitor"]["auc"] for t in "ABC"]))
    assert out["accuracy"]["paper"] == pytest.approx(np.mean([out["per_teacher"][t]["accuracy"]["paper"]
                                                              for t in "ABC"]))
    assert out["n_success"] + out["n_failure"] == 13 and out["n_unobserved"] == 1
    assert out["executions"][-1]["log_likelihood"] == {"A": None, "B": None, "C": None}
    assert out["executions"][-1]["judge_margin"] == {"A": None, "B": None, "C": None}
    assert roc_auc([1.0, 2.0], [True, True]) is None
    assert roc_auc([1.0, 1.0], [True, False]) == 0.5


def test_summary_takes_the_headline_figures_as_fractions():
    entry = {"execution": {"overall": {"rate": 0.4}},
             "monitoring": {"paper": {"overall": {"accuracy": 0.5, "baseline": 0.6}},
                            "calibrated": {"overall": {"accuracy": 0.7, "baseline": 0.6}}},
             "table2a": {"all": {"average": {"paper": 0.1, "calibrated": 0.9}}},
             "table2b": {"all": {"average": {"paper": 0.2, "calibrated": 0.8}}},
             "monitoring_benchmark": {"median_auc": 0.75, "accuracy": {"paper": 0.55, "calibrated": 0.65},
                                      "paper_monitor": {"median_auc": 0.3}},
             "judge": {"per_teacher": {"T1": {"features": ["mean_b", "centroid_z"]}}},
             "execution_planner": {"alg1": 0.4, "coverage": 0.6},
             "planned_beyond": {"retry": 0.7, "retry_by_tries": [0.5, 0.6, 0.7],
                                "retry_judge": {"precision": 0.9},
                                "improvement": {"before": 0.6, "after": 0.8}}}
    results = {"skills": {"pour": entry, "close_box": {k: v for k, v in entry.items()
                                                       if k not in ("monitoring_benchmark",
                                                                    "planned_beyond")}},
               "beyond": {"early_stop": {"pour": {"overall": {"detected_early_rate": 0.25,
                                                              "false_alarm_rate": 0.1}}}}}
    s = build_summary(results)
    assert s["pour"] == {"execution": 0.4, "monitoring": {"paper": 0.5, "calibrated": 0.7, "baseline": 0.6},
                         "monitoring_benchmark": {"median_auc": 0.75, "paper": 0.55, "calibrated": 0.65,
                                                  "paper_monitor": {"median_auc": 0.3}},
                         "judge": {"features": {"T1": ["mean_b", "centroid_z"]}},
                         "table2a_all": {"paper": 0.1, "calibrated": 0.9},
                         "table2b_all": {"paper": 0.2, "calibrated": 0.8},
                         "execution_planner": {"alg1": 0.4, "coverage": 0.6},
                         "early_stop": {"caught_before_end": 0.25, "false_alarms": 0.1},
                         "retry": 0.7, "retry_by_tries": [0.5, 0.6, 0.7], "retry_precision": 0.9,
                         "improvement": {"before": 0.6, "after": 0.8}}
    assert s["close_box"]["monitoring_benchmark"] == {"median_auc": None, "paper": None, "calibrated": None,
                                                      "paper_monitor": {"median_auc": None}}
    assert s["close_box"]["judge"] == {"features": {"T1": ["mean_b", "centroid_z"]}}
    assert "early_stop" not in s["close_box"] and "retry" not in s["close_box"]
    lines = summary_lines(s)
    assert len(lines) == 2 and "median AUC 0.75" in lines[0] and "55.0 %" in lines[0]
    assert "60.0 % within 2" in lines[0] and "right for 90.0 %" in lines[0]
