"""The pre-condition check's rule on synthetic HMM data (keylfd.monitoring.precondition)."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.special import logsumexp
from scipy.stats import multivariate_normal

from keylfd.errors import DataError
from keylfd.hmm import GaussianHMM, select_bic
from keylfd.ridge import with_goal_ridge
from keylfd.monitoring.monitor import start_score
from keylfd.monitoring.precondition import PreconditionCheck, goal_score, separating_threshold, start_score_of

pytestmark = pytest.mark.filterwarnings("ignore::RuntimeWarning")

D = 3
MEANS = np.array([[0.0, 0.0, 0.0], [4.0, 0.0, 2.0], [8.0, 1.0, 4.0]])  # start, middle, goal
SPREAD = 0.5


def _generator() -> GaussianHMM:
    return GaussianHMM.from_params(
        startprob=np.array([1.0, 0.0, 0.0]),
        transmat=np.array([[0.0, 1.0, 0.0], [0.0, 0.0, 1.0], [0.0, 0.0, 1.0]]),
        endprob=np.array([0.0, 0.0, 1.0]), means=MEANS, covars=np.tile(np.eye(D) * SPREAD**2, (3, 1, 1)))


def _demos(n: int, seed: int = 0) -> list[np.ndarray]:
    gen = _generator()
    rng = np.random.default_rng(seed)
    return [gen.sample(random_state=rng, path=np.array([0, 1, 2]))[0] for _ in range(n)]


def test_start_observations_accepted_far_and_goal_ones_rejected():
    demos = _demos(9)
    check = PreconditionCheck.fit(demos, restarts=2, random_state=0, versus_goal=True)
    model, _ = select_bic(demos, restarts=2, random_state=1, **with_goal_ridge(demos, {}))
    rng = np.random.default_rng(5)
    fresh = MEANS[0] + SPREAD * rng.standard_normal((40, D))
    accepted = [check.check(model, q)[0] for q in fresh]
    assert np.mean(accepted) >= 0.9, accepted
    far = MEANS[0] + np.array([30.0, -30.0, 30.0])
    ok, score, threshold = check.check(model, far)
    assert not ok and score < threshold
    # A scene already at the goal (the last state's region) is not a start.
    at_goal = MEANS[2] + SPREAD * rng.standard_normal((20, D))
    assert not any(check.check(model, q)[0] for q in at_goal)
    assert not check.fallback and check.n_folds == 9 and len(check.scores) == 9
    assert len(check.start_ratios) == len(check.end_ratios) == 9
    # Held-out first keyframes sit above the threshold (min - margin), last keyframes below the ratio's.
    assert min(check.scores) - check.threshold >= check.abs_margin
    assert min(check.start_ratios) >= check.ratio_threshold > max(check.end_ratios)


def test_scores_match_brute_force_mixtures():
    gen = _generator()
    q = np.array([0.3, -0.2, 0.1])
    dens = [multivariate_normal.logpdf(q, gen.means_[i], gen.covars_[i]) for i in range(3)]
    with np.errstate(divide="ignore"):
        expected_start = logsumexp(np.log(gen.startprob_) + dens)
        expected_goal = logsumexp(np.log(gen.endprob_) + dens)
    assert start_score_of(gen, q) == pytest.approx(expected_start, abs=1e-9)
    assert start_score_of(gen, q) == pytest.approx(start_score(gen, q), abs=1e-9)
    assert goal_score(gen, q) == pytest.approx(expected_goal, abs=1e-9)
    sub = [0, 2]
    marg = logsumexp([np.log(p) + multivariate_normal.logpdf(q[sub], gen.means_[i][sub],
                                                             gen.covars_[i][np.ix_(sub, sub)])
                      for i, p in enumerate(gen.startprob_) if p > 0])
    assert start_score_of(gen, q, sub) == pytest.approx(marg, abs=1e-9)


def test_ratio_rejects_a_goal_look_that_a_catch_all_start_state_explains():
    """A broad state that some demonstrations start in and all end in: the start score alone accepts
    a goal-like observation; the start-versus-goal ratio (analytically log 0.2 / 1) rejects it."""
    model = GaussianHMM.from_params(
        startprob=np.array([0.8, 0.2]), transmat=np.array([[0.0, 1.0], [0.0, 1.0]]),
        endprob=np.array([0.0, 1.0]),
        means=np.array([[0.0, 0.0], [10.0, 10.0]]), covars=np.array([np.eye(2) * 0.01, np.eye(2) * 25.0]))
    goal_like = np.array([10.0, 10.0])
    plain = PreconditionCheck(threshold=-20.0)
    both = PreconditionCheck(threshold=-20.0, ratio_threshold=0.0)
    assert plain.check(model, goal_like)[0]
    assert both.ratio(model, goal_like) == pytest.approx(np.log(0.2), abs=1e-6)
    assert not both.check(model, goal_like)[0]
    assert both.check(model, np.zeros(2))[0]


def test_last_keyframes_are_made_first_like_by_zeroing_relative_features():
    # Feature 1 is "relative to the first keyframe": 0 in every first keyframe, 1 in the last ones.
    demos = [np.array([[0.0, 0.0, 0.0], [5.0, 1.0, 5.0]])
             + 0.3 * np.random.default_rng(i).standard_normal((2, 3)) for i in range(8)]
    for d in demos:
        d[0, 1] = 0.0
    check = PreconditionCheck.fit(demos, restarts=2, random_state=0, versus_goal=True, relative=[1])
    model, _ = select_bic(demos, restarts=2, random_state=0, **with_goal_ridge(demos, {}))
    done = np.array([5.0, 0.0, 5.0])  # a goal-state scene seen as a first keyframe
    assert not check.check(model, done)[0]
    with pytest.raises(DataError):
        PreconditionCheck.fit(demos, restarts=1, versus_goal=True, relative=[3])


def test_separating_threshold_analytic():
    assert separating_threshold(np.array([3.0, 4.0]), np.array([0.0, 1.0])) == pytest.approx(2.0)
    # Overlap: the best balanced accuracy (3/4) is reached at 1 (between 0 and 2) and at 4.5
    # (between 3 and 6); the wider gap wins.
    t = separating_threshold(np.array([2.0, 6.0]), np.array([0.0, 3.0]))
    assert t == pytest.approx(4.5)
    assert separating_threshold(np.array([np.inf, 1.0]), np.array([-np.inf, 0.0])) == pytest.approx(0.5)
    with pytest.raises(DataError):
        separating_threshold(np.array([]), np.array([1.0]))


def test_few_demonstrations_fall_back_to_in_sample_and_say_so():
    demos = _demos(2, seed=3)
    check = PreconditionCheck.fit(demos, restarts=2, random_state=0, versus_goal=True)
    assert check.fallback and check.n_folds == 0 and len(check.scores) == 2
    model, _ = select_bic(demos, restarts=2, random_state=0, **with_goal_ridge(demos, {}))
    assert np.isfinite(check.threshold)
    assert not check.check(model, MEANS[0] + 40.0)[0]
    assert check.as_dict()["fallback"] is True
    with pytest.raises(DataError, match="at least 2"):
        PreconditionCheck.fit(demos[:1], restarts=1)


def test_bad_input_is_a_data_error():
    demos = _demos(4)
    model, _ = select_bic(demos, restarts=1, random_state=0, **with_goal_ridge(demos, {}))
    check = PreconditionCheck.fit(demos, restarts=1, random_state=0)
    with pytest.raises(DataError):
        check.check(model, np.array([np.nan, 0.0, 0.0]))
    with pytest.raises(DataError):
        check.check(model, np.zeros(4))
    with pytest.raises(DataError):
        PreconditionCheck.fit(demos, restarts=1, rel_margin=-1.0)
    with pytest.raises(DataError):
        PreconditionCheck.fit(demos, restarts=1, features=[5])
    with pytest.raises(DataError):
        PreconditionCheck(threshold=0.0, features=(7,)).check(model, np.zeros(3))
    with pytest.raises(DataError):
        PreconditionCheck(threshold=float("nan"))
    first = PreconditionCheck.fit(demos, restarts=1, random_state=3)
    assert first == PreconditionCheck.fit(demos, restarts=1, random_state=3)
