"""A recorded camera: :class:`keylfd.robot.Camera` served from a bag at the replay's current time.

:class:`BagCamera` back-projects the colour and (aligned) depth frames nearest the current
time through the recorded intrinsics and camera pose, exactly as a live RGB-D driver does
(:meth:`keylfd.perception.cloud.PointCloud.from_rgbd`).  :class:`RecordedPercepts` replays a
bag written by :mod:`keylfd.ros.exporter`, which holds what perception found (goal vector,
box, object points) instead of images: it is both the camera and the perception.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from keylfd.execution import poses
from keylfd.perception.cloud import PointCloud
from keylfd.robot import Capture
from keylfd.ros import BagError
from keylfd.ros.bag import Stream
from keylfd.ros.robot import Playhead
from keylfd.ros.tf import TfTree


def _at(stream: Stream, playhead: Playhead, tolerance: int, what: str):
    i, gap = stream.nearest(playhead.t)
    if i < 0:
        raise BagError(f"no {what} on {stream.topic}")
    if gap > tolerance:
        raise BagError(f"no {what} on {stream.topic} within {tolerance * 1e-9:.3f} s "
                       f"({stream.gap_text(playhead.t, gap)})")
    return stream.values[i], int(stream.times[i])


class BagCamera:
    """Implements :class:`keylfd.robot.Camera` on a recording.

    Parameters
    ----------
    color, depth : Stream of messages.Framed
        RGB (H, W, 3) uint8 and depth aligned to it (H, W) metres.
    info : Stream of messages.Intrinsics
        The colour camera's CameraInfo.
    playhead : Playhead
    tolerance : int
        Largest gap in ns between the asked time and a frame used.
    camera_pose : array, shape (7,), optional
        Fixed camera (optical frame) pose in the base frame; else looked up in ``tf``.
    tf : TfTree, optional
    base_frame, camera_frame : str, optional
        Frames of the look-up (camera_frame default: the colour image's ``frame_id``).
    mask : Stream of messages.Framed, optional
        The robot's own pixels (a self-filter's output), bool (H, W).
    """

    def __init__(self, color: Stream, depth: Stream, info: Stream, playhead: Playhead, tolerance: int, *,
                 camera_pose: np.ndarray | None = None, tf: TfTree | None = None,
                 base_frame: str | None = None, camera_frame: str | None = None, mask: Stream | None = None):
        self.color, self.depth, self.info, self.mask = color, depth, info, mask
        self.playhead, self.tolerance = playhead, int(tolerance)
        self.fixed = None if camera_pose is None else poses.matrix_from_pose(camera_pose)
        self.tf, self.base_frame, self.camera_frame = tf, base_frame, camera_frame

    def _pose(self, frame: str, t: int) -> np.ndarray:
        if self.fixed is not None:
            return self.fixed.copy()
        camera = self.camera_frame or frame
        if self.tf is None or not self.base_frame or not camera:
            raise BagError("no camera pose: give --camera-pose, or record /tf_static with the camera frame "
                           "and name the base frame (--base-frame)")
        try:
            return poses.matrix_from_pose(self.tf.lookup(self.base_frame, camera, t, self.tolerance))
        except BagError as err:
            raise BagError(f"camera pose ({self.base_frame!r} -> {camera!r}): {err}; "
                           "record /tf_static or give --camera-pose") from None

    def capture(self) -> Capture:
        color, t = _at(self.color, self.playhead, self.tolerance, "colour image")
        depth, _ = _at(self.depth, self.playhead, self.tolerance, "depth image")
        info, _ = _at(self.info, self.playhead, 2**62, "camera info")  # intrinsics do not change
        rgb, z = color.value, depth.value
        if z.shape != rgb.shape[:2]:
            raise BagError(f"depth image {z.shape[1]}x{z.shape[0]} does not match the colour image "
                           f"{rgb.shape[1]}x{rgb.shape[0]}: record the depth aligned to colour")
        if (info.width, info.height) != (rgb.shape[1], rgb.shape[0]) and info.width:
            raise BagError(f"camera info is for {info.width}x{info.height} images, the colour image is "
                           f"{rgb.shape[1]}x{rgb.shape[0]}")
        mask = None
        if self.mask is not None:
            m, _ = _at(self.mask, self.playhead, self.tolerance, "self-mask image")
            if m.value.shape != z.shape:
                raise BagError(f"self-mask image shape {m.value.shape} does not match the images {z.shape}")
            mask = m.value
        pose = self._pose(color.frame, t)
        cloud = PointCloud.from_rgbd(rgb, z, info.k, pose, frame="world", self_mask=mask)
        return Capture(cloud=cloud, rgb=rgb, depth=z, intrinsics=info.k.copy(), camera_pose=pose)


@dataclass(frozen=True, eq=False)
class RecordedPercept:
    """What perception found at a keyframe, as an exported bag holds it (see :mod:`keylfd.ros.exporter`)."""

    features: np.ndarray
    box_pose: np.ndarray
    box_size: np.ndarray
    points: np.ndarray
    colors: np.ndarray


@dataclass(frozen=True, eq=False)
class CloudFrame:
    """A point-cloud sensor's frame: the object's recorded points (no image behind them)."""

    cloud: PointCloud


class RecordedPercepts:
    """Camera and perception of an exported bag: the percepts it recorded, played back.

    ``capture() -> CloudFrame`` and ``perceive(cloud, near=None)``, as a live camera and perception.

    Parameters
    ----------
    goal, box_pose, box_size, points : Stream
        ``/keylfd/goal`` vectors, ``/keylfd/object_pose`` poses, ``/keylfd/object_size`` sides and
        ``/keylfd/object_points`` clouds.
    playhead : Playhead
    tolerance : int
    """

    def __init__(self, goal: Stream, box_pose: Stream, box_size: Stream, points: Stream, playhead: Playhead,
                 tolerance: int):
        self.goal, self.box_pose, self.box_size, self.points = goal, box_pose, box_size, points
        self.playhead, self.tolerance = playhead, int(tolerance)

    def capture(self) -> CloudFrame:
        frame, _ = _at(self.points, self.playhead, self.tolerance, "object points")
        xyz, rgb = frame.value
        return CloudFrame(PointCloud(xyz[None].astype(np.float64), rgb[None]))

    def __call__(self, cloud: PointCloud, near: np.ndarray | None = None) -> RecordedPercept:
        goal, _ = _at(self.goal, self.playhead, self.tolerance, "goal vector")
        box, _ = _at(self.box_pose, self.playhead, self.tolerance, "object pose")
        size, _ = _at(self.box_size, self.playhead, self.tolerance, "object size")
        frame, _ = _at(self.points, self.playhead, self.tolerance, "object points")
        xyz, rgb = frame.value
        return RecordedPercept(goal, box.value, size.value, xyz, rgb)
