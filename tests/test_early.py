import numpy as np
import pytest

from keylfd.execution.planning import retry_plans
from keylfd.monitoring.progress import fit_progress_threshold, heldout_running
from keylfd.errors import DataError
from keylfd.hmm import select_bic
from keylfd.monitoring.monitor import EarlyMonitor, running_scores
from keylfd.ridge import choose_ridge
from keylfd.skill import Skill
from keylfd.data.synthetic import synthetic_demoset, synthetic_observations


def three_step_sequences(n=6, seed=0):
    rng = np.random.default_rng(seed)
    centres = np.array([[0.0, 0.0], [5.0, 0.0], [5.0, 5.0]])
    return [centres + rng.normal(scale=0.3, size=centres.shape) for _ in range(n)]


def test_heldout_running_is_leave_one_out_fit_on_the_others():
    seqs = three_step_sequences(4)
    runs = heldout_running(seqs, restarts=2, random_state=3)
    assert [r.shape for r in runs] == [(3,)] * 4
    # Independent recomputation of fold 2 (leave-one-out when n <= max_folds: fold j holds sequence j),
    # with the goal ridge chosen from all the sequences, as the monitored model has it.
    ridge = choose_ridge(seqs).ridge
    child = np.random.SeedSequence(3).spawn(5)[3]
    model, _ = select_bic([s for i, s in enumerate(seqs) if i != 2], restarts=2,
                          random_state=int(child.generate_state(1)[0]), reg_covar=ridge)
    np.testing.assert_allclose(runs[2], running_scores(model, seqs[2]), rtol=1e-12)
    fixed = heldout_running(seqs, restarts=2, random_state=3, reg_covar=1e-3)
    model, _ = select_bic([s for i, s in enumerate(seqs) if i != 2], restarts=2,
                          random_state=int(child.generate_state(1)[0]))
    np.testing.assert_allclose(fixed[2], running_scores(model, seqs[2]), rtol=1e-12)
    # Held-out scores are worse than in-sample ones of a model that saw the sequence.
    full, _ = select_bic(seqs, restarts=2, random_state=0, reg_covar=ridge)
    assert np.mean([r[-1] for r in runs]) < np.mean([running_scores(full, s)[-1] for s in seqs])


def test_progress_threshold_passes_the_demonstrations_and_alarms_on_a_wrong_one():
    seqs = three_step_sequences(6)
    progress = fit_progress_threshold(seqs, restarts=2, random_state=0)
    assert len(progress.thresholds) == 3 and progress.support == (6, 6, 6)
    for r in heldout_running(seqs, restarts=2, random_state=0):
        assert all(r[k] >= progress.at(k) for k in range(3))
    model, _ = select_bic(seqs, restarts=2, random_state=0)
    early = EarlyMonitor(model, progress)
    assert not early.check(np.array([0.1, -0.1])).failed
    alarm = early.check(np.array([-4.0, 6.0]))  # the second step went nowhere near state 2
    assert alarm.failed and alarm.keyframe == 1


def test_heldout_running_needs_three_demonstrations():
    with pytest.raises(DataError, match="at least 3"):
        heldout_running(three_step_sequences(2))
    with pytest.raises(DataError, match="max_folds"):
        heldout_running(three_step_sequences(3), max_folds=1)


@pytest.fixture(scope="module")
def skill():
    return Skill.learn(synthetic_demoset(), restarts=3, random_state=0)


def test_retry_plans_are_different_and_best_first(skill):
    plans = list(retry_plans(skill, tries=3, random_state=0))
    assert len(plans) == 3
    assert plans[0].kind == "most_likely"
    assert plans[0].path == skill.state_path()
    np.testing.assert_allclose(plans[0].trajectory.poses(), skill.plan().poses())
    keys = [p.keyframes.round(6).tobytes() for p in plans]
    assert len(set(keys)) == 3
    for p in plans:
        assert p.trajectory.keyframe_poses().shape == p.keyframes.shape
        np.testing.assert_allclose(p.trajectory.keyframe_poses()[:, :3], p.keyframes[:, :3], atol=1e-9)
    # Same seed, same plans; sampled ones come from the emission Gaussians around the means.
    again = list(retry_plans(skill, tries=3, random_state=0))
    np.testing.assert_array_equal(again[-1].keyframes, plans[-1].keyframes)


def test_retry_plans_rejects_bad_tries(skill):
    with pytest.raises(DataError, match="tries"):
        list(retry_plans(skill, tries=0))


def test_early_monitor_on_synthetic_observations(skill):
    demos = synthetic_demoset()
    progress = fit_progress_threshold(demos.goal_sequences(include_goal_only=True), restarts=3,
                                      random_state=0)
    ok = EarlyMonitor(skill.goal_model, progress)
    alarms = [ok.check(q) for q in synthetic_observations(True, seed=1)]
    assert not any(a.failed for a in alarms)
