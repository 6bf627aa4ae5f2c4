"""Capturing one keyframe: the action keyframe from the arm, the goal keyframe from the camera.

A keyframe is either captured whole or not at all: perception runs first, and
only when it succeeds is the arm's pose read and a :class:`CapturedKeyframe`
made, so a perception failure (``ObjectNotFound``) never leaves half a
keyframe behind.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np

from keylfd.execution import poses
from keylfd.errors import DataError
from keylfd.robot import Camera, Robot
from keylfd.perception.features import CENTROID, FEATURE_NAMES, YAW
from keylfd.perception.sequence import relative_features

#: Margin around the perceived bounding box within which cloud points count as the object's.
SEGMENT_MARGIN = 0.01

Perceive = Callable[..., Any]


@dataclass(frozen=True, eq=False)
class CapturedKeyframe:
    """One keyframe of a demonstration in progress, with the raw data behind it.

    Attributes
    ----------
    command : str
        The phrase that marked it ("start here", "go here", "close your hand", ...).
    action : array, shape (7,), or None
        End-effector pose in the object frame (x, y, z, qw, qx, qy, qz); None in a
        goal-only demonstration.
    ee_pose : array, shape (7,), or None
        The same pose in the robot frame, as read from the arm.
    goal : array, shape (D,)
        Goal keyframe: perception's feature vector (D = 43).
    box_pose : array, shape (7,)
        Perceived object (bounding-box) pose in the robot frame.
    box_size : array, shape (3,)
        Bounding-box side lengths in metres.
    object_xyz : array, shape (n, 3), float32
        Raw points of the object's segment (perception's segment when it gives one, else
        the points inside the box grown by SEGMENT_MARGIN), in the cloud's frame.
    object_rgb : array, shape (n, 3), uint8
        Their colours.
    time : float
        Unix time of capture.
    """

    command: str
    action: np.ndarray | None
    ee_pose: np.ndarray | None
    goal: np.ndarray
    box_pose: np.ndarray
    box_size: np.ndarray
    object_xyz: np.ndarray
    object_rgb: np.ndarray
    time: float


def object_segment(cloud: Any, box_pose: np.ndarray, box_size: np.ndarray,
                   margin: float = SEGMENT_MARGIN) -> tuple[np.ndarray, np.ndarray]:
    """Points of ``cloud`` inside the box (pose (7,), sizes (3,)) grown by ``margin`` on every side.

    Returns xyz, shape (n, 3) float32, and rgb, shape (n, 3) uint8, in the cloud's frame.
    """
    xyz = cloud.points()
    rgb = cloud.colors()
    inv = poses.matrix_from_pose(poses.invert(box_pose))
    local = xyz @ inv[:3, :3].T + inv[:3, 3]
    inside = np.all(np.abs(local) <= np.asarray(box_size, dtype=np.float64) / 2 + margin, axis=1)
    return xyz[inside].astype(np.float32), rgb[inside].astype(np.uint8)


def capture_keyframe(robot: Robot, camera: Camera, perceive: Perceive, *, command: str,
                     kinesthetic: bool, object_pose: np.ndarray | None,
                     near: np.ndarray | None = None, now: float | None = None) -> CapturedKeyframe:
    """Capture a keyframe now.

    Parameters
    ----------
    robot, camera
        ``keylfd.robot.Robot`` (``ee_pose() -> (7,)``) and ``keylfd.robot.Camera``
        (``capture() -> Capture`` whose ``cloud`` is a PointCloud).
    perceive
        ``perceive(cloud, near=None) -> Percept`` (``keylfd.perception.perceive``).
    command : str
        The phrase that marked the keyframe.
    kinesthetic : bool
        Whether to record the action keyframe too.
    object_pose : array, shape (7,), or None
        The demonstration's object pose (its first keyframe's box pose); None at
        the first keyframe, whose own perceived box pose then becomes it.
    near : array, shape (3,), optional
        Where to look for the object when ``object_pose`` is None.
    now : float, optional
        The keyframe's time (Unix seconds); default the wall clock.  A replayed recording
        passes the time the frame was recorded at.

    Raises
    ------
    ObjectNotFound
        Perception found no object; nothing is recorded.
    DataError
        Perception or the arm returned non-finite values.
    """
    cloud = camera.capture().cloud
    hint = near if object_pose is None else np.asarray(object_pose[:3], dtype=np.float64)
    percept = perceive(cloud, near=hint)
    goal = np.asarray(percept.features, dtype=np.float64)
    if goal.ndim != 1 or not np.isfinite(goal).all():
        raise DataError(f"goal keyframe at {command!r}: perception gave a non-finite or non-vector "
                        f"feature array {goal.shape}")
    box_pose = poses.check_pose(percept.box_pose, f"box pose at {command!r}")
    box_size = np.asarray(percept.box_size, dtype=np.float64)
    ref = box_pose if object_pose is None else object_pose
    if goal.shape == (len(FEATURE_NAMES),):
        # Sec. 5.1: centroid and yaw relative to the box of the demonstration's first keyframe.
        goal = relative_features(goal, box_pose, ref)
        if object_pose is None:
            goal[CENTROID], goal[YAW] = 0.0, 0.0  # exactly, not up to round-off
    action = ee = None
    if kinesthetic:
        ee = poses.check_pose(robot.ee_pose(), f"end-effector pose at {command!r}")
        action = poses.robot_to_object(ref, ee)
    if getattr(percept, "points", None) is not None and getattr(percept, "colors", None) is not None:
        seg_xyz = np.asarray(percept.points, dtype=np.float32)  # perception's own segment
        seg_rgb = np.asarray(percept.colors, dtype=np.uint8)
    else:
        seg_xyz, seg_rgb = object_segment(cloud, box_pose, box_size)
    return CapturedKeyframe(command=command, action=action, ee_pose=ee, goal=goal, box_pose=box_pose,
                            box_size=box_size, object_xyz=seg_xyz, object_rgb=seg_rgb,
                            time=time.time() if now is None else float(now))
