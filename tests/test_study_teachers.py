"""Teacher profiles and their paths, without the simulator."""

from __future__ import annotations

import numpy as np
import pytest

from keylfd.execution import poses
from keylfd.errors import InvalidChoiceError
from keylfd.sim.scenes import close_box
from keylfd.study.collect.teachers import (PROFILES, TeacherProfile, choose_marks, goal_schedule,
                                           kinesthetic_path, teacher,
                                   teachers, with_profile)

SEEDS = range(60)


def test_eight_distinct_teachers():
    assert len(PROFILES) == 8
    assert len({p.name for p in PROFILES}) == 8
    assert teachers(2) == PROFILES[:2]
    with pytest.raises(InvalidChoiceError):
        teachers(9)
    with pytest.raises(InvalidChoiceError):
        teacher("T9")


@pytest.mark.parametrize("profile", PROFILES, ids=lambda p: p.name)
def test_kinesthetic_keyframe_counts_follow_the_profile(profile):
    counts = set()
    for s in SEEDS:
        path = kinesthetic_path(profile, "close_box", np.random.default_rng(s))
        m = path.marked
        assert m[0] == 0 and m[-1] == len(path.names) - 1, "start and end are always marked"
        assert list(m) == sorted(set(m)), "marks follow the path order"
        counts.add(len(m))
    lo, hi = profile.n_marks
    assert counts == set(range(lo, hi + 1)), f"{profile.name}: drew {sorted(counts)}, profile says {lo}..{hi}"


def test_teacher_one_marks_only_two_or_three_and_the_others_more():
    assert teacher("T1").n_marks == (2, 3)
    for p in PROFILES[1:]:
        assert p.n_marks[1] >= 4
    assert all(2 <= p.n_marks[0] and p.n_marks[1] <= 6 for p in PROFILES)


@pytest.mark.parametrize("profile", PROFILES, ids=lambda p: p.name)
def test_goal_only_counts_follow_the_profile(profile):
    counts = {len(goal_schedule(profile, "close_box", 1, np.random.default_rng(s)).marked) for s in SEEDS}
    lo, hi = profile.goal_marks
    assert counts <= set(range(lo, hi + 1)) and min(counts) == lo and max(counts) == min(hi, 6)


def test_marks_take_the_most_salient_moments():
    names = ("start", "a", "b", "c", "end")
    rng = np.random.default_rng(0)
    assert choose_marks(names, ("c", "a", "b"), (3, 3), rng) == (0, 3, 4)
    assert choose_marks(names, ("c", "a", "b"), (4, 4), rng) == (0, 1, 3, 4)
    assert choose_marks(names, ("c", "a", "b"), (2, 2), rng) == (0, 4)


def test_profile_rejects_counts_outside_two_to_six():
    with pytest.raises(InvalidChoiceError):
        TeacherProfile("X", (1, 3), (2, 3), ())
    with pytest.raises(InvalidChoiceError):
        TeacherProfile("X", (2, 7), (2, 3), ())


def _box_xz(path_pose: np.ndarray) -> np.ndarray:
    return path_pose[[0, 2]] + close_box.object_offset()[[0, 2]]


def test_under_the_lid_teacher_arcs_over_the_wall_the_straight_line_does_not():
    """T2 reaches below the back wall's top; the straight line behind -> over passes through the wall."""
    p = with_profile(teacher("T2"), position_noise=0.0, pitch_noise=0.0)
    path = kinesthetic_path(p, "close_box", np.random.default_rng(0))
    behind, apex, over = (_box_xz(path.poses[path.names.index(n)]) for n in ("behind", "apex", "over"))
    wall_x = -close_box.SIZE[0] / 2
    t = (wall_x - behind[0]) / (over[0] - behind[0])
    straight_z = behind[1] + t * (over[1] - behind[1])
    assert behind[1] < close_box.SIZE[2], "the teacher starts below the wall's top"
    assert apex[1] - close_box.SIZE[2] == pytest.approx(p.clearance)
    assert straight_z < close_box.SIZE[2] + 0.01, "a spline without the apex skims (or cuts) the wall top"
    assert apex[1] > straight_z + 0.05, "the demonstrated arc is well above the straight line"


