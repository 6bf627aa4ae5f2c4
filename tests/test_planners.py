import itertools
from types import SimpleNamespace

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from keylfd.execution import keyframes as kfs
from keylfd.execution import planning as planners
from keylfd.errors import DataError, InvalidChoiceError
from test_action import random_model


def _logs(model):
    with np.errstate(divide="ignore"):
        return np.log(model.startprob_), np.log(model.transmat_), np.log(model.endprob_)


def _score(model, states):
    lp, lt, lz = _logs(model)
    return lp[states[0]] + sum(lt[a, b] for a, b in zip(states, states[1:])) + lz[states[-1]]


def brute_viterbi(model, length, start=None):
    """The best score over all state sequences of ``length`` without self-transitions, and all reaching it."""
    n = len(model.startprob_)
    scored = [(_score(model, seq), seq) for seq in itertools.product(range(n), repeat=length)
              if (start is None or seq[0] == start) and all(a != b for a, b in zip(seq, seq[1:]))]
    best = max(s for s, _ in scored)
    return {seq for s, seq in scored if s >= best - 1e-9}, best


def brute_coverage(model, required, max_len):
    """Every sequence without self-transitions of 2..max_len states that visits ``required``."""
    n = len(model.startprob_)
    best, arg = -np.inf, None
    for k in range(2 if n > 1 else 1, max_len + 1):
        for seq in itertools.product(range(n), repeat=k):
            if any(a == b for a, b in zip(seq, seq[1:])) or not set(required) <= set(seq):
                continue
            s = _score(model, seq)
            if s > best + 1e-12:
                best, arg = s, seq
    return arg, best


@pytest.mark.parametrize("seed", range(30))
def test_viterbi_path_equals_brute_force(seed):
    n, length = 2 + seed % 3, 2 + seed % 4
    model = random_model(n, seed, sparsity=0.3 if seed % 2 else 0.0)
    optimal, best = brute_viterbi(model, length)
    got = planners.viterbi_path(model, length)
    if np.isfinite(best):
        assert got.log_prob == pytest.approx(best, abs=1e-9)
        assert got.states in optimal
    else:  # no sequence of that length: the longest shorter one
        assert len(got) < length and np.isfinite(got.log_prob)


@pytest.mark.parametrize("seed", range(5))
def test_viterbi_path_with_a_start_state(seed):
    model = random_model(3, seed)
    optimal, best = brute_viterbi(model, 4, start=1)
    got = planners.viterbi_path(model, 4, start_state=1)
    assert got.states in optimal and got.log_prob == pytest.approx(best, abs=1e-9)


@pytest.mark.parametrize("seed", range(30))
def test_coverage_path_equals_brute_force(seed):
    n = 2 + seed % 3
    model = random_model(n, 100 + seed, sparsity=0.2 if seed % 2 else 0.0)
    rng = np.random.default_rng(seed)
    required = tuple(sorted(rng.choice(n, size=int(rng.integers(0, n + 1)), replace=False).tolist()))
    # The optimum visits each (state, visited subset) node at most once: at most n * 2**|R| states.
    seq, best = brute_coverage(model, required, max_len=min(n * 2 ** len(required), 7))
    try:
        got = planners.coverage_path(model, required)
    except DataError:
        assert seq is None
        return
    assert set(required) <= set(got.states)
    assert got.log_prob == pytest.approx(_score(model, got.states), abs=1e-9)
    assert got.log_prob >= best - 1e-9
    if seq is not None:
        assert got.log_prob == pytest.approx(best, abs=1e-9)


def test_coverage_keeps_the_tilt_that_alg1_cuts_out():
    # Demonstrations: above (0) -> tilt (1) -> above (0) -> retreat (2); Alg. 1 goes 0 -> 2.
    t = np.array([[0.0, 0.5, 0.5], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0]])
    model = SimpleNamespace(startprob_=np.array([1.0, 0, 0]), transmat_=t, endprob_=np.array([0.0, 0, 1.0]),
                            means_=np.tile([0, 0, 0, 1.0, 0, 0, 0], (3, 1)))
    info = {"action_lengths": [4, 4, 4], "action_paths": [[0, 1, 0, 2]] * 3}
    assert planners.plan_path(model, info, "alg1").states == (0, 2)
    assert planners.plan_path(model, info, "coverage").states == (0, 1, 0, 2)
    # Four keyframes without self-transitions: 0 1 0 2 is the only one that ends in the retreat.
    assert planners.plan_path(model, info, "viterbi").states == (0, 1, 0, 2)
    # With the retreat absorbing and self-transitions allowed, 0 2 2 2 (0.5) would beat 0 1 0 2 (0.25).
    assert planners.plan_path(model, {**info, "action_lengths": [2]}, "viterbi").states == (0, 2)


