"""Cross-validation analyses, thresholds and robot-trial statistics of the study (keylfd.study)."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from keylfd.data.demonstration import Demonstration, DemoSet
from keylfd.errors import DataError, InvalidChoiceError
from keylfd.study.crossval import folds
from keylfd.study.crossval import thresholds
from keylfd.study.crossval.analysis import (cross_validate, one_vs_rest, teacher_calibrations,
                                            within_teacher_loo)
from keylfd.study.trials.monitoring import Execution, monitoring_stats
from keylfd.ridge import choose_ridge
from keylfd.study.crossval.thresholds import CalibrationRule, calibrate_threshold, fit_model, score
from keylfd.config import LearnConfig
from keylfd.data.synthetic import synthetic_demoset

RESTARTS = 2


def teacher(seed: int, name: str, skill: str = "close_box", shift: float = 0.0, n_k: int = 6, n_g: int = 3,
            outlier: int | None = None) -> list[Demonstration]:
    """One synthetic teacher; ``shift`` moves every goal feature (and positions by shift cm) away from the
    rest;
    ``outlier`` shifts that one demonstration's goals by 30."""
    out = []
    for j, d in enumerate(synthetic_demoset(n_kinesthetic=n_k, n_goal_only=n_g, seed=seed)):
        goals = d.goals() + shift + (30.0 if j == outlier else 0.0)
        actions = None
        if d.kind == "kinesthetic":
            actions = d.actions().copy()
            actions[:, :3] += shift * 0.01
        out.append(Demonstration.from_arrays(goals, actions, kind=d.kind, teacher=name, skill=skill))
    return out


@pytest.fixture(scope="module")
def far_results():
    ds = DemoSet(teacher(1, "a") + teacher(2, "b") + teacher(3, "far", shift=30.0))
    return cross_validate(ds, restarts=RESTARTS, seed=0, n_jobs=2)["close_box"]


def test_far_teacher_is_not_recognised_between_teachers(far_results):
    agg, one = far_results["aggregate"], far_results["table2a"]
    for variant in ("all", "reduced", "action"):
        for rule in ("paper", "calibrated"):
            # the goal judge's held-out thresholds reject the odd demonstration of a teacher like a
            # (a new sample falls below the lowest of n held-out ones about once in n + 1)
            same = 1.0 if rule == "paper" or variant == "action" else 0.75
            assert agg[variant]["per_teacher"]["far"][rule] == 0.0
            assert agg[variant]["per_teacher"]["a"][rule] >= same
            assert agg[variant]["per_teacher"]["b"][rule] >= same
    for variant in ("all", "reduced"):
        per = one[variant]["per_teacher"]
        for rule in ("paper", "calibrated"):
            same = 1.0 if rule == "paper" else 0.75
            assert per["far"][rule] == 0.0  # the far teacher's model recognises nobody else
            assert per["a"]["per_test_teacher"]["far"][rule] == 0.0
            assert per["a"]["per_test_teacher"]["b"][rule] >= same
            # pooled over the other teachers' demonstrations: b's recognised ones and none of far's
            b = per["a"]["per_test_teacher"]["b"]
            assert per["a"][rule] == pytest.approx(b[rule] * b["n_test"] / per["a"]["n_test"])
            assert one[variant]["average"][rule] == pytest.approx(np.mean([per[t][rule] for t in per]))
    assert one["all"]["per_teacher"]["a"]["n_test"] == 18
    assert one["reduced"]["per_teacher"]["a"]["n_test"] == 12
    assert agg["action"]["per_teacher"]["a"]["n_train"] == 12  # kinesthetic demonstrations of b and far


def test_accuracies_match_the_fold_scores(far_results):
    for analysis, summary in far_results.items():
        for variant, v in summary.items():
            for t, row in v["per_teacher"].items():
                tests = [(s["log_likelihood"], f["thresholds"], s["recognised"]) for f in v["folds"]
                         if f["teacher"] == t for s in f["tests"]]
                for rule in ("paper", "calibrated"):
                    ok = [rec[rule] for _, _, rec in tests]
                    assert row[rule] == pytest.approx(sum(ok) / len(ok)), (analysis, variant, t, rule)
                    if th_is_tau := all(not isinstance(th[rule], str) for _, th, _ in tests):
                        # a log tau (paper; calibrated action folds): recognised = log-likelihood >= tau
                        assert ok == [ll is not None and ll >= th[rule] for ll, th, _ in tests]
                    # tau_c of a goal fold is its goal judge (keylfd.monitoring.judge)
                    assert th_is_tau or (rule == "calibrated" and variant != "action")
    json.dumps(far_results, allow_nan=False)


