"""Trying a learned skill: plan from the perceived object, execute, monitor the goal keyframes.

The object pose comes from perceiving the scene now; the trajectory is the
action model's most likely state path from the state nearest the arm's
current pose (``Skill.plan``); at every keyframe of the executed trajectory
the camera is read and perception's feature vector becomes one observation
for the goal model's verdict (``Skill.monitor``).  A keyframe where perception
finds no object (e.g. the arm occludes it) gives no observation and is
counted as missing rather than stopping the arm.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from keylfd import poses
from keylfd.errors import DataError, ObjectNotFound
from keylfd.perception.features import FEATURE_NAMES
from keylfd.perception.sequence import relative_features


@dataclass(frozen=True)
class TrialResult:
    """Outcome of one try.

    Attributes
    ----------
    executed : bool
        False when the robot refused the trajectory (a pose out of reach).
    success : bool or None
        The goal model's verdict; None when nothing was executed or observed.
    log_likelihood, threshold : float or None
        The verdict's figures.
    n_keyframes, n_missing : int
        Keyframes of the trajectory, and those without an observation.
    """

    executed: bool
    success: bool | None
    log_likelihood: float | None
    threshold: float | None
    n_keyframes: int
    n_missing: int

    def __str__(self) -> str:
        if not self.executed:
            return "not executed (a keyframe is out of reach)"
        if self.success is None:
            return f"executed, but no keyframe could be observed (of {self.n_keyframes})"
        word = "success" if self.success else "failure"
        missing = f", {self.n_missing} of {self.n_keyframes} keyframes unobserved" if self.n_missing else ""
        return (f"{word} (log-likelihood {self.log_likelihood:.1f}, threshold {self.threshold:.1f}"
                f"{missing})")


def try_skill(skill: Any, robot: Any, camera: Any, perceive: Any, *, near: np.ndarray | None = None,
              v_avg: float = 0.1, dt: float = 0.01) -> TrialResult:
    """Execute ``skill`` (a ``keylfd.skill.Skill``) on the robot and judge it with its goal model.

    ``near`` (shape (3,), robot frame) is where to look for the object.
    Raises ObjectNotFound when the object cannot be perceived before execution.
    """
    object_pose = poses.check_pose(perceive(camera.capture().cloud, near=near).box_pose, "perceived object pose")
    start = poses.robot_to_object(object_pose, robot.ee_pose())
    trajectory = skill.plan(object_pose, v_avg=v_avg, dt=dt, start_pose=start)

    def observe(k: int, _robot: Any) -> tuple[np.ndarray, np.ndarray] | None:
        try:
            p = perceive(camera.capture().cloud, near=object_pose[:3])
        except ObjectNotFound:
            return None
        return np.asarray(p.features, dtype=np.float64), poses.check_pose(p.box_pose, f"box pose at keyframe {k}")

    robot.set_compliant(False)
    report = robot.follow(trajectory, on_keyframe=observe)
    n = len(trajectory.keyframe_index)
    if not report.executed:
        return TrialResult(False, None, None, None, n, n)
    seen = [o for o in report.observations if o is not None]
    if not seen:
        return TrialResult(True, None, None, None, n, n)
    obs = np.stack([f for f, _ in seen])
    if obs.shape[1] == len(FEATURE_NAMES):
        # As in the demonstrations: centroid and yaw relative to the first observed keyframe's box.
        obs = relative_features(obs, np.stack([b for _, b in seen]), seen[0][1])
    if not np.isfinite(obs).all():
        raise DataError("try it: perception gave non-finite features")
    verdict = skill.monitor(obs)
    return TrialResult(True, bool(verdict.success), float(verdict.log_likelihood), float(verdict.threshold),
                       n, n - len(seen))