def test_structure_defaults_for_skills_saved_without_it():
    assert planners.typical_length({}, 5) == 5
    assert planners.common_states({}, 5) == ()
    info = {"action_lengths": [3, 4, 6], "action_paths": [[0, 1], [1, 2], [1, 0, 1]]}
    assert planners.typical_length(info, 5) == 4
    assert planners.common_states(info, 5) == (0, 1)


def test_planner_names_are_validated():
    model = random_model(3, 0)
    with pytest.raises(InvalidChoiceError, match="'alg1', 'viterbi', 'coverage', 'medoid', 'split', 'demo'"):
        planners.plan_path(model, {}, "shortest")
    with pytest.raises(DataError, match="length"):
        planners.viterbi_path(model, 0)
    with pytest.raises(DataError, match="required"):
        planners.coverage_path(model, [7])


# --- Plans through demonstrated keyframes (keylfd.execution.keyframes) ------------------------------------

UPRIGHT = Rotation.from_matrix(np.diag([1.0, -1.0, -1.0]))  # tool z straight down


def _pose(xyz, tilt_deg=0.0, yaw_deg=0.0):
    r = Rotation.from_euler("z", yaw_deg, degrees=True) * UPRIGHT * Rotation.from_euler("y", -tilt_deg,
                                                                                         degrees=True)
    return np.concatenate([xyz, r.as_quat(scalar_first=True)])


def _tilt(keyframes):
    z = Rotation.from_quat(np.atleast_2d(keyframes)[:, 3:], scalar_first=True).apply([0.0, 0.0, 1.0])
    return np.degrees(np.arccos(np.clip(-z[:, 2], -1.0, 1.0)))


def _pour_skill(seed=0, tilted=100.0):
    """Above (0) -> over (1) -> tilt state (2) -> over -> above, as a teacher who marks the cup half-way
    tipped (55 degrees) and, in most demonstrations, fully tipped right after: both in state 2."""
    rng = np.random.default_rng(seed)
    above, over = np.array([0.0, -0.08, 0.27]), np.array([0.0, 0.0, 0.17])

    def noisy(xyz, tilt):
        return _pose(xyz + rng.normal(0, 0.01, 3), tilt + rng.normal(0, 2.0), rng.normal(0, 2.0))
    demos, paths = [], []
    for k in range(5):
        tips = [55.0, tilted] if k < 3 else [55.0]
        seq = [noisy(above, 0), noisy(over, 0), *[noisy(over, t) for t in tips], noisy(over, 0),
               noisy(above, 0)]
        demos.append(np.array(seq))
        paths.append([0, 1, *[2] * len(tips), 1, 0])
    stacked, labels = np.concatenate(demos), np.concatenate(paths)
    means = np.stack([stacked[labels == s].mean(axis=0) for s in range(3)])  # what an HMM's M-step averages
    t = np.array([[0.0, 1.0, 0.0], [0.5, 0.0, 0.5], [0.0, 1.0, 0.0]])
    model = SimpleNamespace(startprob_=np.array([1.0, 0, 0]), transmat_=t, endprob_=np.array([1.0, 0, 0]),
                            means_=means, n_states=3)
    info = {"action_lengths": [len(d) for d in demos], "action_paths": paths,
            "action_keyframes": [d.tolist() for d in demos]}
    return model, info, stacked


def test_the_mean_of_two_tilt_clusters_loses_the_tilt_and_split_keeps_it():
    model, info, shown = _pour_skill()
    path = planners.plan_path(model, info, "split")
    assert path.states == planners.plan_path(model, info, "coverage").states == (0, 1, 2, 1, 0)
    means = planners.plan_keyframes(model, info, path, "coverage")
    assert _tilt(means).max() < 85  # 55 and 100 averaged
    split = planners.plan_keyframes(model, info, path, "split")
    tilts = _tilt(split)
    assert len(split) == 6 and tilts.max() > 95
    assert abs(tilts[2] - 55) < 8 and tilts[3] > 95  # half-way first, then fully tipped: as demonstrated
    medoid = planners.plan_keyframes(model, info, path, "medoid")
    assert len(medoid) == 5 and _tilt(medoid)[2] < 65  # the state's medoid is one of its 8 half-way keyframes