def test_path_poses_are_valid_and_noise_is_the_profiles():
    p = teacher("T3")
    a = kinesthetic_path(p, "close_box", np.random.default_rng(1)).poses
    b = kinesthetic_path(with_profile(p, position_noise=0.0, pitch_noise=0.0), "close_box",
                         np.random.default_rng(1)).poses
    poses.check_pose(a, "path")
    d = np.linalg.norm(a[:, :3] - b[:, :3], axis=1)
    assert 0.0 < np.median(d) < 4 * p.position_noise * np.sqrt(3)


def test_leaning_teacher_leans_once_at_their_pose_only():
    p = teacher("T4")
    assert p.lean_over == 3
    for s in range(10):
        sched = goal_schedule(p, "close_box", 3, np.random.default_rng(s))
        assert sched.lean_at in sched.marked[1:-1]
        assert goal_schedule(p, "close_box", 1, np.random.default_rng(s)).lean_at is None


def test_goal_only_lid_closes_monotonically_to_shut():
    sched = goal_schedule(teacher("T5"), "close_box", 2, np.random.default_rng(3))
    assert sched.values[0] == close_box.REST_ANGLE_DEG and sched.values[-1] == 0.0
    assert np.all(np.diff(sched.values) < 0)


def _tilt_deg(pose: np.ndarray) -> float:
    """Angle between the tool z-axis and straight down (the cup is upright when the fingers point down)."""
    z = poses.rotation(pose).apply([0.0, 0.0, 1.0])
    return float(np.degrees(np.arccos(np.clip(-z[2], -1.0, 1.0))))


def test_pour_path_tips_partway_then_fully_and_early_markers_skip_the_full_tilt():
    p = with_profile(teacher("T3"), position_noise=0.0, pitch_noise=0.0)
    path = kinesthetic_path(p, "pour", np.random.default_rng(0))
    tilt = {n: _tilt_deg(q) for n, q in zip(path.names, path.poses)}
    assert tilt["start"] < 1 and tilt["over"] < 1 and tilt["upright"] < 1
    assert tilt["tilted"] == pytest.approx(p.tilt_deg, abs=1.0)
    assert tilt["tilting"] == pytest.approx(0.55 * p.tilt_deg, abs=1.0)
    # T3 marks "tilting" before "tilted": with 4 keyframes the full tilt is never marked.
    for s in SEEDS:
        path = kinesthetic_path(teacher("T3"), "pour", np.random.default_rng(s))
        names = [path.names[i] for i in path.marked]
        if len(names) <= 4:
            assert "tilted" not in names
        if len(names) >= 3:
            assert "tilting" in names


@pytest.mark.parametrize("profile", PROFILES, ids=lambda p: p.name)
def test_pour_keyframe_counts_follow_the_profile(profile):
    counts = {len(kinesthetic_path(profile, "pour", np.random.default_rng(s)).marked) for s in SEEDS}
    assert counts == set(range(profile.n_marks[0], profile.n_marks[1] + 1))


def test_what_a_teacher_sees_of_the_result():
    """The teacher's eye (simulator state an observer sees, not the predicate): coarser than the physics."""
    pytest.importorskip("mujoco")
    import os

    os.environ.setdefault("MUJOCO_GL", "egl")
    from keylfd.sim.scenes import make_scene
    from keylfd.sim.world import World
    from keylfd.study.collect.watching import Glance

    for kwargs, seen in (({}, "still in the cup"), ({"filled": True}, None)):
        w = World(make_scene("pour", 1, seed=1, **kwargs), seed=1, camera=False)
        try:
            got = Glance(w).failure(w)
            assert (got is None) if seen is None else (seen in got), got
        finally:
            w.close()
    w = World(make_scene("close_box", 1, seed=1, closed=True), seed=1, camera=False)
    try:
        eye = Glance(w)
        assert eye.failure(w) is None
        j = w.model.joint("box_free")
        # pushed 4 cm: the predicate fails (3 cm), a person does not mind
        w.data.qpos[w.model.jnt_qposadr[j.id]] += 0.04
        import mujoco

        mujoco.mj_forward(w.model, w.data)
        assert eye.failure(w) is None and not w.outcome().success
        w.data.qpos[w.model.jnt_qposadr[j.id]] += 0.04
        mujoco.mj_forward(w.model, w.data)
        assert "box pushed 8 cm" in eye.failure(w)
        w.data.qpos[w.model.jnt_qposadr[w.model.joint("box_hinge").id]] = np.radians(40.0)
        mujoco.mj_forward(w.model, w.data)
        assert "lid still open (40 deg)" in eye.failure(w)
    finally:
        w.close()
