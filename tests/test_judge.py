import itertools

import numpy as np
import pytest
from scipy.stats import multivariate_normal

from keylfd.data.synthetic import synthetic_demoset, synthetic_observations
from keylfd.errors import DataError, FormatError, InvalidChoiceError
from keylfd.heldout import MarginRule
from keylfd.hmm.features import FeatureSelection
from keylfd.hmm import GaussianHMM
from keylfd.monitoring.judge import (CHANGE_THRESHOLD, GoalJudge, JudgeRule, change_score, course_score,
                                    end_score, reestimate_chain)
from keylfd.monitoring.monitor import EarlyMonitor, Monitor, monitor


def _small_model():
    pi = np.array([0.6, 0.3, 0.1])
    T = np.array([[0.5, 0.4, 0.1], [0.1, 0.6, 0.3], [0.2, 0.2, 0.6]])
    zeta = np.array([0.1, 0.3, 0.6])
    means = np.array([[0.0, 0.0], [2.0, 1.0], [4.0, -1.0]])
    covars = np.array([np.eye(2) * v for v in (0.5, 1.0, 0.7)])
    return GaussianHMM.from_params(pi, T, zeta, means, covars)


def _brute_first_last(model, x):
    """P(s_1 = i | X) and P(s_T = i | X) by enumerating every state path (with the terminal term)."""
    n = model.n_states
    logb = model.log_emission(x)
    first, last = np.zeros(n), np.zeros(n)
    for path in itertools.product(range(n), repeat=len(x)):
        p = model.startprob_[path[0]] * np.exp(logb[0, path[0]])
        for t in range(1, len(x)):
            p *= model.transmat_[path[t - 1], path[t]] * np.exp(logb[t, path[t]])
        p *= model.endprob_[path[-1]]
        first[path[0]] += p
        last[path[-1]] += p
    return first / first.sum(), last / last.sum()


def test_unfloored_chain_is_the_posterior_of_first_and_last_states_by_brute_force():
    model = _small_model()
    rng = np.random.default_rng(0)
    seqs = [rng.normal(size=(k, 2)) * 2 + 1 for k in (2, 3, 4)]
    out = reestimate_chain(model, seqs)
    posts = [_brute_first_last(model, x) for x in seqs]
    np.testing.assert_allclose(out.startprob_, np.mean([p[0] for p in posts], axis=0), atol=1e-12)
    np.testing.assert_allclose(out.endprob_, np.mean([p[1] for p in posts], axis=0), atol=1e-12)
    np.testing.assert_array_equal(out.transmat_, model.transmat_)
    np.testing.assert_array_equal(model.startprob_, [0.6, 0.3, 0.1])  # the original is untouched


def test_end_and_course_scores_against_scipy_and_the_forward_score():
    model = _small_model()
    x = np.array([[0.1, 0.2], [1.8, 0.9], [3.5, -0.5]])
    dens = [multivariate_normal(model.means_[i], model.covars_[i]).pdf(x[-1]) for i in range(3)]
    assert end_score(model, x) == pytest.approx(np.log(np.dot(model.endprob_, dens)), rel=1e-10)
    assert course_score(model, x) == pytest.approx(model.score(x) / 3, rel=1e-12)
    ratio = np.dot(model.endprob_, dens) / np.dot(model.startprob_, dens)
    assert change_score(model, x) == pytest.approx(np.log(ratio), rel=1e-10)


def test_an_object_left_as_it_started_fails_the_change_part_however_wide_the_end_states():
    # Demonstrations whose last keyframes spread over their start: the end part's held-out threshold
    # is low, the change part still asks for the end states to explain the last observation better.
    rng = np.random.default_rng(4)
    demos = []
    for k in range(9):
        start = rng.normal(0.0, 0.3, size=2)
        end = rng.normal([3.0, 3.0], 1.5 if k % 3 else 0.3, size=2)
        demos.append(np.vstack([start, (start + end) / 2, end]))
    j = GoalJudge.fit(demos, restarts=3, random_state=0,
                      rule=JudgeRule(selection=FeatureSelection(max_features=2)))
    s0 = demos[0][0]
    unchanged = j.parts(np.vstack([s0, (s0 + [3.0, 3.0]) / 2, s0 + 0.05]))  # went there, came back
    assert unchanged["change"].score < CHANGE_THRESHOLD and not j.accepts(unchanged)
    done = j.parts(np.vstack([s0, (s0 + [3.0, 3.0]) / 2, [3.0, 3.0]]))
    assert done["change"].passed and j.accepts(done)


@pytest.fixture(scope="module")
def judge():
    goals = synthetic_demoset(seed=0).goal_sequences(include_goal_only=True)
    return GoalJudge.fit(goals, restarts=2, random_state=0), goals