@pytest.mark.parametrize("planner", ["medoid", "split"])
def test_plans_through_medoids_go_through_demonstrated_keyframes(planner):
    model, info, shown = _pour_skill(seed=3)
    got = planners.plan_keyframes(model, info, planners.plan_path(model, info, planner), planner)
    for row in got:
        assert np.any(np.all(shown == row, axis=1)), row
    traj = planners.plan_trajectory(model, info, planners.plan_path(model, info, planner), planner)
    assert len(traj.keyframe_index) == len(got)
    np.testing.assert_allclose(traj.positions[traj.keyframe_index], got[:, :3], atol=1e-12)


def test_a_medoid_minimises_the_summed_pose_distance():
    rng = np.random.default_rng(0)
    points = np.array([_pose(rng.normal(0, 0.02, 3), rng.normal(0, 20), rng.normal(0, 20)) for _ in range(9)])
    model = SimpleNamespace(means_=points.mean(axis=0, keepdims=True))
    info = {"action_paths": [[0] * 9], "action_keyframes": [points.tolist()]}
    (got,) = kfs.state_keyframes(model, info, "medoids")
    costs = kfs.pose_distances(points, points).sum(axis=1)
    assert np.array_equal(got[0], points[np.argmin(costs)])


def _one_kind_state():
    """One state of upright keyframes with a few degrees and 2 cm of noise, two demonstrations."""
    rng = np.random.default_rng(1)
    points = np.array([_pose(rng.normal(0, 0.02, 3), abs(rng.normal(0, 4)), rng.normal(0, 4))
                       for _ in range(10)])
    model = SimpleNamespace(means_=points.mean(axis=0, keepdims=True))
    info = {"action_paths": [[0] * 5, [0] * 5],
            "action_keyframes": [points[:5].tolist(), points[5:].tolist()]}
    return model, info


def test_noise_alone_does_not_split_a_state():
    model, info = _one_kind_state()
    assert len(kfs.state_keyframes(model, info, "clusters")[0]) == 1


def test_a_split_follows_the_demonstrated_order_within_a_visit():
    # One state holds upright, tipped, upright keyframes of one visit: the plan goes up, tips, comes back.
    up = [_pose([0, 0, 0.27], 1.0), _pose([0, 0, 0.27], 0.5)]
    tip = [_pose([0, 0, 0.17], 122), _pose([0, 0, 0.17], 124)]
    demos = [np.array([up[0], tip[0], up[1]]), np.array([tip[1]])]
    model = SimpleNamespace(means_=np.concatenate(demos).mean(axis=0, keepdims=True))
    info = {"action_paths": [[0, 0, 0], [0]], "action_keyframes": [d.tolist() for d in demos]}
    got = kfs.path_keyframes(model, info, [0], "clusters")
    assert np.round(_tilt(got)).tolist() in ([1, 122, 1], [1, 124, 1], [0, 122, 0], [0, 124, 0])
    assert _tilt(model.means_)[0] < 80  # the mean of the four is tipped less than either kind


def test_clusters_never_shown_in_one_visit_are_alternatives():
    # Three demonstrations tip to 60, two to 120, never both: the larger cluster's medoid, one keyframe.
    demos = [np.array([_pose([0, 0, 0.17], t + 0.5 * k)]) for k, t in enumerate([60, 60, 60, 120, 120])]
    model = SimpleNamespace(means_=np.concatenate(demos).mean(axis=0, keepdims=True))
    info = {"action_paths": [[0]] * 5, "action_keyframes": [d.tolist() for d in demos]}
    (got,) = kfs.state_keyframes(model, info, "clusters")
    assert len(got) == 1 and abs(_tilt(got)[0] - 60.5) < 1e-6


def test_without_the_demonstrated_keyframes_the_plans_use_the_means():
    model, info, _ = _pour_skill()
    old = {k: v for k, v in info.items() if k != "action_keyframes"}
    path = planners.plan_path(model, old, "split")
    for name in ("medoid", "split"):
        np.testing.assert_array_equal(planners.plan_keyframes(model, old, path, name),
                                      model.means_[list(path.states)])
    with pytest.raises(InvalidChoiceError, match="'means', 'medoids', 'clusters'"):
        kfs.state_keyframes(model, info, "mode")
    with pytest.raises(DataError, match="outside"):
        kfs.path_keyframes(model, info, [5], "medoids")


