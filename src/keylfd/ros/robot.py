"""A recorded arm: :class:`keylfd.robot.Robot` served from a bag at the replay's current time.

The teaching session only reads the arm (its pose at each keyframe) and tells it to release,
hold, open and close, which the real arm already did while it was recorded; a recording
cannot move, so ``follow`` / ``move_to`` / ``guide`` refuse with a :class:`CommandError`.
"""

from __future__ import annotations

import numpy as np

from keylfd.errors import CommandError
from keylfd.robot import KeyframeCallback, TrackingReport, TrajectoryLike
from keylfd.ros import BagError
from keylfd.ros.bag import Stream
from keylfd.ros.tf import TfTree


class Playhead:
    """The replay's current time in nanoseconds (set by the importer before each command)."""

    def __init__(self, t: int = 0, start: int = 0):
        self.t, self.start = int(t), int(start)

    def seconds(self) -> float:
        """The current time in Unix seconds (what a live keyframe is stamped with)."""
        return self.t * 1e-9

    def since_start(self, t: int | None = None) -> str:
        return f"{((self.t if t is None else t) - self.start) * 1e-9:.3f} s"


class EePoses:
    """End-effector poses in the base frame at any time: from a PoseStamped stream or from TF.

    Parameters
    ----------
    stream : Stream of messages.Framed, optional
        ``/keylfd/ee_pose`` poses (their frame is the base frame).
    tf, ee_frame, base_frame : optional
        Look the pose up in the TF tree instead.
    missing : str
        Why there are no poses (said when one is asked for), when neither is given.
    """

    def __init__(self, stream: Stream | None = None, tf: TfTree | None = None, ee_frame: str | None = None,
                 base_frame: str | None = None, missing: str = ""):
        self.stream, self.tf, self.missing = stream, tf, missing
        self.ee_frame, self.base_frame = ee_frame, base_frame

    def at(self, t: int, tolerance: int) -> np.ndarray:
        if self.tf is not None:
            return self.tf.lookup(self.base_frame, self.ee_frame, t, tolerance)
        if self.stream is None:
            raise BagError(self.missing)
        i, gap = self.stream.nearest(t)
        if gap > tolerance:
            raise BagError(f"no end-effector pose on {self.stream.topic} within {tolerance * 1e-9:.3f} s "
                           f"({self.stream.gap_text(t, gap)})")
        return self.stream.values[i].value


class BagRobot:
    """Implements :class:`keylfd.robot.Robot` on a recording (read-only).

    Parameters
    ----------
    poses : EePoses
    playhead : Playhead
    tolerance : int
        Largest gap in ns between the asked time and the pose used.
    """

    def __init__(self, poses: EePoses, playhead: Playhead, tolerance: int):
        self.poses, self.playhead, self.tolerance = poses, playhead, int(tolerance)
        self.compliant = False
        self.hand_closed = False

    def ee_pose(self) -> np.ndarray:
        return self.poses.at(self.playhead.t, self.tolerance).copy()

    def set_compliant(self, compliant: bool) -> None:
        self.compliant = bool(compliant)  # the real arm was released / held while recorded

    def open_hand(self) -> None:
        self.hand_closed = False

    def close_hand(self) -> None:
        self.hand_closed = True

    def _cannot(self, what: str) -> CommandError:
        return CommandError(f"{what}: a recorded robot cannot move (replaying {self.playhead.since_start()} "
                            "into the recording)")

    def follow(self, trajectory: TrajectoryLike, on_keyframe: KeyframeCallback | None = None,
               execute_unreachable: bool = False) -> TrackingReport:
        raise self._cannot("follow")

    def move_to(self, pose: np.ndarray, speed: float = 0.2) -> TrackingReport:
        raise self._cannot("move_to")

    def guide(self, pose: np.ndarray) -> TrackingReport:
        raise self._cannot("guide")

