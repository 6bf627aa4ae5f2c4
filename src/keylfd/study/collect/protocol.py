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

The teacher says "end here" when the result is there to see (they wait until
the scene has come to rest, :mod:`keylfd.study.collect.watching`), and redoes a
kinesthetic demonstration they see fail (at most ``MAX_REDOS`` times; the
failed one stays in the store, abandoned with what the teacher saw).  Every
finished demonstration's physics outcome is stored with it.  Goal-only
demonstrations are in :mod:`keylfd.study.collect.goal_only`.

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

import numpy as np

from keylfd.execution import poses
from keylfd.sim.scenes import close_box, make_scene
from keylfd.sim.world import World
from keylfd.study.collect.goal_only import POUR_WAIT, give_goal_only, park as _park, mark as _mark
from keylfd.study.results import Dropped
from keylfd.sim.scenes.teacher_hand import WithTeacherHand
from keylfd.study.collect.teachers import TeacherPath, TeacherProfile, goal_schedule, kinesthetic_path
from keylfd.study.seeds import SKILL_CODES, derived_seed
from keylfd.study.collect.tracking import TrackingPerceiver
from keylfd.study.collect.watching import MAX_REDOS, Glance, wait_for_result
from keylfd.teach.session import Session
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
#: Pushes a teacher adds when the lid is still open at the end of their path.
MAX_EXTRA_PUSHES = 2
_GRIP_YAW = -np.pi / 2  # kinesthetic: the teacher stands on the robot's right (-y); forearm that way


def _dense(placed: np.ndarray, step: float) -> tuple[np.ndarray, list[int]]:
    """Samples every ``step`` metres along a spline through ``placed`` (M, 7); indices of the moments."""
    from keylfd.execution.trajectory import spline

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
            if i == last:
                wait_for_result(world)  # "end here" when the result is there to see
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


@dataclass
class TeacherLog:
    """What one teacher's session produced besides the store: drops, redos, outcomes and timings.

    ``demos`` has one entry per demonstration the teacher finished (kept or redone): skill, pose,
    kind, index (position in the session's plan), attempt (0 first, 1.. redos), success (the
    physics outcome, for the study's accounting -- the teacher judged by eye), kept, seen (what
    the teacher saw go wrong, or None).  ``timings`` are seconds of wall time.
    """

    teacher: str
    dropped: list[Dropped] = field(default_factory=list)
    timings: list[dict] = field(default_factory=list)
    n_complete: int = 0
    demos: list[dict] = field(default_factory=list)
    #: Practice (touch) demonstrations dropped: shown, not part of the results.
    practice_dropped: list[Dropped] = field(default_factory=list)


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

    After each finished demonstration its physics outcome is stored with it
    (:meth:`keylfd.teach.store.Store.set_outcome`).  A teacher who sees their own
    kinesthetic demonstration fail (:class:`keylfd.study.collect.watching.Glance`) retracts it
    with what they saw and does it again in a fresh scene, at most ``MAX_REDOS`` times;
    the last try is kept whatever it looks like.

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
    # The session's refusals ("'end here' failed: ...") are this log's drops: the study shows them in one
    # table.
    session_log = logging.getLogger("keylfd.teach.session")
    level = session_log.level
    session_log.setLevel(logging.ERROR)
    try:
        _say(session, "let's begin the experiment")
        for skill in order:
            _say(session, "let's learn a new skill")
            plan = [(1, "kinesthetic"), (1, "goal_only")] if skill == PRACTICE else \
                [(p, kind) for p in POSES for kind in PER_POSE]
            for n, (pose, kind) in enumerate(plan):
                teach_until_satisfied(session, perceiver, out, profile, skill, pose, kind, n,
                                      (seed, index, SKILL_CODES[skill], pose, n))
    finally:
        session_log.setLevel(level)
        session.close()
        store.close()
    return out


def teach_until_satisfied(session: Session, perceiver: TrackingPerceiver, out: TeacherLog,
                          profile: TeacherProfile, skill: str, pose: int, kind: str, n: int,
                          seed_parts: tuple[int, ...], max_redos: int = MAX_REDOS) -> None:
    """One planned demonstration, redone while the teacher sees it fail (fresh scene each time).

    Attempt ``a`` is seeded by ``seed_parts + (a,)``.

    The first try's seed is ``derived_seed(*seed_parts)``; at most ``max_redos`` redos, the last try is kept.
    """
    for attempt in range(max_redos + 1):
        parts = tuple(seed_parts) + ((attempt,) if attempt else ())
        if not _demonstrate(session, perceiver, out, profile, skill, pose, kind, n, attempt,
                            derived_seed(*parts), redo_allowed=attempt < max_redos):
            return


def _demonstrate(session: Session, perceiver: TrackingPerceiver, out: TeacherLog, profile: TeacherProfile,
                 skill: str, pose: int, kind: str, n: int, attempt: int, seed: int,
                 redo_allowed: bool) -> bool:
    """One demonstration in a fresh world; True when the teacher saw it fail and will redo it."""
    rng = np.random.default_rng(seed)
    t0 = time.perf_counter()
    world = make_world(skill, pose, profile, seed)
    try:
        session.robot = session.camera = world
        perceiver.expect_placement(skill, pose)
        glance = Glance(world)
        if kind == "kinesthetic":
            ok, why, k = give_kinesthetic(session, world, profile, skill,
                                          kinesthetic_path(profile, skill, rng))
        else:
            ok, why, k = give_goal_only(session, world, profile, skill,
                                        goal_schedule(profile, skill, pose, rng))
        out.timings.append({"skill": skill, "pose": pose, "kind": kind, "keyframes": k, "attempt": attempt,
                            "seconds": time.perf_counter() - t0, "sim_seconds": world.time})
        if not ok:
            abandon(session, why)
            (out.dropped if skill != PRACTICE else out.practice_dropped).append(
                Dropped(profile.name, skill, why, kind, n))
            log.info("%s %s pose %d %s demonstration dropped: %s", profile.name, skill, pose, kind, why)
            return False
        result = world.outcome()  # the physics, recorded for the study; the teacher judges by eye
        demo_id = session.last_demo_id
        session.store.set_outcome(demo_id, {"success": bool(result.success), "reason": result.reason,
                                            "quantities": {k: float(v) for k, v in result.quantities.items()},
                                            "attempt": attempt})
        seen = glance.failure(world) if kind == "kinesthetic" else None
        redo = seen is not None and redo_allowed
        out.demos.append({"skill": skill, "pose": pose, "kind": kind, "index": n, "attempt": attempt,
                          "success": bool(result.success), "kept": not redo, "seen": seen})
        if redo:
            session.store.retract_demo(demo_id, f"redone: the teacher saw {seen}")
            log.info("%s %s pose %d %s demonstration redone: %s", profile.name, skill, pose, kind, seen)
        else:
            out.n_complete += 1
        return redo
    finally:
        world.close()


def _say(session: Session, text: str) -> None:
    fb = session.handle(text)
    if not fb.ok:
        raise RuntimeError(f"protocol: {text!r} refused: {fb.message}")


def abandon(session: Session, reason: str) -> None:
    """Give up the demonstration in progress (marked abandoned in the store) and hold the arm again."""
    session.abandon(reason)
    if session.robot is not None and getattr(session.robot.controller, "compliant", False):
        session.robot.set_compliant(False)
