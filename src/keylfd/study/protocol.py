"""The data-collection protocol of the paper's Sec. 5.2, with simulated teachers in the simulated world.

Per teacher, one teaching session (:class:`keylfd.teach.session.Session`, every
step a spoken command through ``Session.handle``) into the teacher's own
session store:

1. practice: touch, one kinesthetic then one goal-only demonstration (pose 1);
2. per evaluation skill, in counterbalanced order (even-numbered teachers
   start with close_box, odd ones with the other skill), for each of the three
   object poses: one goal-only and then two kinesthetic demonstrations.

A demonstration with an unusable keyframe (the object not found, or fewer than
``min_visible`` of the points seen before -- e.g. the teacher's hand over it)
is abandoned and reported as a :class:`~keylfd.study.results.Dropped` entry.

Goal keyframes
--------------
The session's perceiver is a :class:`TrackingPerceiver`: within a
demonstration it tracks the object from keyframe to keyframe and expresses the
centroid and yaw relative to the first keyframe's box (as
:func:`keylfd.perception.goal_sequence` does), so the vectors in the store are
the goal keyframes the learner needs.  A square box or a block pair looks the
same after a quarter / half turn; which of those frames is "the box frame" is
the experimenter's convention: the one nearest the yaw at which the
experimenter placed the object (the pose's nominal yaw).
"""

from __future__ import annotations

import logging
import time
from dataclasses import dataclass, field
from pathlib import Path

import mujoco
import numpy as np

from keylfd import poses
from keylfd.sim.scenes import close_box, make_scene
from keylfd.sim.world import World
from keylfd.study.results import Dropped
from keylfd.study.hand import WithTeacherHand
from keylfd.study.teachers import (BLOCK, PARKED, SPACING, GoalSchedule, TeacherPath, TeacherProfile, goal_schedule,
                                   kinesthetic_path)
from keylfd.study.trials import SKILL_CODES, TrackingPerceiver, derived_seed
from keylfd.teach.session import Mode, Session, State
from keylfd.teach.store import Store

log = logging.getLogger(__name__)

PRACTICE = "touch"
POSES = (1, 2, 3)
#: Per object pose: one goal-only demonstration, then two kinesthetic ones (Sec. 5.2).
PER_POSE = ("goal_only", "kinesthetic", "kinesthetic")


# -- how a teacher gives a demonstration through the teaching session ---------------------------

#: Guide steps along the teacher's path (m) and the teacher's hand speed (m/s).
GUIDE_STEP = 0.04
GUIDE_SPEED = 0.35
#: Lid angle steps (deg) and physics steps per angle step while the hand closes the lid.
LID_STEP_DEG = 6.0
LID_SUBSTEPS = 10
#: Pushes a teacher adds when the lid is still open at the end of their path.
MAX_EXTRA_PUSHES = 2
#: Seconds a teacher holds the cup fully tipped (pour).
POUR_WAIT = 1.0
_GRIP_YAW = -np.pi / 2  # kinesthetic: the teacher stands on the robot's right (-y); forearm that way
_OPPOSITE_YAW = 0.0  # goal-only: the teacher stands across the table (+x)


def _dense(placed: np.ndarray, step: float) -> tuple[np.ndarray, list[int]]:
    """Samples every ``step`` metres along a spline through ``placed`` (M, 7); indices of the moments."""
    from keylfd.trajectory import spline

    traj = spline(placed, v_avg=0.15, dt=0.01, angular_speed=1.2, frame="robot")
    pts = np.hstack([traj.positions, traj.quaternions])
    keys = [int(i) for i in traj.keyframe_index]
    picked: list[int] = [0]
    travelled = 0.0
    for i in range(1, len(pts)):
        travelled += float(np.linalg.norm(pts[i, :3] - pts[i - 1, :3]))
        if travelled >= step or i in keys:
            picked.append(i)
            travelled = 0.0
    moment_at = [picked.index(k) for k in keys]
    return pts[picked], moment_at


def _hand_on_arm(world, profile: TeacherProfile) -> None:
    scene = world.scene
    if isinstance(scene, WithTeacherHand):
        scene.place_hand(world, world.ee_pose()[:3] + [0.0, 0.0, profile.grip_height], _GRIP_YAW)


def _park(world) -> None:
    if isinstance(world.scene, WithTeacherHand):
        world.scene.place_hand(world, PARKED, 0.0)
        world.scene.place_body(world, PARKED)


