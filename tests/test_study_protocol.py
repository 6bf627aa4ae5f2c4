"""The study protocol in the simulated world: perception frames, demonstrations through the session, drops."""

from __future__ import annotations

import os
import warnings

import numpy as np
import pytest

os.environ.setdefault("MUJOCO_GL", "egl")

from keylfd.execution import poses  # noqa: E402
from keylfd.perception.features import CENTROID, YAW  # noqa: E402
from keylfd.study.collect.protocol import (abandon, collect_teacher, give_goal_only,
                                           give_kinesthetic,  # noqa: E402
                                   make_world, skill_order)
from keylfd.study.collect.teachers import goal_schedule, kinesthetic_path, teacher, with_profile  # noqa: E402
from keylfd.study.seeds import derived_seed  # noqa: E402
from keylfd.study.collect.tracking import TrackingPerceiver  # noqa: E402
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
    """Square box: the open lid resolves the quarter-turn ambiguity to the scene's box frame (physics ground
    truth)."""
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


def _session(tmp_path, name="T6", skill="close_box"):
    store = Store(tmp_path / f"{name}.sqlite")
    perc = TrackingPerceiver()
    session = Session(None, None, store, teacher=name, skills=(skill,), perceive=perc)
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
    redone = [d for d in demos if (d["reason"] or "").startswith("redone")]
    assert len(demos) == 9 + len(redone) == 9 + sum(not d["kept"] for d in log.demos)
    final = [d for d in demos if d not in redone]
    assert [d["kind"] for d in final] == ["goal_only", "kinesthetic", "kinesthetic"] * 3
    assert log.n_complete == len(kept) == 9 - len(log.dropped)
    assert all(d["outcome"] is not None for d in demos if d["complete"] or d in redone)
    assert any(d.kind == "goal_only" and d.index == 3 for d in log.dropped), log.dropped
    assert all(d.reason for d in log.dropped)
    assert {d.kind for d in kept} == {"goal_only", "kinesthetic"}


def test_goal_only_pour_from_the_teachers_own_cup(tmp_path):
    """The teacher's own cup, moved like a hand would, pours the beans into the bowl (physics decides)."""
    profile = teacher("T6")
    store, perc, session = _session(tmp_path, "T6", "pour")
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


def test_goal_only_end_here_is_said_when_the_scene_is_still(tmp_path, monkeypatch):
    """The teacher says "end here" once the beans have landed: nothing moves when the last keyframe is
    taken."""
    import keylfd.study.collect.goal_only as goal_only
    from keylfd.sim.still import is_still

    profile = teacher("T3")
    store, perc, session = _session(tmp_path, "T3", "pour")
    world = make_world("pour", 2, profile, seed=4)
    session.robot = session.camera = world
    perc.expect_placement("pour", 2)
    seen = []
    said = goal_only.mark

    def mark(s, text):
        seen.append((text, is_still(world)))
        return said(s, text)

    monkeypatch.setattr(goal_only, "mark", mark)
    ok, why, _ = give_goal_only(session, world, profile, "pour", goal_schedule(profile, "pour", 2,
                                                                               np.random.default_rng(4)))
    assert ok, why
    assert seen[-1] == ("end here", True), seen
    world.close()
    store.close()


def test_a_teacher_redoes_a_pour_they_see_fail_and_keeps_the_last(tmp_path):
    """Tipping the cup too little leaves the beans in it: seen, retracted with the reason, done again, then
    kept."""
    from keylfd.study.collect.protocol import TeacherLog, teach_until_satisfied
    from keylfd.study.results import demonstration_counts

    profile = with_profile(teacher("T6"), tilt_deg=25.0)
    store, perc, session = _session(tmp_path, "T6", "pour")
    log = TeacherLog("T6")
    teach_until_satisfied(session, perc, log, profile, "pour", 1, "kinesthetic", 1, (0, 5, 2, 1, 1),
                          max_redos=1)
    rows = store.list_demos()
    assert [r["status"] for r in rows] == ["abandoned", "complete"]
    assert rows[0]["reason"].startswith("redone: the teacher saw") and "still in the cup" in rows[0]["reason"]
    assert all(r["outcome"] is not None and r["outcome"]["success"] is False for r in rows)
    assert rows[1]["outcome"]["quantities"]["beans_in_cup"] > 10
    assert [(d["attempt"], d["kept"]) for d in log.demos] == [(0, False), (1, True)]
    counts = demonstration_counts([{**d, "teacher": "T6"} for d in log.demos], "pour")
    assert (counts["successful"], counts["failed_kept"], counts["redone"]) == (0, 1, 1)
    assert counts["per_teacher"]["T6"]["redone"] == 1 and counts["by_kind"]["kinesthetic"]["failed_kept"] == 1
    session.close()
    store.close()