def test_identical_teachers_are_fully_recognised():
    ds = DemoSet(teacher(1, "a", n_k=4, n_g=2) + teacher(1, "b", n_k=4, n_g=2) + teacher(1, "c", n_k=4,
                                                                                         n_g=2))
    r = cross_validate(ds, ("aggregate", "table2a"), restarts=RESTARTS, seed=3, n_jobs=2)["close_box"]
    for analysis in ("aggregate", "table2a"):
        for variant, v in r[analysis].items():
            for rule in ("paper", "calibrated"):
                assert v["average"][rule] == 1.0, (analysis, variant, rule)


def test_within_teacher_loo_rejects_the_outlier_demonstration():
    ds = DemoSet(teacher(4, "a", outlier=0))
    r = within_teacher_loo(ds, restarts=RESTARTS, seed=1, n_jobs=2)["close_box"]
    folds_all = r["all"]["folds"]
    assert len(folds_all) == 9 and all(f["n_train"] == 8 for f in folds_all)
    assert len(r["reduced"]["folds"]) == 6 and all(f["n_train"] == 5 for f in r["reduced"]["folds"])
    for variant in ("all", "reduced"):
        (held,) = [f for f in r[variant]["folds"] if f["tests"][0]["index"] == 0]
        assert held["tests"][0]["recognised"] == {"paper": False, "calibrated": False}
        for rule in ("paper", "calibrated"):
            assert r[variant]["per_teacher"]["a"][rule] <= 1 - 1 / len(r[variant]["folds"])
    # every demonstration is held out exactly once
    assert sorted(f["tests"][0]["index"] for f in folds_all) == list(range(9))


def test_n_jobs_does_not_change_results():
    ds = DemoSet(teacher(5, "a", n_k=4, n_g=2) + teacher(6, "b", n_k=4, n_g=2))
    one = cross_validate(ds, ("table2a", "table2b"), restarts=RESTARTS, seed=7, n_jobs=1)
    two = cross_validate(ds, ("table2a", "table2b"), restarts=RESTARTS, seed=7, n_jobs=2)
    assert json.dumps(one, sort_keys=True) == json.dumps(two, sort_keys=True)
    other = cross_validate(ds, ("table2a",), restarts=RESTARTS, seed=8, n_jobs=1)
    assert json.dumps(other["close_box"]["table2a"]) != json.dumps(one["close_box"]["table2a"])


def test_calibration_only_sees_the_training_set(monkeypatch):
    ds = DemoSet(teacher(5, "a", n_k=4, n_g=2) + teacher(6, "b", n_k=4, n_g=2))
    index_of = {}
    for i, d in enumerate(ds):
        index_of[d.goals().tobytes()] = i
        if d.kind == "kinesthetic":
            index_of[d.actions().tobytes()] = i
    current: dict = {}
    calls = []
    run_fold, calibrate, fit_judge = folds.run_fold, thresholds.calibrate_threshold, LearnConfig.fit_judge

    def spy_run(task, config):
        current["task"] = task
        return run_fold(task, config)

    def check(seqs):
        task = current["task"]
        seen = {index_of[np.asarray(s).tobytes()] for s in seqs}
        tested = {i for i, _, _ in task.test_ids}
        calls.append((task.analysis, task.variant, seen, tested))
        assert seen.isdisjoint(tested)
        assert seen == {index_of[np.asarray(s).tobytes()] for s in task.train}

    def spy_calibrate(seqs, *args, **kwargs):
        check(seqs)
        return calibrate(seqs, *args, **kwargs)

    # the goal folds' tau_c: the judge, from the training set only
    def spy_judge(self, seqs, *args, **kwargs):
        check(seqs)
        return fit_judge(self, seqs, *args, **kwargs)

    monkeypatch.setattr(folds, "run_fold", spy_run)
    monkeypatch.setattr(thresholds, "calibrate_threshold", spy_calibrate)
    monkeypatch.setattr(LearnConfig, "fit_judge", spy_judge)
    cross_validate(ds, restarts=1, seed=0, n_jobs=1)
    assert {c[0] for c in calls} == {"aggregate", "table2a", "table2b"}
    assert {c[1] for c in calls} == {"all", "reduced", "action"}
    teacher_of = {i: d.teacher for i, d in enumerate(ds)}
    for analysis, variant, seen, tested in calls:
        if analysis == "table2b":  # the rest of the teacher's demonstrations, the left-out one excluded
            (left,) = tested
            same = {i for i, d in enumerate(ds) if d.teacher == teacher_of[left]
                    and (variant == "all" or d.kind == "kinesthetic")}
            assert seen == same - {left}


