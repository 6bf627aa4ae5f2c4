"""Scripted experts: keyframes in the object frame that solve every skill from every pose.

They prove the scenes solvable and serve the tests; the learner never sees them.
Each expert is a short list of end-effector keyframes in the scene's object frame
(see :mod:`keylfd.sim.scene`), splined by :func:`keylfd.execution.trajectory.spline`,
placed by the scene's true object pose and tracked by the World's arm.

Tool orientation: the fingers point down (tool z = -object z), pitched
forward towards the object's +x where a skill needs it (close_box), and close
along the object's y; of the two finger yaws that are the same for a
symmetric two-finger hand, the one nearer the arm's current orientation is
used.  The pour starts from the orientation that holds the cup upright
(:func:`keylfd.sim.scenes.pour.upright_hand`, fingers down) turned 90 deg
about z in the bowl frame, and pitches the hand back by ~120 deg
(:func:`keylfd.sim.scenes.pour.pour_orientation`; mostly wrist joint 6, which
has room that way) so that the cup's opening turns towards the bowl's +y.

Where the experts start: each trajectory begins at the arm's current pose with
one quintic segment to the first keyframe, so that the World checks and tracks
the approach as densely as the rest.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.spatial.transform import Rotation

from keylfd.execution import poses
from keylfd.errors import InvalidChoiceError
from keylfd.robot import TrackingReport
from keylfd.sim.scene import Outcome
from keylfd.sim.scenes import close_box, pour
from keylfd.execution.trajectory import Trajectory, spline

#: Fingers down, closing along the object's y: tool axes x = -x_o, y = y_o, z = -z_o.
DOWN = Rotation.from_matrix(np.diag([-1.0, 1.0, -1.0]))
#: Seconds the arm holds its final pose so that lids and beans come to rest before the verdict.
SETTLE_SECONDS = {"touch": 0.2, "close_box": 1.0, "pour": 1.2}
#: Skills done with closed fingers (open fingers straddle a 4 cm block and splay on a lid).
CLOSED_HAND = ("touch", "close_box")
SPEED = 0.15  # m/s average along the keyframes
ANGULAR_SPEED = 1.2  # rad/s


def _pose(position, rot: Rotation) -> np.ndarray:
    return poses.pose_from_parts(np.asarray(position, dtype=float), rot)


def touch_keyframes() -> np.ndarray:
    """Above, on (3 mm into) and above the first block, then the second; shape (6, 7), object frame."""
    from keylfd.sim.scenes.touch import BLOCK, SPACING

    top = BLOCK / 2  # object-frame z of the block tops (the frame is at half the block height)
    out = []
    for x in (-SPACING / 2, SPACING / 2):
        above, on = _pose([x, 0, top + 0.06], DOWN), _pose([x, 0, top + 0.003], DOWN)
        out += [above, on, above]
    return np.array(out)


def pitched_down(pitch_deg: float) -> Rotation:
    """Fingers down and tilted forward (towards the object's +x) by ``pitch_deg``, closing along y."""
    p = np.radians(pitch_deg)
    z = np.array([np.sin(p), 0.0, -np.cos(p)])
    y = np.array([0.0, 1.0, 0.0])
    return Rotation.from_matrix(np.column_stack([np.cross(y, z), y, z]))


def close_box_keyframes(clearance: bool = True, pitch_deg: float = 15.0) -> np.ndarray:
    """High behind the lid, down behind/under it, forward against the lid, over the box, press, retreat.

    Built in box coordinates (origin at the bottom centre, x from the hinge to
    the front) and shifted by the object frame's offset with the lid at rest;
    object frame.  The fingers point down and ``pitch_deg`` forward so that the
    wrist stays behind the leaning lid while the fingertips reach under it.
    ``clearance=False`` is the paper's failure: a straight move from low under
    the lid to over the box, which catches the box's back wall.
    """
    if clearance:
        box = [(-0.28, 0.05, 0.45), (-0.26, 0, 0.20), (-0.08, 0, 0.26),
               (0.06, 0, 0.21), (0.06, 0, 0.17), (0.06, 0, 0.35)]
    else:
        box = [(-0.28, 0.05, 0.45), (-0.30, 0, 0.10), (-0.21, 0, 0.10), (0.05, 0, 0.25), (0.05, 0, 0.35)]
    offset = close_box.object_offset()
    rot = pitched_down(pitch_deg)
    return np.array([_pose(np.subtract(p, offset), rot) for p in box])


def pour_keyframes(
    tilt_deg: float = 120.0, back: float = 0.0, height: float = 0.17, yaw_deg: float = 90.0
) -> np.ndarray:
    """Above the bowl, tip the cup by ``tilt_deg``, upright again, up; object frame.

    ``yaw_deg`` turns the whole motion about the bowl's z-axis (the bowl is
    square; 90 deg keeps the wrist well inside its limits from all three poses).
    The cup's opening is next to the tool point, so tipping turns the cup over
    about it: the tool point is ``height`` metres above the bowl frame's origin
    (half the bowl height) and ``back`` metres from the bowl's centre against
    the direction the opening turns to (``back=0.25`` pours beside the bowl).
    """
    yaw = np.radians(yaw_deg)
    upright = pour.upright_hand(yaw)
    tilted = pour.pour_orientation(tilt_deg, yaw)
    # "back" is against the direction the opening turns to (+x of the yawed frame).
    behind = np.array([-np.cos(yaw), -np.sin(yaw), 0.0])
    over = behind * back + [0.0, 0.0, height]
    above = behind * (back + 0.08) + [0.0, 0.0, height + 0.10]
    return np.array([_pose(above, upright), _pose(over, upright), _pose(over, tilted), _pose(over, upright),
                     _pose(above, upright)])


def expert_keyframes(skill: str, **options) -> np.ndarray:
    """The expert's keyframes for ``skill``, shape (K, 7), object frame; see the per-skill functions."""
    table = {"touch": touch_keyframes, "close_box": close_box_keyframes, "pour": pour_keyframes}
    if skill not in table:
        raise InvalidChoiceError("skill", skill, sorted(table))
    return table[skill](**options)


#: Skills done with the bare two-finger hand, which is symmetric under a half turn about the tool z-axis
#: (pour is not: the hand holds the cup on one side).
HALF_TURN_SYMMETRIC = ("touch", "close_box")


def facing(skill: str, keyframes: np.ndarray, object_pose: np.ndarray, reference: np.ndarray) -> np.ndarray:
    """Keyframes (K, 7) turned by 180 deg about the tool z-axis if that brings them nearer ``reference`` (7,).

    Only for the skills of :data:`HALF_TURN_SYMMETRIC`, where the turn changes nothing the hand does
    and only spares the wrist; other skills' keyframes are returned as they are.
    """
    if skill not in HALF_TURN_SYMMETRIC:
        return keyframes
    flipped = poses.compose(keyframes, np.array([0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 1.0]))
    placed = [poses.object_to_robot(object_pose, k[0]) for k in (keyframes, flipped)]
    errs = [float(poses.pose_error(p, reference)[1]) for p in placed]
    return keyframes if errs[0] <= errs[1] else flipped


@dataclass(frozen=True)
class ExpertRun:
    """What an expert execution produced: the outcome after settling, the tracking report, the trajectory."""

    outcome: Outcome
    report: TrackingReport
    trajectory: Trajectory


def expert_trajectory(skill: str, object_pose: np.ndarray, start: np.ndarray | None = None,
                      **options) -> Trajectory:
    """Robot-frame expert trajectory for an object at ``object_pose`` (7,).

    With ``start`` (the current end-effector pose, (7,)) the trajectory begins
    there with one extra segment to the first keyframe (the World checks
    reachability sample by sample from where the arm is, so a dense approach
    is checked like the rest), and the finger yaw is chosen to spare the wrist.
    """
    kf = expert_keyframes(skill, **options)
    if start is not None:
        kf = facing(skill, kf, object_pose, start)
    placed = poses.object_to_robot(object_pose, kf)
    if start is not None:
        placed = np.vstack([poses.check_pose(start, "start"), placed])
    return spline(placed, v_avg=SPEED, dt=0.01, angular_speed=ANGULAR_SPEED, frame="robot")


def prepare_hand(world) -> None:
    """Close the gripper for the skills done with closed fingers; else leave it open (holding the cup)."""
    if world.scene.name in CLOSED_HAND:
        world.close_hand()


def settle(world, seconds: float) -> None:
    """Hold the arm still for ``seconds`` of simulated time (lids fall, beans come to rest)."""
    world.step(int(round(seconds / world.timestep)))


def run_expert(world, settle_seconds: float | None = None, **options) -> ExpertRun:
    """Execute the expert of ``world.scene`` from the arm's current pose, let things settle, judge.

    Parameters
    ----------
    world : keylfd.sim.world.World
        Freshly reset (the expert starts from wherever the arm is).
    settle_seconds : float or None
        Hold time after the motion; default ``SETTLE_SECONDS`` of the skill.
    **options
        Passed to the skill's keyframe function (e.g. ``tilt_deg=30`` for pour,
        ``clearance=False`` for close_box).
    """
    skill = world.scene.name
    prepare_hand(world)
    traj = expert_trajectory(skill, world.object_pose(), world.ee_pose(), **options)
    report = world.follow(traj)
    settle(world, SETTLE_SECONDS[skill] if settle_seconds is None else settle_seconds)
    return ExpertRun(world.outcome(), report, traj)