def _mark(session, text: str) -> tuple[bool, str]:
    fb = session.handle(text)
    return fb.ok, fb.message


def give_kinesthetic(session, world, profile: TeacherProfile, skill: str, path: TeacherPath
                     ) -> tuple[bool, str, int]:
    """Guide the compliant arm along the teacher's path, marking the path's marked moments.

    The path is placed by the object pose the teacher sees (the true one).  At
    the end of a close_box path a teacher who sees the lid still open pushes it
    down again before saying "end here" (up to ``MAX_EXTRA_PUSHES`` times).
    Returns (ok, reason if not, keyframes marked).
    """
    from keylfd.sim.expert import CLOSED_HAND, facing

    obj = world.object_pose()
    kf = facing(skill, path.poses, obj, world.ee_pose())
    placed = poses.object_to_robot(obj, kf)
    dense, moment_at = _dense(placed, GUIDE_STEP)
    for text in ("I will guide you", "close your hand" if skill in CLOSED_HAND else "open your hand",
                 "release your arm"):
        ok, msg = _mark(session, text)
        if not ok:
            return False, msg, 0
    world.guide(dense[0], speed=GUIDE_SPEED)
    _hand_on_arm(world, profile)
    ok, msg = _mark(session, "start here")
    if not ok:
        return False, f"keyframe 1: {msg}", 0
    marks = {moment_at[m]: m for m in path.marked}
    moment_names = {moment_at[m]: name for m, name in enumerate(path.names)}
    last = len(dense) - 1
    n = 1
    for i in range(1, len(dense)):
        if i == last and skill == "close_box":
            _keep_pushing(world, obj, kf, profile)
        world.guide(dense[i], speed=GUIDE_SPEED)
        _hand_on_arm(world, profile)
        if i in moment_names and moment_names[i] == "tilted":
            world.advance(POUR_WAIT)  # the teacher holds the cup tipped until the beans are out
        if i in marks:
            ok, msg = _mark(session, "end here" if i == last else "go here")
            n += 1
            if not ok:
                _park(world)
                return False, f"keyframe {n} ({path.names[marks[i]]}): {msg}", n - 1
    _park(world)
    _mark(session, "hold your arm")
    return True, "", n


def _keep_pushing(world, obj: np.ndarray, kf: np.ndarray, profile: TeacherProfile) -> None:
    """A teacher who sees the lid still open presses it down over the box's middle (what a human does)."""
    scene = world.scene
    for _ in range(MAX_EXTRA_PUSHES):
        if scene.lid_angle_deg(world) < close_box.CLOSED_DEG:
            return
        rot = kf[-1, 3:]
        offset = close_box.object_offset()
        for p in ((0.0, 0.0, 0.30), (0.0, 0.0, 0.165), (0.0, 0.0, 0.30)):
            pose = np.concatenate([np.subtract(p, offset), rot])
            world.guide(poses.object_to_robot(obj, pose), speed=GUIDE_SPEED)
            _hand_on_arm(world, profile)


def _hinge_adr(world) -> int:
    j = mujoco.mj_name2id(world.model, mujoco.mjtObj.mjOBJ_JOINT, "box_hinge")
    return int(world.model.jnt_qposadr[j]), int(world.model.jnt_dofadr[j])


def _lid_edge(world, angle_deg: float) -> np.ndarray:
    """Robot-frame position of the middle of the lid's front edge at ``angle_deg``."""
    box = world.scene.box_pose(world)
    a = np.radians(angle_deg)
    local = np.array([-close_box.SIZE[0] / 2 + close_box.SIZE[0] * np.cos(a), 0.0,
                      close_box.SIZE[2] + close_box.SIZE[0] * np.sin(a)])
    return poses.object_to_robot(box, np.concatenate([local, [1.0, 0, 0, 0]]))[:3]


