"""What keylfd needs from a robot and its camera, independent of any simulator.

The simulated World (:mod:`keylfd.sim.world`) implements both protocols; a real
arm would implement them the same way.  This module imports nothing but numpy
and :mod:`keylfd.perception.cloud`.

Conventions
-----------
* Poses are arrays, shape (7,): x, y, z, qw, qx, qy, qz in the **robot frame**
  (the arm's base; metres), quaternion scalar first.
* The end-effector pose is the tool frame between the fingertips: its z-axis
  points out of the hand (approach direction), its y-axis is the direction the
  fingers close along.
* A trajectory is any object with the attributes of :class:`TrajectoryLike`
  (``keylfd.execution.action.Trajectory`` is one).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, Protocol, runtime_checkable

import numpy as np

from keylfd.perception.cloud import PointCloud


class StopExecution(Exception):
    """Raised by an ``on_keyframe`` callback to stop a trajectory early (the arm then holds still)."""


class _Stop:
    """Type of the :data:`STOP` sentinel."""

    _instance: _Stop | None = None

    def __new__(cls) -> _Stop:
        if cls._instance is None:
            cls._instance = super().__new__(cls)
        return cls._instance

    def __repr__(self) -> str:
        return "STOP"


#: Return this from an ``on_keyframe`` callback to stop the trajectory after that keyframe.
STOP = _Stop()


class TrajectoryLike(Protocol):
    """The attributes of a trajectory that a robot executes.

    Attributes
    ----------
    times : array, shape (S,)
        Strictly increasing sample times in seconds (the first one is the start).
    positions : array, shape (S, 3)
        End-effector positions, metres.
    quaternions : array, shape (S, 4)
        End-effector orientations, w first.
    keyframe_index : array of int, shape (K,)
        Sample index of every keyframe, increasing.
    frame : str
        ``"robot"`` or ``"object"``; robots execute only ``"robot"`` trajectories.
    """

    times: np.ndarray
    positions: np.ndarray
    quaternions: np.ndarray
    keyframe_index: np.ndarray
    frame: str


#: ``on_keyframe(k, robot)`` is called when execution passes keyframe number k
#: (0-based position in ``trajectory.keyframe_index``); its return value is
#: collected in :attr:`TrackingReport.observations`; returning :data:`STOP` or
#: raising :class:`StopExecution` ends the execution there.
KeyframeCallback = Callable[[int, "Robot"], Any]


@dataclass(frozen=True)
class TrackingReport:
    """How well a robot executed a motion.

    Parameters
    ----------
    max_position_error : float
        Largest distance in metres between the end effector and the reference
        pose at the same time, over the executed part (0 if nothing executed).
    max_orientation_error : float
        Largest rotation angle in radians between them.
    reachable : bool
        Whether every pose of the motion was found reachable before execution.
    unreachable : tuple of int
        Sample indices of the poses that were not reachable.
    observations : tuple
        What ``on_keyframe`` returned at each keyframe passed, in order.
    stopped_early : bool
        The callback stopped the execution before the end.
    executed : bool
        Whether the arm moved at all (False when an unreachable motion was refused).
    duration : float
        Simulated / real seconds the execution took.
    """

    max_position_error: float
    max_orientation_error: float
    reachable: bool
    unreachable: tuple[int, ...] = ()
    observations: tuple[Any, ...] = ()
    stopped_early: bool = False
    executed: bool = True
    duration: float = 0.0


@runtime_checkable
class Robot(Protocol):
    """An arm with a parallel gripper that executes end-effector trajectories."""

    def ee_pose(self) -> np.ndarray:
        """Current end-effector pose, shape (7,), robot frame."""

    def follow(
        self,
        trajectory: TrajectoryLike,
        on_keyframe: KeyframeCallback | None = None,
        execute_unreachable: bool = False,
    ) -> TrackingReport:
        """Execute a robot-frame trajectory; refuse it (``executed=False``) if a pose is unreachable.

        Before moving, the whole trajectory is checked against the arm's velocity, acceleration and
        workspace limits (:func:`keylfd.execution.limits.check_motion`); beyond them it raises
        :class:`keylfd.execution.limits.MotionLimitError` naming the first offending sample and does not move.
        """

    def move_to(self, pose: np.ndarray, speed: float = 0.2) -> TrackingReport:
        """Move the end effector to ``pose`` in a straight line at about ``speed`` m/s."""

    def set_compliant(self, compliant: bool) -> None:
        """Release the arm (it can be guided by hand) or hold it where it is."""

    def guide(self, pose: np.ndarray) -> TrackingReport:
        """In compliant mode: the teacher moves the end effector towards ``pose``."""

    def open_hand(self) -> None:
        """Open the gripper fully."""

    def close_hand(self) -> None:
        """Close the gripper (until it closes or grips something)."""


@dataclass(frozen=True, eq=False)
class Capture:
    """One RGB-D frame and its point cloud.

    Parameters
    ----------
    cloud : PointCloud
        Organized cloud, shape (H, W), in the robot frame (``frame="world"``).
    rgb : array, shape (H, W, 3), uint8
    depth : array, shape (H, W)
        Metres along the optical axis, NaN where missing.
    intrinsics : array, shape (3, 3)
        Pinhole matrix K in pixels.
    camera_pose : array, shape (4, 4)
        Camera-to-robot transform, OpenCV camera axes (x right, y down, z forward).
    """

    cloud: PointCloud
    rgb: np.ndarray
    depth: np.ndarray
    intrinsics: np.ndarray
    camera_pose: np.ndarray


@runtime_checkable
class Camera(Protocol):
    """An RGB-D camera looking at the workspace."""

    def capture(self) -> Capture:
        """Take one frame."""