def test_waiting_until_still_lets_a_dropped_lid_come_to_rest_within_the_cap():
    from keylfd.sim.still import is_still, wait_until_still

    world = make_world("close_box", 1, teacher("T1"), seed=6)
    try:
        scene = world.scene
        adr = world.model.jnt_qposadr[world.model.joint("box_hinge").id]
        world.data.qpos[adr] = np.radians(60.0)  # lifted past its rest: it falls shut
        world.advance(0.05)
        assert not is_still(world)
        t = wait_until_still(world, 0.1)
        assert t <= 0.1 + 0.05 + 1e-9 and not is_still(world), "the cap holds"
        t = wait_until_still(world, 3.0)
        assert 0.0 < t < 3.0 and is_still(world)
        assert scene.lid_angle_deg(world) < 5.0
    finally:
        world.close()


def test_an_execution_whose_object_is_never_seen_is_judged_failed_not_an_error(monkeypatch):
    """The object hidden from the camera throughout: verdict "failed: object not observed", -inf, physics
    still judges."""
    import math

    from keylfd.errors import ObjectNotFound
    from keylfd.study.trials import trial as trials

    def hidden(self, cloud, near=None):
        raise ObjectNotFound("no object on the table (hidden for the test)")

    monkeypatch.setattr(trials.TrackingPerceiver, "__call__", hidden)
    # no model needed: nothing is planned without an object
    out = trials.run_trial(None, "close_box", 1, seed=3)
    assert out.verdict == trials.NOT_OBSERVED == "failed: object not observed"
    assert out.log_likelihood == -math.inf and out.observations.shape == (0, trials.N_FEATURES)
    assert out.success is False and out.quantities["object_observed"] == 0.0


def test_touch_practice_last_keyframe_finds_no_blocks_because_none_is_in_view(tmp_path, monkeypatch):
    """Why every teacher's kinesthetic touch practice is dropped at "end here" (pose 1, blocks side by side
    along y).

    Physics ground truth (the renderer's segmentation): at the last keyframe the robot's hand, 10 cm above the
    blue block, hides it, and the teacher's forearm -- they stand on the robot's right (-y) and hold its wrist
    --
    lies over the red one.  Perception does not throw visible blocks away (test_perception_segment.py); there
    are
    none to see.
    """
    import keylfd.study.collect.protocol as protocol

    profile = teacher("T1")
    store, perc, session = _session(tmp_path, "T1", "touch")
    world = make_world("touch", 1, profile, seed=derived_seed(0, 0, 0, 1, 0))
    session.robot = session.camera = world
    perc.expect_placement("touch", 1)
    m = world.model
    blocks = [[g for g in range(m.ngeom) if m.geom_bodyid[g] == m.body(f"block{i}").id] for i in range(2)]
    visible = {}
    said = protocol._mark

    def mark(s, text):
        if text == "end here":
            visible.update({i: int(world.camera.geom_pixels(g).sum()) for i, g in enumerate(blocks)})
        return said(s, text)

    monkeypatch.setattr(protocol, "_mark", mark)
    path = kinesthetic_path(profile, "touch", np.random.default_rng(0))
    ok, why, _ = give_kinesthetic(session, world, profile, "touch", path)
    assert not ok and "no object" in why, why
    # fewer pixels of both blocks than perception's smallest object
    assert visible[0] + visible[1] < 100, visible
    world.close()
    store.close()
