"""Goal-only demonstrations (paper Sec. 3.2) by a simulated teacher: their own hand does the task in view.

Split from :mod:`keylfd.study.collect.protocol` (which gives the kinesthetic ones and
runs the sessions): the teacher's hand takes the lid down, touches the blocks
with a fingertip, or pours from their own cup, and says the commands through
the teaching session.  Before "end here" the teacher waits until the result is
there to see (:func:`keylfd.study.collect.watching.wait_for_result`): the lid resting on
the box, the beans landed.
"""

from __future__ import annotations

import numpy as np

from keylfd.execution import poses
from keylfd.sim.scenes import close_box
from keylfd.sim.scenes.teacher_hand import WithTeacherHand
from keylfd.sim.scenes.teacher_hand import PARKED
from keylfd.study.collect.teachers import BLOCK, SPACING, GoalSchedule, TeacherProfile
from keylfd.study.collect.watching import wait_for_result

#: Lid angle steps (deg) and physics steps per angle step while the hand closes the lid.
LID_STEP_DEG = 6.0
LID_SUBSTEPS = 10
#: Seconds a teacher holds the cup fully tipped (pour).
POUR_WAIT = 1.0
_OPPOSITE_YAW = 0.0  # goal-only: the teacher stands across the table (+x)


def park(world) -> None:
    """The teacher's hand and body out of the view (under the table)."""
    if isinstance(world.scene, WithTeacherHand):
        world.scene.place_hand(world, PARKED, 0.0)
        world.scene.place_body(world, PARKED)


def mark(session, text: str) -> tuple[bool, str]:
    """Say a command; (accepted, the session's answer)."""
    fb = session.handle(text)
    return fb.ok, fb.message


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
        ends = poses.object_to_robot(obj, np.array([[-SPACING / 2, 0, 0, 1, 0, 0, 0],
                                                    [SPACING / 2, 0, 0, 1, 0, 0, 0]]))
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
    ok, msg = mark(session, "watch me do it")
    if not ok:
        return False, msg, 0
    if skill == "pour":
        return _goal_only_pour(session, world, profile, schedule)
    n = 0
    angle = schedule.values[0]
    for i, value in enumerate(schedule.values):
        if skill == "close_box":
            while angle > value + 1e-9:
                angle = max(value, angle - LID_STEP_DEG)
                for _ in range(LID_SUBSTEPS):
                    # The step right after computes what mj_forward would: no forward pass needed.
                    world.scene.set_lid_angle_deg(world, angle, forward=False)
                    world.step(1)
                _place_goal_hand(world, profile, skill, angle, False)
            if i == len(schedule.values) - 1:
                world.advance(0.3)  # the hand lets go; the lid rests on the box
        _place_goal_hand(world, profile, skill, value, schedule.lean_at == i)
        if i in schedule.marked:
            n += 1
            why = _mark_moment(session, world, schedule, i, len(schedule.values) - 1, n)
            if why:
                return False, why, n - 1
    park(world)
    return True, "", n


def _mark_moment(session, world, schedule: GoalSchedule, i: int, last: int, n: int) -> str:
    """Say the command for marked moment ``i`` (keyframe ``n``); why it failed (hand parked), else ""."""
    text = "start here" if i == 0 else "end here" if i == last else "go here"
    if text == "end here":
        wait_for_result(world)  # the result there to see: lid resting, beans landed
    ok, msg = mark(session, text)
    if ok:
        return ""
    park(world)
    return f"goal-only keyframe {n} ({schedule.names[i]}): {msg}"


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
            n += 1
            why = _mark_moment(session, world, schedule, i, len(placed) - 1, n)
            if why:
                return False, why, n - 1
        scene.place_body(world, PARKED)
    park(world)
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