def _place_goal_hand(world, profile: TeacherProfile, skill: str, value: float, lean: bool) -> None:
    scene = world.scene
    obj = world.object_pose()
    if lean:  # leaning right over the object, upper body low above it
        scene.place_body(world, obj[:3] + [-0.2, 0.0, 0.35])  # above the open lid, too
        return
    scene.place_body(world, PARKED)
    if skill == "close_box":
        where = _lid_edge(world, value) + [0.0, 0.0, profile.hand_height]
    else:  # touch: the fingertip goes over the red block, down, over to the blue block, down
        ends = poses.object_to_robot(obj, np.array([[-SPACING / 2, 0, 0, 1, 0, 0, 0], [SPACING / 2, 0, 0, 1, 0, 0, 0]]))
        x = np.clip(value * 2.0 - 0.25, 0.0, 1.0)
        down = 1.0 - min(1.0, abs((value % 0.5) - 0.25) / 0.1)
        where = ends[0, :3] + x * (ends[1, :3] - ends[0, :3]) + [0.0, 0.0, BLOCK + 0.1 - 0.08 * down]
    # The forearm leaves the object radially (an elbow keeps it off what the hand works on),
    # towards the teacher's side of the table.
    out = where[:2] - obj[:2] + [0.05, 0.0]
    scene.place_hand(world, where, float(np.arctan2(out[1], out[0])))


def give_goal_only(session, world, profile: TeacherProfile, skill: str, schedule: GoalSchedule
                   ) -> tuple[bool, str, int]:
    """The teacher does the task with their own hand in view; only goal keyframes are recorded.

    close_box: the hand takes the lid through the schedule's angles (driving the
    hinge kinematically, the hand following the lid's edge) and lets go when it
    is shut; the box itself is simulated throughout.
    """
    ok, msg = _mark(session, "watch me do it")
    if not ok:
        return False, msg, 0
    if skill == "pour":
        return _goal_only_pour(session, world, profile, schedule)
    n = 0
    adr = _hinge_adr(world) if skill == "close_box" else None
    angle = schedule.values[0]
    for i, value in enumerate(schedule.values):
        if adr is not None:
            while angle > value + 1e-9:
                angle = max(value, angle - LID_STEP_DEG)
                for _ in range(LID_SUBSTEPS):
                    world.data.qpos[adr[0]] = np.radians(angle)
                    world.data.qvel[adr[1]] = 0.0
                    world.step(1)
                _place_goal_hand(world, profile, skill, angle, False)
            if i == len(schedule.values) - 1:
                world.advance(0.3)  # the hand lets go; the lid rests on the box
        _place_goal_hand(world, profile, skill, value, schedule.lean_at == i)
        if i in schedule.marked:
            text = "start here" if i == 0 else "end here" if i == len(schedule.values) - 1 else "go here"
            ok, msg = _mark(session, text)
            n += 1
            if not ok:
                _park(world)
                return False, f"goal-only keyframe {n} ({schedule.names[i]}): {msg}", n - 1
    _park(world)
    return True, "", n


@dataclass
class TeacherLog:
    """What one teacher's session produced besides the store: drops and timings (seconds of wall time)."""

    teacher: str
    dropped: list[Dropped] = field(default_factory=list)
    timings: list[dict] = field(default_factory=list)
    n_complete: int = 0


def skill_order(index: int, skills: tuple[str, ...]) -> tuple[str, ...]:
    """Counterbalanced order of the evaluation skills: teachers 0, 2, ... as given, 1, 3, ... reversed."""
    return tuple(skills) if index % 2 == 0 else tuple(reversed(skills))


def make_world(skill: str, pose: int, profile: TeacherProfile, seed: int) -> World:
    """A world with ``skill``'s scene at ``pose`` (seeded jitter) and ``profile``'s hand."""
    scene = WithTeacherHand(make_scene(skill, pose, seed=derived_seed(seed, 1)), profile.hand_size)
    return World(scene, seed=derived_seed(seed, 2))


