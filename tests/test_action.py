import itertools
from types import SimpleNamespace

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from keylfd.execution import action
from keylfd.execution import poses
from keylfd.errors import DataError


def random_model(n, seed, sparsity=0.0):
    rng = np.random.default_rng(seed)
    t = rng.random((n, n)) ** 3
    t[rng.random((n, n)) < sparsity] = 0.0
    t[np.arange(n), rng.integers(0, n, n)] += 0.05  # no empty row
    t /= t.sum(axis=1, keepdims=True)
    pi = rng.random(n) ** 2
    pi[rng.random(n) < sparsity] = 0
    pi[rng.integers(n)] += 0.1
    zeta = rng.random(n) ** 2
    zeta[rng.random(n) < sparsity] = 0
    zeta[rng.integers(n)] += 0.1
    q = Rotation.random(n, random_state=seed).as_quat(scalar_first=True)
    means = np.hstack([rng.normal(size=(n, 3)), q])
    return SimpleNamespace(startprob_=pi / pi.sum(), transmat_=t, endprob_=zeta / zeta.sum(), means_=means)


def brute_force(model):
    """Best path by the documented rule: simple paths p..z (z != p) and single cycles p..p."""
    n = len(model.startprob_)
    with np.errstate(divide="ignore"):
        lp, lt, lz = np.log(model.startprob_), np.log(model.transmat_), np.log(model.endprob_)
    best, best_path = -np.inf, None
    for k in range(2, n + 1):
        for perm in itertools.permutations(range(n), k):
            for states in (perm, perm + (perm[0],)):
                score = lp[states[0]] + sum(lt[a, b] for a, b in zip(states, states[1:])) + lz[states[-1]]
                if score > best:
                    best, best_path = score, states
    return best_path, best


@pytest.mark.parametrize("seed", range(40))
def test_state_path_equals_brute_force(seed):
    n = 2 + seed % 4
    model = random_model(n, seed, sparsity=0.3 if seed % 2 else 0.0)
    expected_path, expected = brute_force(model)
    got = action.state_path(model)
    assert got.log_prob == pytest.approx(expected, abs=1e-9)
    assert got.states == expected_path


def test_cycle_is_cut_after_first_pass():
    # Demonstrations start and end at the same state A: A -> B -> C -> A.
    t = np.array([[0.0, 1.0, 0.0], [0.0, 0.0, 1.0], [1.0, 0.0, 0.0]])
    model = SimpleNamespace(startprob_=np.array([1.0, 0, 0]), transmat_=t, endprob_=np.array([1.0, 0, 0]),
                            means_=np.tile([0, 0, 0, 1.0, 0, 0, 0], (3, 1)))
    path = action.state_path(model)
    assert path.states == (0, 1, 2, 0)
    assert path.log_prob == pytest.approx(0.0)


def test_zero_weight_edges_are_edges():
    # Transitions of probability 1 are edges of weight 0 and must be usable.
    t = np.array([[0.0, 1.0, 0.0], [0.0, 0.0, 1.0], [0.0, 0.0, 1.0]])
    model = SimpleNamespace(startprob_=np.array([1.0, 0, 0]), transmat_=t, endprob_=np.array([0, 0, 1.0]),
                            means_=np.tile([0, 0, 0, 1.0, 0, 0, 0], (3, 1)))
    assert action.state_path(model).states == (0, 1, 2)


def test_one_state_model_plans_its_state():
    model = SimpleNamespace(startprob_=np.array([1.0]), transmat_=np.array([[1.0]]), endprob_=np.array([1.0]),
                            means_=np.array([[0.1, 0, 0, 1.0, 0, 0, 0]]))
    assert action.state_path(model).states == (0,)


def test_start_pose_restricts_to_nearest_prior_state():
    model = random_model(4, seed=7)
    model.startprob_ = np.full(4, 0.25)
    target = model.means_[2].copy()
    target[:3] += 0.001
    path = action.state_path(model, start_pose=target)
    assert path.states[0] == 2
    assert all(p.states[0] == 2 for p in action.state_paths(model, start_state=2))


def test_state_paths_sorted_and_unconnected_model():
    model = random_model(4, seed=3)
    paths = action.state_paths(model)
    assert [p.log_prob for p in paths] == sorted((p.log_prob for p in paths), reverse=True)
    t = np.eye(2)
    model = SimpleNamespace(startprob_=np.array([1.0, 0]), transmat_=t, endprob_=np.array([0, 1.0]),
                            means_=np.tile([0, 0, 0, 1.0, 0, 0, 0], (2, 1)))
    with pytest.raises(DataError, match="no prior state connects"):
        action.state_path(model)


def test_trajectory_through_means_in_robot_frame():
    model = random_model(3, seed=11)
    model.means_[:, 3:] *= 2.0  # an HMM mean need not be a unit quaternion
    path = action.state_path(model)
    obj = np.array([0.5, 0.0, 0.1, np.cos(0.2), 0, 0, np.sin(0.2)])
    traj = action.trajectory(model, path, obj, v_avg=0.2, dt=0.01)
    expected = poses.object_to_robot(obj, poses.project_to_se3(model.means_[list(path.states)]))
    d, a = poses.pose_error(traj.keyframe_poses(), expected)
    assert traj.frame == "robot" and np.all(d < 1e-9) and np.all(a < 1e-6)
    assert action.trajectory(model, path).frame == "object"
    with pytest.raises(DataError, match="outside"):
        action.trajectory(model, [0, 5])


def test_sampled_trajectory_draws_around_the_means():
    from keylfd.hmm import GaussianHMM

    m = random_model(3, seed=12)
    covars = np.tile(np.eye(7) * 1e-4, (3, 1, 1))
    hmm = GaussianHMM.from_params(m.startprob_, m.transmat_, m.endprob_, m.means_, covars)
    path = action.state_path(hmm)
    a = action.sampled_trajectory(hmm, path, random_state=0)
    b = action.sampled_trajectory(hmm, path, random_state=0)
    c = action.sampled_trajectory(hmm, path, random_state=1)
    np.testing.assert_array_equal(a.poses(), b.poses())
    assert not np.allclose(a.keyframe_poses(), c.keyframe_poses())
    mean_kf = action.trajectory(hmm, path).keyframe_poses()
    d, _ = poses.pose_error(a.keyframe_poses(), mean_kf)
    assert np.all(d < 0.06) and np.all(d > 0)
