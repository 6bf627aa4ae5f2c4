"""Motion limits of the arm, and the check every trajectory passes before a robot executes it.

A trajectory is checked whole, before the arm moves: every sample's position
must lie in the workspace, and the end effector's speed and acceleration
between samples (finite differences of the samples as given, the way a
driver sees them) must stay under the limits.  The first offending sample is
named: sample ``i`` is the i-th row of the trajectory (0-based, the i-th data
row of a trajectory CSV); the speed of sample ``i`` is the one needed to reach
it from sample ``i - 1``, so a jump or a spike at row ``i`` is named at ``i``.

:data:`ARM_LIMITS` are the limits of keylfd's arm (Panda kinematics, see
:mod:`keylfd.sim.arm`), below Franka's published Cartesian limits (1.7 m/s,
13 m/s^2, 2.5 rad/s, 25 rad/s^2) and inside its 0.855 m reach.  A real
driver checks the same :func:`check_motion` with its arm's limits.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from keylfd.errors import KeylfdError


class MotionLimitError(KeylfdError):
    """A trajectory that leaves the workspace or exceeds a speed or acceleration limit.

    Attributes
    ----------
    sample : int
        Index of the first offending sample.
    time : float
        Its time in seconds, from the trajectory's first sample.
    """

    def __init__(self, message: str, sample: int, time: float):
        super().__init__(message)
        self.sample = int(sample)
        self.time = float(time)

    def __reduce__(self) -> tuple[object, ...]:
        # Raised in a study worker, it is pickled back to the parent (the default passes the message only).
        return (type(self), (str(self), self.sample, self.time))


@dataclass(frozen=True)
class MotionLimits:
    """Limits of the end effector's motion, robot frame, SI units.

    Parameters
    ----------
    max_speed : float
        Translational speed, m/s.
    max_acceleration : float
        Translational acceleration, m/s^2.
    max_angular_speed : float
        Rotational speed, rad/s.
    max_angular_acceleration : float
        Rotational acceleration, rad/s^2.
    reach : float
        Largest distance of a position from ``reach_centre`` (the shoulder), m.
    reach_centre : tuple of float
        Shoulder position (x, y, z) in the robot frame, m.
    z_range : tuple of float
        Lowest and highest allowed z, m (robot frame; keeps the hand off the
        floor and the base's mounting surface).
    """

    max_speed: float = 1.0
    max_acceleration: float = 10.0
    max_angular_speed: float = 2.5
    max_angular_acceleration: float = 25.0
    reach: float = 0.95
    reach_centre: tuple[float, float, float] = (0.0, 0.0, 0.333)
    z_range: tuple[float, float] = (-0.10, 1.30)


#: Limits of keylfd's own arm (the simulated Panda); what ``World.follow`` enforces.
ARM_LIMITS = MotionLimits()


def _angles(q: np.ndarray) -> np.ndarray:
    """Rotation angle between consecutive unit quaternions (S, 4), shape (S - 1,)."""
    dots = np.abs(np.sum(q[1:] * q[:-1], axis=1))
    return 2.0 * np.arccos(np.clip(dots, 0.0, 1.0))


def check_motion(trajectory, limits: MotionLimits = ARM_LIMITS, where: str = "trajectory") -> None:
    """Refuse a whole trajectory that a robot with ``limits`` must not execute.

    Parameters
    ----------
    trajectory : TrajectoryLike
        ``times`` (S,), ``positions`` (S, 3), ``quaternions`` (S, 4), robot frame.
    limits : MotionLimits
    where : str
        Prefix of the error message (e.g. the file the trajectory came from).

    Raises
    ------
    MotionLimitError
        Naming the first offending sample (index and time), the quantity and the limit.
    """
    t = np.asarray(trajectory.times, dtype=np.float64)
    p = np.asarray(trajectory.positions, dtype=np.float64)
    q = np.asarray(trajectory.quaternions, dtype=np.float64)
    t0 = float(t[0]) if t.size else 0.0
    found: list[tuple[int, str]] = []

    r = np.linalg.norm(p - np.asarray(limits.reach_centre), axis=1)
    z_lo, z_hi = limits.z_range
    out = np.flatnonzero((r > limits.reach) | (p[:, 2] < z_lo) | (p[:, 2] > z_hi))
    if out.size:
        i = int(out[0])
        found.append((i, f"position ({p[i, 0]:.3f}, {p[i, 1]:.3f}, {p[i, 2]:.3f}) m is outside the workspace "
                         f"({r[i]:.3f} m from the shoulder, reach {limits.reach} m; z in {z_lo}..{z_hi} m)"))
    if t.size >= 2:
        dt = np.diff(t)
        # Velocity of sample i (i >= 1): what it takes to get there from sample i - 1.
        v = np.vstack([np.zeros(3), np.diff(p, axis=0) / dt[:, None]])
        w = np.concatenate([[0.0], _angles(q) / dt])
        speed = np.linalg.norm(v, axis=1)
        # Acceleration of sample i (i >= 1): change of velocity on arriving there (0 before the start).
        span = np.concatenate([[dt[0]], 0.5 * (dt[1:] + dt[:-1])])
        acc = np.concatenate([[0.0], np.linalg.norm(np.diff(v, axis=0), axis=1) / span])
        ang_acc = np.concatenate([[0.0], np.abs(np.diff(w)) / span])
        for values, limit, what, unit in ((speed, limits.max_speed, "speed", "m/s"),
                                          (w, limits.max_angular_speed, "angular speed", "rad/s"),
                                          (acc, limits.max_acceleration, "acceleration", "m/s^2"),
                                          (ang_acc, limits.max_angular_acceleration, "angular acceleration",
                                           "rad/s^2")):
            bad = np.flatnonzero(values > limit)
            if bad.size:
                i = int(bad[0])
                message = f"{what} {values[i]:.3g} {unit} exceeds the arm's limit of {limit:g} {unit}"
                found.append((i, message))
    if found:
        i, why = min(found, key=lambda f: f[0])
        raise MotionLimitError(f"{where}: refused before moving: sample {i} (t = {t[i] - t0:.3f} s): {why}",
                               i, t[i] - t0)
