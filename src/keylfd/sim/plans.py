"""The motions the World's arm tracks: :class:`Plan`, made from a trajectory or a straight line.

A plan is what :class:`keylfd.sim.control.ArmController` tracks: end-effector poses at
times, robot frame, quaternions (w, x, y, z) with continuous signs, and optionally the
IK solution of every pose (:meth:`keylfd.sim.ik.Kinematics.solve_chain`).  The World makes
one from a :class:`keylfd.robot.TrajectoryLike` (``follow``), and quintic-timed straight
lines for ``move_to``, ``guide`` and the approach to a trajectory's first pose.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.spatial.transform import Rotation, Slerp

from keylfd.errors import DataError
from keylfd.execution.poses import check_pose
from keylfd.robot import TrajectoryLike

#: How ``follow`` brings the arm to a trajectory's first pose: peak speeds (m/s, rad/s), sample period (s).
APPROACH_SPEED, APPROACH_ANGULAR_SPEED, APPROACH_DT = 0.2, 1.0, 0.01


@dataclass(frozen=True, eq=False)
class Plan:
    """A motion to execute: end-effector poses at times, optionally with pre-solved joints.

    Attributes
    ----------
    times : array, shape (S,)
        Strictly increasing, seconds from the start of the motion (``times[0] == 0``).
    poses : array, shape (S, 7)
        Robot-frame poses, unit quaternions with continuous signs.
    keyframe_index : array of int, shape (K,)
    q : array, shape (S, n) or None
        IK solution of every pose (the posture reference); None: hold the current one.
    """

    times: np.ndarray
    poses: np.ndarray
    keyframe_index: np.ndarray
    q: np.ndarray | None = None


def straight_line(
    start: np.ndarray, goal: np.ndarray, speed: float, angular_speed: float, dt: float = 0.05
) -> Plan:
    """Quintic-timed straight line (slerp in orientation) from ``start`` to ``goal`` (both (7,)).

    The duration makes the peak speed ``speed`` m/s and ``angular_speed`` rad/s.
    """
    dist = float(np.linalg.norm(goal[:3] - start[:3]))
    r0 = Rotation.from_quat(start[3:], scalar_first=True)
    r1 = Rotation.from_quat(goal[3:], scalar_first=True)
    angle = float((r0.inv() * r1).magnitude())
    duration = max(1.875 * dist / speed, 1.875 * angle / angular_speed, 0.1)
    n = max(2, int(np.ceil(duration / dt)) + 1)
    times = np.linspace(0.0, duration, n)
    tau = times / duration
    s = 10 * tau**3 - 15 * tau**4 + 6 * tau**5
    pos = start[:3] + s[:, None] * (goal[:3] - start[:3])
    rots = Slerp([0.0, 1.0], Rotation.concatenate([r0, r1]))(s)
    quats = _continuous(rots.as_quat(scalar_first=True))
    return Plan(times, np.concatenate([pos, quats], axis=1), np.array([0, n - 1]))


def approach_plan(current: np.ndarray, first: np.ndarray) -> Plan | None:
    """A straight move from ``current`` to ``first`` (both (7,)), sampled densely enough for warm-started IK.

    None when the arm is already there (within 2 mm and 1 deg).
    """
    dp, da = pose_distance(current, first)
    if dp < 2e-3 and da < np.radians(1.0):
        return None
    return straight_line(current, first, APPROACH_SPEED, APPROACH_ANGULAR_SPEED, dt=APPROACH_DT)


def plan_from_trajectory(traj: TrajectoryLike) -> Plan:
    """The plan of a robot-frame trajectory, its times shifted to start at 0.

    Raises :class:`DataError` naming what is wrong with the trajectory.
    """
    frame = getattr(traj, "frame", None)
    if frame != "robot":
        raise DataError(
            f"follow: trajectory frame must be 'robot' (convert object-frame keyframes first), got {frame!r}"
        )
    times = np.asarray(traj.times, dtype=float)
    pos = np.asarray(traj.positions, dtype=float)
    quat = np.asarray(traj.quaternions, dtype=float)
    kf = np.asarray(traj.keyframe_index)
    s = len(times)
    if times.ndim != 1 or s == 0 or pos.shape != (s, 3) or quat.shape != (s, 4):
        raise DataError(
            "follow: expected times (S,), positions (S, 3), quaternions (S, 4); "
            f"got {times.shape}, {pos.shape}, {quat.shape}"
        )
    if not np.all(np.isfinite(times)) or np.any(np.diff(times) <= 0):
        raise DataError("follow: trajectory times must be finite and strictly increasing")
    if kf.ndim != 1 or (kf.size and not _is_sample_index(kf, s)):
        raise DataError(f"follow: keyframe_index must be increasing sample indices in 0..{s - 1}")
    poses = check_pose(np.concatenate([pos, quat], axis=1), "follow: trajectory")
    for i in range(1, s):
        if np.dot(poses[i - 1, 3:], poses[i, 3:]) < 0:
            poses[i, 3:] = -poses[i, 3:]
    return Plan(times - times[0], poses, kf.astype(int))


def pose_distance(a: np.ndarray, b: np.ndarray) -> tuple[float, float]:
    """Distance (m) and rotation angle (rad) between two poses (7,)."""
    angle = 2 * np.arccos(min(1.0, abs(float(np.dot(a[3:], b[3:])))))
    return float(np.linalg.norm(a[:3] - b[:3])), float(angle)


def _is_sample_index(kf: np.ndarray, s: int) -> bool:
    """Whether ``kf`` (non-empty, 1-D) are increasing integer indices into ``s`` samples."""
    if not np.issubdtype(kf.dtype, np.integer):
        return False
    return bool(kf.min() >= 0 and kf.max() < s and np.all(np.diff(kf) >= 0))


def _continuous(q: np.ndarray) -> np.ndarray:
    q = q.copy()
    for i in range(1, len(q)):
        if np.dot(q[i - 1], q[i]) < 0:
            q[i] = -q[i]
    return q