def test_calibrated_threshold_does_not_depend_on_the_test_teachers():
    a = teacher(5, "a", n_k=4, n_g=2)
    near = one_vs_rest(DemoSet(a + teacher(6, "b", n_k=4, n_g=2)), restarts=RESTARTS, seed=2, n_jobs=1)
    far = one_vs_rest(DemoSet(a + teacher(6, "b", n_k=4, n_g=2, shift=30.0)), restarts=RESTARTS, seed=2,
                      n_jobs=1)
    for variant in ("all", "reduced"):
        th_near = near["close_box"][variant]["per_teacher"]["a"]["thresholds"]
        th_far = far["close_box"][variant]["per_teacher"]["a"]["thresholds"]
        assert th_near == th_far
        (judge_near,) = [f["judge"] for f in near["close_box"][variant]["folds"] if f["teacher"] == "a"]
        (judge_far,) = [f["judge"] for f in far["close_box"][variant]["folds"] if f["teacher"] == "a"]
        assert judge_near == judge_far  # the same features and thresholds
        # b like a: most of b's demonstrations accepted (held-out thresholds, see above); b far: none
        assert near["close_box"][variant]["per_teacher"]["a"]["calibrated"] >= 0.6
        assert far["close_box"][variant]["per_teacher"]["a"]["calibrated"] == 0.0


def test_calibrate_threshold_is_min_of_leave_one_out_minus_margin():
    seqs = [d.goals() for d in synthetic_demoset(n_kinesthetic=3, n_goal_only=2, seed=9)]
    rule = CalibrationRule(max_folds=10, rel_margin=0.5, abs_margin=1.0)
    cal = calibrate_threshold(seqs, "goal", restarts=1, random_state=11, rule=rule)
    assert cal.n_folds == 5 and not cal.fallback
    # brute force: refit leaving each demonstration out with the seeds the rule documents and the goal
    # ridge chosen once from all the training demonstrations (that of the model being calibrated)
    seeds = [int(c.generate_state(1)[0]) for c in np.random.SeedSequence(11).spawn(6)[1:]]
    ridge = choose_ridge(seqs).ridge
    loo = [score(fit_model([s for j, s in enumerate(seqs) if j != i], "goal", 1, seeds[i], reg_covar=ridge),
                 seqs[i], "goal") for i in range(5)]
    assert cal.scores == pytest.approx(loo)
    expected = min(loo) - max(1.0, 0.5 * (np.median(loo) - min(loo)))
    assert cal.threshold == pytest.approx(expected)
    assert all(s >= cal.threshold for s in cal.scores)
    few = calibrate_threshold(seqs[:2], "goal", restarts=1)
    assert few.fallback and few.threshold == -500.0
    actions = synthetic_demoset(n_kinesthetic=2, n_goal_only=0, seed=9).action_sequences()
    assert calibrate_threshold(actions, "action", restarts=1).threshold == -1000.0


def test_teacher_calibrations_per_teacher_and_skill():
    ds = DemoSet(teacher(5, "a", n_k=3, n_g=1) + teacher(6, "b", skill="pour", n_k=3, n_g=1))
    cal = teacher_calibrations(ds, restarts=1, seed=0, n_jobs=2)
    assert set(cal) == {"close_box", "pour"}
    assert set(cal["close_box"]) == {"a"} and set(cal["pour"]) == {"b"}
    assert len(cal["close_box"]["a"].scores) == 4 and math.isfinite(cal["close_box"]["a"].threshold)


