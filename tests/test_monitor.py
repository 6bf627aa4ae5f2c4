import numpy as np
import pytest

from keylfd.errors import DataError
from keylfd.hmm import GaussianHMM
from keylfd.monitoring.monitor import GOAL_THRESHOLD, Monitor, Verdict, monitor


def model(seed=0, d=3, n=3, endprob=True):
    rng = np.random.default_rng(seed)
    t = rng.random((n, n)) + np.eye(n)
    a = rng.normal(size=(n, d, d))
    covars = a @ a.transpose(0, 2, 1) + np.eye(d)
    zeta = rng.random(n) + 0.1
    return GaussianHMM.from_params(
        startprob=np.full(n, 1 / n), transmat=t / t.sum(1, keepdims=True),
        endprob=zeta / zeta.sum() if endprob else None, means=rng.normal(size=(n, d)) * 3, covars=covars)


@pytest.mark.parametrize("seed", range(5))
def test_online_equals_offline(seed):
    m = model(seed)
    q = np.random.default_rng(seed + 100).normal(size=(6, 3)) * 2
    offline = monitor(m, q, threshold=-20.0)
    online = Monitor(m, threshold=-20.0)
    running = [online.update(x) for x in q]
    verdict = online.finish()
    assert verdict.log_likelihood == pytest.approx(offline.log_likelihood, abs=1e-9)
    np.testing.assert_allclose(running, offline.running, atol=1e-9)
    assert verdict.success == offline.success
    assert offline.log_likelihood == pytest.approx(m.score(q), abs=1e-12)


def test_running_has_no_terminal_term_and_final_has():
    m = model(1)
    q = np.random.default_rng(5).normal(size=(4, 3))
    v = monitor(m, q)
    no_term = model(1, endprob=False)
    # The running value at the last keyframe is the plain forward likelihood.
    assert v.running[-1] == pytest.approx(no_term.score(q), abs=1e-9)
    assert v.log_likelihood < v.running[-1]


def test_threshold_decides():
    m = model(2)
    q = np.random.default_rng(6).normal(size=(3, 3))
    ll = m.score(q)
    assert monitor(m, q, threshold=ll - 1e-6).success
    assert not monitor(m, q, threshold=ll + 1e-6).success
    v = monitor(m, q)
    assert v.threshold == GOAL_THRESHOLD
    assert isinstance(v, Verdict) and v.margin == pytest.approx(v.log_likelihood - v.threshold)


def test_bad_observations():
    m = model(3)
    with pytest.raises(DataError, match=r"shape \(p, 3\)"):
        monitor(m, np.zeros((2, 4)))
    with pytest.raises(DataError, match="keyframe 1"):
        monitor(m, np.array([[0, 0, 0], [0, np.nan, 0.0]]))
    with pytest.raises(DataError, match="p >= 1"):
        monitor(m, np.zeros((0, 3)))
    with pytest.raises(DataError, match="NaN"):
        monitor(m, np.zeros((2, 3)), threshold=float("nan"))
    online = Monitor(m)
    with pytest.raises(DataError, match="no observation"):
        online.finish()
    online.update(np.zeros(3))
    online.reset()
    assert online.n_observations == 0


def test_running_scores_match_monitor():
    m = model(4)
    q = np.random.default_rng(7).normal(size=(5, 3))
    from keylfd.monitoring.monitor import running_scores

    np.testing.assert_allclose(running_scores(m, q), monitor(m, q).running)


def test_progress_threshold_rule_and_early_alarm():
    from keylfd.monitoring.monitor import EarlyMonitor, ProgressThreshold, running_scores

    runs = [np.array([-1.0, -3.0, -6.0]), np.array([-2.0, -4.0]), np.array([-1.5, -5.0, -7.0, -9.0])]
    pt = ProgressThreshold.from_running(runs, rel_margin=0.5, abs_margin=1.0)
    # k=0: min -2, median -1.5 -> margin max(1, 0.25) = 1 -> -3; k=1: min -5, median -4 -> -6;
    # k=2: min -7, median -6.5 -> -8; k=3 has one demonstration only: the k=2 threshold carries on.
    assert pt.thresholds == (-3.0, -6.0, -8.0)
    assert pt.support == (3, 3, 2)
    assert pt.at(10) == -8.0
    m = model(5)
    good = m.sample(random_state=1, max_len=4)[0]
    flat = ProgressThreshold((-1e9,))
    mon = EarlyMonitor(m, flat, threshold=-1e9)
    assert not any(mon.check(x).failed for x in good)
    strict = ProgressThreshold((float(running_scores(m, good[:1])[0]) + 1.0,))
    alarm = EarlyMonitor(m, strict).check(good[0])
    assert alarm.failed and alarm.keyframe == 0
    with pytest.raises(DataError):
        ProgressThreshold.from_running([np.array([-1.0])])


def test_start_score_prefers_start_states():
    from keylfd.monitoring.monitor import start_score

    covars = np.tile(np.eye(2) * 0.01, (2, 1, 1))
    m = GaussianHMM.from_params(startprob=np.array([1.0, 0.0]), transmat=np.array([[0.0, 1.0], [0.0, 1.0]]),
                                endprob=np.array([0.0, 1.0]), means=np.array([[0.0, 0.0], [1.0, 1.0]]),
                                covars=covars)
    assert start_score(m, np.array([0.0, 0.0])) > start_score(m, np.array([1.0, 1.0])) + 20
    with pytest.raises(DataError):
        start_score(m, np.zeros((2, 2)))