def test_a_tilt_split_between_two_states_is_kept_by_a_demonstrated_path():
    # Half the demonstrations tip in state 1, half in state 2 (the same tilt, two states): neither is
    # common, coverage goes 3 -> 0 -> 3 without a tilt; a demonstrated path keeps one of them.
    paths = [[3, 0, 2, 0, 3], [3, 0, 2, 2, 3], [3, 0, 2, 0, 3],
             [3, 0, 1, 3], [3, 0, 1, 0, 3], [3, 0, 1, 1, 3]]
    t = np.array([[0.0, 0.2, 0.2, 0.6], [0.5, 0.0, 0.0, 0.5], [0.5, 0.0, 0.0, 0.5], [1.0, 0.0, 0.0, 0.0]])
    model = SimpleNamespace(startprob_=np.array([0.0, 0, 0, 1.0]), transmat_=t,
                            endprob_=np.array([0, 0, 0, 1.0]),
                            means_=np.tile([0, 0, 0, 1.0, 0, 0, 0], (4, 1)))
    info = {"action_lengths": [len(p) for p in paths], "action_paths": paths}
    assert planners.common_states(info, 4) == (0, 3)
    assert planners.plan_path(model, info, "coverage").states == (3, 0, 3)
    got = planners.plan_path(model, info, "demo")
    merged = {tuple(s for k, s in enumerate(p) if k == 0 or s != p[k - 1]) for p in paths}
    assert got.states in merged and {1, 2} & set(got.states)
    assert got.log_prob == pytest.approx(max(_score(model, list(m)) for m in merged), abs=1e-9)
    assert planners.demonstrated_path(model, info, start_state=0) is None
    # No demonstrated path visits the common states: coverage's path.
    assert planners.plan_path(model, {**info, "action_paths": [[3, 3]] * 6}, "demo").states == (3, 0, 3)


def test_split_means_keeps_the_means_except_where_a_state_holds_two_kinds():
    model, info, _ = _pour_skill()
    path = planners.plan_path(model, info, "demo_means")
    assert path.states == (0, 1, 2, 1, 0)
    got = planners.plan_keyframes(model, info, path, "demo_means")
    split = planners.plan_keyframes(model, info, path, "split")
    assert len(got) == 6
    np.testing.assert_array_equal(got[[0, 1, 4, 5]], model.means_[[0, 1, 1, 0]])  # one kind: its mean
    np.testing.assert_array_equal(got[2:4], split[2:4])  # 55 then fully tipped, as demonstrated
    assert abs(_tilt(got)[2] - 55) < 8 and _tilt(got)[3] > 95
    one_kind, noise = _one_kind_state()
    np.testing.assert_array_equal(kfs.state_keyframes(one_kind, noise, "split_means")[0], one_kind.means_)


def test_sampled_keyframes_move_each_planned_keyframe_by_its_visits_draw():
    model, info, _ = _pour_skill()
    dev = np.random.default_rng(2).normal(0.0, 0.01, (5, 7))
    model.sample = lambda random_state, path: (model.means_[path] + dev[:len(path)], path)
    path = planners.plan_path(model, info, "demo_means")
    planned = planners.plan_keyframes(model, info, path, "demo_means")
    got = planners.sampled_keyframes(model, info, path, "demo_means", random_state=0)
    # The split state's two keyframes (rows 2 and 3) are one visit and move by one draw.
    want = planners.action.keyframe_poses(planned + dev[[0, 1, 2, 2, 3, 4]])
    np.testing.assert_allclose(got, want, atol=1e-12)
    assert len(got) == 6 and _tilt(got)[3] > 90
    np.testing.assert_allclose(planners.sampled_keyframes(model, info, path, "demo_means", 0, scale=0.0),
                               planners.action.keyframe_poses(planned), atol=1e-12)
    # With the means the keyframes are the draws themselves.
    np.testing.assert_allclose(planners.sampled_keyframes(model, info, path, "coverage", 0),
                               planners.action.keyframe_poses(model.means_[list(path.states)] + dev),
                               atol=1e-12)
