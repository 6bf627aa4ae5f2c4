"""The study protocol in the simulated world: perception frames, demonstrations through the session, drops."""

from __future__ import annotations

import os
import warnings

import numpy as np
import pytest

os.environ.setdefault("MUJOCO_GL", "egl")

from keylfd import poses  # noqa: E402
from keylfd.perception.features import CENTROID, YAW  # noqa: E402
from keylfd.study.protocol import (abandon, collect_teacher, give_goal_only, give_kinesthetic,  # noqa: E402
                                   make_world, skill_order)
from keylfd.study.teachers import goal_schedule, kinesthetic_path, teacher, with_profile  # noqa: E402
from keylfd.study.trials import TrackingPerceiver, derived_seed  # noqa: E402
from keylfd.teach.session import Session, State  # noqa: E402
from keylfd.teach.store import Store  # noqa: E402

pytestmark = pytest.mark.filterwarnings("ignore::RuntimeWarning")


def _yaw(q: np.ndarray) -> float:
    return float(2 * np.arctan2(q[6], q[3]))


def test_seeds_and_counterbalancing():
    assert derived_seed(0, 1, 2) == derived_seed(0, 1, 2) != derived_seed(0, 2, 1)
    assert skill_order(0, ("close_box", "pour")) == ("close_box", "pour")
    assert skill_order(1, ("close_box", "pour")) == ("pour", "close_box")


@pytest.mark.parametrize("pose", [2, 3])
def test_tracking_perceiver_frame_is_the_scenes_box_frame(pose):
    """Square box: the open lid resolves the quarter-turn ambiguity to the scene's box frame (physics ground truth)."""
    world = make_world("close_box", pose, teacher("T1"), seed=11)
    try:
        perc = TrackingPerceiver()
        perc.expect_placement("close_box", pose)
        cloud = world.capture().cloud
        first = perc(cloud)
        truth = world.object_pose()
        assert np.linalg.norm(first.box_pose[:3] - truth[:3]) < 0.01
        dyaw = np.angle(np.exp(1j * (_yaw(first.box_pose) - _yaw(truth))))
        assert abs(np.degrees(dyaw)) < 3.0
        assert np.all(first.features[CENTROID] == 0) and first.features[YAW] == 0
        again = perc(cloud, near=first.box_pose[:3])
        assert np.abs(again.features[CENTROID]).max() < 1e-6 and abs(again.features[YAW]) < 1e-6
    finally:
        world.close()


def _session(tmp_path, name="T6"):
    store = Store(tmp_path / f"{name}.sqlite")
    perc = TrackingPerceiver()
    session = Session(None, None, store, teacher=name, skills=("close_box",), perceive=perc)
    assert session.handle("let's begin the experiment").ok and session.handle("let's learn a new skill").ok
    return store, perc, session


def test_kinesthetic_demonstration_reaches_the_goal_and_stores_marked_keyframes(tmp_path):
    profile = teacher("T6")
    store, perc, session = _session(tmp_path)
    world = make_world("close_box", 1, profile, seed=3)
    session.robot = session.camera = world
    perc.expect_placement("close_box", 1)
    path = kinesthetic_path(profile, "close_box", np.random.default_rng(3))
    ok, why, n = give_kinesthetic(session, world, profile, "close_box", path)
    assert ok, why
    assert world.outcome().success, world.outcome().reason  # the teacher kept pushing until the lid shut
    (demo,) = store.to_demoset(teacher="T6", skill="close_box")
    assert demo.kind == "kinesthetic" and demo.n_keyframes == n == len(path.marked)
    # Action keyframes are where the teacher's path put the arm, in the perceived box frame.
    planned = poses.object_to_robot(world.object_pose(), path.poses[list(path.marked)])
    got = poses.object_to_robot(demo.object_pose, demo.actions())
    assert np.linalg.norm(got[0, :3] - planned[0, :3]) < 0.03
    assert np.all(demo.goals()[0, CENTROID] == 0)
    world.close()
    store.close()


def test_goal_only_hand_over_the_box_drops_the_demonstration(tmp_path):
    profile = with_profile(teacher("T4"), lean_over=1)
    store, perc, session = _session(tmp_path, "T4")
    world = make_world("close_box", 1, profile, seed=5)
    session.robot = session.camera = world
    perc.expect_placement("close_box", 1)
    sched = goal_schedule(profile, "close_box", 1, np.random.default_rng(5))
    assert sched.lean_at is not None
    ok, why, _ = give_goal_only(session, world, profile, "close_box", sched)
    assert not ok and any(w in why for w in ("occluded", "no object", "not found")), why
    assert f"({sched.names[sched.lean_at]})" in why, "it is the keyframe at which the teacher leaned over"
    abandon(session, "test")
    assert session.state is State.READY
    assert [d["status"] for d in store.list_demos()] == ["abandoned"]
    assert world.outcome().quantities["lid_angle_deg"] > 5, "the teacher stopped at the hidden keyframe"
    world.close()
    store.close()


def test_collect_teacher_nine_demonstrations_and_logs_drops(tmp_path):
    profile = with_profile(teacher("T2"), lean_over=2)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        log = collect_teacher(profile, 0, tmp_path / "T2.sqlite", ("close_box",), seed=1, practice=False)
    with Store(tmp_path / "T2.sqlite", recover=False) as store:
        demos = store.list_demos()
        kept = store.to_demoset(teacher="T2", skill="close_box")
    assert len(demos) == 9
    assert [d["kind"] for d in demos] == ["goal_only", "kinesthetic", "kinesthetic"] * 3
    assert log.n_complete == len(kept) == 9 - len(log.dropped)
    assert any(d.kind == "goal_only" and d.index == 3 for d in log.dropped), log.dropped
    assert all(d.reason for d in log.dropped)
    assert {d.kind for d in kept} == {"goal_only", "kinesthetic"}


def test_goal_only_pour_from_the_teachers_own_cup(tmp_path):
    """The teacher's own cup, moved like a hand would, pours the beans into the bowl (physics decides)."""
    profile = teacher("T6")
    store = Store(tmp_path / "T6.sqlite")
    perc = TrackingPerceiver()
    session = Session(None, None, store, teacher="T6", skills=("pour",), perceive=perc)
    assert session.handle("let's begin the experiment").ok and session.handle("let's learn a new skill").ok
    world = make_world("pour", 1, profile, seed=2)
    session.robot = session.camera = world
    perc.expect_placement("pour", 1)
    assert world.scene.beans_in_cup(world).all(), "before: the beans are in the robot's cup"
    sched = goal_schedule(profile, "pour", 1, np.random.default_rng(2))
    ok, why, n = give_goal_only(session, world, profile, "pour", sched)
    assert ok, why
    assert not world.scene.beans_in_cup(world).any(), "the robot's cup was not used"
    assert world.outcome().success, world.outcome().reason
    (demo,) = store.to_demoset(teacher="T6", skill="pour")
    assert demo.kind == "goal_only" and demo.n_keyframes == n == len(sched.marked)
    assert np.all(demo.goals()[0, CENTROID] == 0)
    world.close()
    store.close()