def test_bad_inputs_are_rejected():
    ds = DemoSet(teacher(5, "a", n_k=3, n_g=1))
    with pytest.raises(InvalidChoiceError):
        cross_validate(ds, ("table9",))
    with pytest.raises(DataError, match="at least 2 teachers"):
        cross_validate(ds, ("table2a",), restarts=1)
    unnamed = DemoSet([Demonstration.from_arrays(d.goals(), kind="goal_only") for d in synthetic_demoset(2,
                                                                                                         0)])
    with pytest.raises(DataError, match="teacher and a skill"):
        cross_validate(unnamed, ("table2b",))
    with pytest.raises(InvalidChoiceError):
        cross_validate(ds, ("table2b",), skills=["juggle"])


def _ex(teacher, trial, success, ll):
    return Execution(teacher, "close_box", trial, trial % 3, success, ll, (ll,), {"lid_angle": 0.1})


def test_monitoring_stats_on_a_hand_made_list():
    execs = [_ex("a", 0, True, -100.0), _ex("a", 1, True, -600.0), _ex("a", 2, False, -700.0),
             _ex("a", 3, False, -400.0), _ex("b", 0, True, -10.0), _ex("b", 1, True, -20.0),
             _ex("b", 2, True, -math.inf)]
    stats = monitoring_stats(execs, {"paper": -500.0, "calibrated": {("a", "close_box"): -650.0,
                                                                     ("b", "close_box"): -15.0}})
    s = stats["close_box"]
    assert s["execution"]["per_teacher"]["a"] == {"successes": 2, "trials": 4, "rate": 0.5}
    assert s["execution"]["per_teacher"]["b"] == {"successes": 3, "trials": 3, "rate": 1.0}
    assert s["execution"]["overall"] == {"successes": 5, "trials": 7, "rate": 5 / 7}
    pa = s["monitoring"]["paper"]["per_teacher"]
    assert {k: pa["a"][k] for k in ("tp", "tn", "fp", "fn")} == {"tp": 1, "tn": 1, "fp": 1, "fn": 1}
    assert pa["a"]["accuracy"] == 0.5 and pa["a"]["baseline"] == 0.5
    assert {k: pa["b"][k] for k in ("tp", "tn", "fp", "fn")} == {"tp": 2, "tn": 0, "fp": 0, "fn": 1}
    ca = s["monitoring"]["calibrated"]["per_teacher"]
    assert {k: ca["a"][k] for k in ("tp", "tn", "fp", "fn")} == {"tp": 2, "tn": 1, "fp": 1, "fn": 0}
    assert ca["a"]["accuracy"] == 0.75 and ca["a"]["threshold"] == -650.0
    assert {k: ca["b"][k] for k in ("tp", "tn", "fp", "fn")} == {"tp": 1, "tn": 0, "fp": 0, "fn": 2}
    overall = s["monitoring"]["paper"]["overall"]
    assert (overall["tp"], overall["tn"], overall["fp"], overall["fn"]) == (3, 1, 1, 2)
    assert overall["accuracy"] == pytest.approx(4 / 7) and overall["baseline"] == pytest.approx(5 / 7)
    assert s["executions"][6]["log_likelihood"] is None and s["executions"][6]["judged"]["paper"] is False
    json.dumps(stats, allow_nan=False)


def test_executions_are_validated():
    with pytest.raises(DataError, match="log_likelihood"):
        _ex("a", 0, True, math.nan)
    with pytest.raises(DataError, match="quantity"):
        Execution("a", "s", 0, 0, True, -1.0, (), {"lid": "open"})
    with pytest.raises(DataError, match="no threshold for teacher 'b'"):
        monitoring_stats([_ex("b", 0, True, -1.0)], {"paper": -500.0, "calibrated": {("a",
                                                                                      "close_box"): 0.0}})
    pose = Execution("a", "s", 0, np.array([0, 0, 0, 1, 0, 0, 0.0]), True, -1.0)
    assert pose.as_dict()["pose"] == [0, 0, 0, 1, 0, 0, 0]