def test_judge_accepts_successes_and_rejects_failures_it_never_saw(judge):
    j, _ = judge
    for seed in range(5):
        ok = j.parts(synthetic_observations(True, seed=100 + seed))
        bad = j.parts(synthetic_observations(False, seed=100 + seed))
        assert j.accepts(ok), ok
        assert not j.accepts(bad) and not bad["end"].passed, bad


def test_thresholds_come_from_the_held_out_scores_by_the_margin_rule(judge):
    j, goals = judge
    ev = j.evidence
    assert ev["n_folds"] == len(goals) and ev["n_unscored"] == 0
    assert j.end == pytest.approx(MarginRule().threshold(np.array(ev["end_scores"])))
    assert j.course == pytest.approx(MarginRule().threshold(np.array(ev["course_scores"])))
    assert j.end < min(ev["end_scores"]) and j.progress is not None
    assert len(j.features.indices) <= JudgeRule().selection.max_features
    assert j.model.n_features_ == len(j.features.indices)


def test_verdict_reports_both_parts_and_which_failed(judge):
    j, goals = judge
    model = GaussianHMM(2, random_state=0).fit(goals)
    bad = synthetic_observations(False, seed=3)
    v = monitor(model, bad, -500.0, j)
    assert v.monitor == "judge" and set(v.parts) == {"end", "course", "change"}
    assert not v.success and "end" in v.failed_parts and v.margin < 0
    assert v.paper_success == (v.log_likelihood >= -500.0)
    d = v.as_dict()
    assert d["monitor"] == "judge" and d["failed_parts"] == list(v.failed_parts)
    paper = monitor(model, bad, -500.0)
    assert paper.monitor == "paper" and not paper.parts and paper.log_likelihood == v.log_likelihood


def test_online_monitor_and_early_monitor_agree_with_the_offline_judge(judge):
    j, goals = judge
    model = GaussianHMM(2, random_state=0).fit(goals)
    q = synthetic_observations(True, seed=7)
    online = Monitor(model, judge=j)
    for row in q:
        online.update(row)
    offline = monitor(model, q, judge=j)
    assert online.finish().success == offline.success
    assert online.finish().parts["end"].score == pytest.approx(offline.parts["end"].score)
    early = EarlyMonitor(model, judge=j)
    alarms = [early.check(row) for row in q]
    np.testing.assert_allclose([a.running for a in alarms], j.running(q))
    assert [a.threshold for a in alarms] == [j.progress.at(k) for k in range(len(q))]
    with pytest.raises(DataError, match="progress"):
        EarlyMonitor(model)


def test_round_trip_and_damaged_files(judge):
    j, _ = judge
    again = GoalJudge.from_saved(j.as_dict(), j.arrays())
    q = synthetic_observations(False, seed=1)
    assert again.parts(q) == j.parts(q) and again.features == j.features
    broken = dict(j.as_dict(), end=float("nan"))
    with pytest.raises(FormatError, match="judge"):
        GoalJudge.from_saved(broken, j.arrays())
    with pytest.raises(FormatError, match="judge"):
        GoalJudge.from_saved({k: v for k, v in j.as_dict().items() if k != "features"}, j.arrays())


def test_too_few_demonstrations_and_bad_rules():
    with pytest.raises(DataError, match="at least 3"):
        GoalJudge.fit([np.zeros((2, 3)), np.ones((2, 3))])
    with pytest.raises(InvalidChoiceError, match="judge part"):
        JudgeRule(parts=("end", "outcome"))
    rule = JudgeRule(floor=True, parts=("end",), inner_restarts=2)
    assert JudgeRule.from_dict(rule.as_dict()) == rule


def test_a_remembered_judge_is_the_one_fitted_and_a_fresh_copy(judge):
    from keylfd import tally

    j, goals = judge
    with tally.remembering(), tally.isolated() as t:
        first = GoalJudge.fit(goals, restarts=2, random_state=0)
        second = GoalJudge.fit(goals, restarts=2, random_state=0)
        other = GoalJudge.fit(goals, restarts=2, random_state=1)  # another seed: fitted
    # the module fixture fitted it outside remembering: remembered, not answered there
    assert t.calls["goal_judge_reused"] == 2 and t.calls["goal_judge"] == 1
    for k in (first, second):
        assert k is not j and k.model is not j.model
        assert (k.end, k.course, k.evidence) == (j.end, j.course, j.evidence)
        assert all(v.tobytes() == j.arrays()[n].tobytes() for n, v in k.arrays().items())
    first.evidence["n_folds"] = -1  # changing one copy changes no other
    assert second.evidence["n_folds"] == j.evidence["n_folds"] and other is not first