def collect_teacher(profile: TeacherProfile, index: int, store_path: str | Path, skills: tuple[str, ...],
                    seed: int, practice: bool = True) -> TeacherLog:
    """Run one teacher's whole session (practice, then every skill's 9 demonstrations) into a new store.

    Parameters
    ----------
    profile : TeacherProfile
    index : int
        The teacher's position in the study (counterbalancing, seeds).
    store_path : path
        The teacher's session store (SQLite; must not exist yet, or is extended).
    skills : tuple of str
        Evaluation skills, before counterbalancing.
    seed : int
        Root seed of the study.
    """
    order = ((PRACTICE,) if practice else ()) + skill_order(index, skills)
    store = Store(store_path)
    perceiver = TrackingPerceiver()
    out = TeacherLog(profile.name)
    session = Session(None, None, store, teacher=profile.name, skills=order, perceive=perceiver)
    try:
        _say(session, "let's begin the experiment")
        for skill in order:
            _say(session, "let's learn a new skill")
            plan = [(1, "kinesthetic"), (1, "goal_only")] if skill == PRACTICE else \
                [(p, kind) for p in POSES for kind in PER_POSE]
            for n, (pose, kind) in enumerate(plan):
                s = derived_seed(seed, index, SKILL_CODES[skill], pose, n)
                rng = np.random.default_rng(s)
                t0 = time.perf_counter()
                world = make_world(skill, pose, profile, s)
                session.robot = session.camera = world
                perceiver.expect_placement(skill, pose)
                if kind == "kinesthetic":
                    path = kinesthetic_path(profile, skill, rng)
                    ok, why, k = give_kinesthetic(session, world, profile, skill, path)
                else:
                    sched = goal_schedule(profile, skill, pose, rng)
                    ok, why, k = give_goal_only(session, world, profile, skill, sched)
                out.timings.append({"skill": skill, "pose": pose, "kind": kind, "keyframes": k,
                                    "seconds": time.perf_counter() - t0, "sim_seconds": world.time})
                if ok:
                    out.n_complete += 1
                else:
                    abandon(session, why)
                    if skill != PRACTICE:
                        out.dropped.append(Dropped(profile.name, skill, why, kind, n))
                    log.warning("%s %s pose %d %s demonstration dropped: %s", profile.name, skill, pose, kind, why)
                world.close()
    finally:
        session.close()
        store.close()
    return out


def _say(session: Session, text: str) -> None:
    fb = session.handle(text)
    if not fb.ok:
        raise RuntimeError(f"protocol: {text!r} refused: {fb.message}")


def abandon(session: Session, reason: str) -> None:
    """Give up the demonstration in progress (marked abandoned in the store) and hold the arm again."""
    session.abandon(reason)
    if session.robot is not None and getattr(session.robot.controller, "compliant", False):
        session.robot.set_compliant(False)


def _goal_only_pour(session, world, profile: TeacherProfile, schedule: GoalSchedule) -> tuple[bool, str, int]:
    """The teacher pours from their own cup, moving it as a hand would, through the schedule's poses."""
    scene = world.scene
    bowl = world.object_pose()
    placed = poses.object_to_robot(bowl, schedule.poses)
    scene.take_beans(world, placed[0])
    world.advance(0.2)  # the beans settle in the cup
    n = 0
    for i in range(len(placed)):
        if i > 0:
            _carry_cup(world, profile, placed[i - 1], placed[i])
        if schedule.names[i] == "tilted":
            _hold_cup(world, profile, placed[i], POUR_WAIT)
        if schedule.lean_at == i:
            scene.place_body(world, bowl[:3] + [-0.2, 0.0, 0.35])
        if i in schedule.marked:
            text = "start here" if i == 0 else "end here" if i == len(placed) - 1 else "go here"
            ok, msg = _mark(session, text)
            n += 1
            if not ok:
                _park(world)
                return False, f"goal-only keyframe {n} ({schedule.names[i]}): {msg}", n - 1
        scene.place_body(world, PARKED)
    _park(world)
    return True, "", n


def _cup_hand(world, profile: TeacherProfile, tool: np.ndarray) -> None:
    world.scene.place_cup(world, tool)
    world.scene.place_hand(world, tool[:3] + [0.0, 0.0, profile.hand_height], _OPPOSITE_YAW)


def _carry_cup(world, profile: TeacherProfile, a: np.ndarray, b: np.ndarray, speed: float = 0.25,
               angular_speed: float = 1.5) -> None:
    """Move the teacher's cup from tool pose ``a`` to ``b`` in control ticks (smoothly, so beans stay in)."""
    dist = float(np.linalg.norm(b[:3] - a[:3]))
    angle = float(poses.pose_error(a, b)[1])
    ticks = max(2, int(np.ceil(max(dist / speed, angle / angular_speed) / world.control_dt)))
    q = poses.rotation(np.stack([a, b]))
    from scipy.spatial.transform import Slerp

    slerp = Slerp([0.0, 1.0], q)
    for k in range(1, ticks + 1):
        s = 0.5 - 0.5 * np.cos(np.pi * k / ticks)
        tool = np.concatenate([a[:3] + s * (b[:3] - a[:3]), slerp([s]).as_quat(scalar_first=True)[0]])
        _cup_hand(world, profile, tool)
        world.step(world.control_substeps)


def _hold_cup(world, profile: TeacherProfile, tool: np.ndarray, seconds: float) -> None:
    _cup_hand(world, profile, tool)
    world.step(int(round(seconds / world.timestep)))
