"""Decoding the ROS messages keylfd reads into numpy arrays (ROS 1 and ROS 2 field names alike).

Every decoder has the signature ``decode(msg, msgtype, time_ns)`` used by
:meth:`keylfd.ros.bag.Bag.stream` and raises :class:`~keylfd.ros.BagError` saying what
was expected; the bag adds the topic and time.

Conventions: poses are (7,) arrays x, y, z, qw, qx, qy, qz (ROS quaternions are x, y, z, w);
images are (H, W, 3) uint8 RGB; depth is (H, W) float64 metres with NaN where missing.
"""

from __future__ import annotations

import io
import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from keylfd.ros import BagError

COLOR_ENCODINGS = ("rgb8", "bgr8", "rgba8", "bgra8")
DEPTH_ENCODINGS = ("16UC1", "mono16", "32FC1")
MASK_ENCODINGS = ("mono8", "8UC1")

POSE_TYPES = ("geometry_msgs/msg/PoseStamped",)
TF_TYPES = ("tf2_msgs/msg/TFMessage",)
IMAGE_TYPES = ("sensor_msgs/msg/Image",)
COLOR_TYPES = ("sensor_msgs/msg/Image", "sensor_msgs/msg/CompressedImage")
INFO_TYPES = ("sensor_msgs/msg/CameraInfo",)
STRING_TYPES = ("std_msgs/msg/String",)
VECTOR_TYPES = ("std_msgs/msg/Float64MultiArray",)
VECTOR3_TYPES = ("geometry_msgs/msg/Vector3Stamped",)
CLOUD_TYPES = ("sensor_msgs/msg/PointCloud2",)


@dataclass(frozen=True, eq=False)
class Framed:
    """A decoded value and the ``header.frame_id`` it is expressed in."""

    frame: str
    value: Any


def _pose(position: Any, orientation: Any) -> np.ndarray:
    # Plain arithmetic: a recording holds thousands of poses and only a few are used; those are
    # checked again (and normalised, see keylfd.execution.poses.check_pose) where they are used.
    v = (position.x, position.y, position.z, orientation.w, orientation.x, orientation.y, orientation.z)
    norm2 = v[3] * v[3] + v[4] * v[4] + v[5] * v[5] + v[6] * v[6]
    if not all(math.isfinite(c) for c in v) or not abs(norm2 - 1.0) < 0.02:
        raise BagError(f"pose {[float(c) for c in v]}: expected finite values and a unit quaternion")
    return np.array(v, dtype=np.float64)


def pose_stamped(msg: Any, msgtype: str, t: int) -> Framed:
    """PoseStamped -> Framed(frame, pose (7,))."""
    return Framed(msg.header.frame_id, _pose(msg.pose.position, msg.pose.orientation))


def transforms(msg: Any, msgtype: str, t: int) -> list[tuple[str, str, int, np.ndarray]]:
    """TFMessage -> [(parent, child, stamp ns, child-to-parent pose (7,))]."""
    out = []
    for tr in msg.transforms:
        stamp = int(tr.header.stamp.sec) * 1_000_000_000 + int(tr.header.stamp.nanosec)
        out.append((tr.header.frame_id.lstrip("/"), tr.child_frame_id.lstrip("/"), stamp or t,
                    _pose(tr.transform.translation, tr.transform.rotation)))
    return out


def _pixels(msg: Any, channels: int, dtype: np.dtype, encodings: tuple[str, ...]) -> np.ndarray:
    h, w, step = int(msg.height), int(msg.width), int(msg.step)
    row = w * channels * np.dtype(dtype).itemsize
    data = np.asarray(msg.data, dtype=np.uint8)
    if h <= 0 or w <= 0 or step < row or data.size < h * step:
        raise BagError(
            f"{msg.encoding} image {w}x{h} (step {step}): has {data.size} bytes, expected {h * step}")
    rows = data[:h * step].reshape(h, step)[:, :row]
    dt = np.dtype(dtype).newbyteorder(">" if msg.is_bigendian else "<")
    return np.ascontiguousarray(rows).view(dt).reshape(h, w, channels).astype(dtype)


def color_image(msg: Any, msgtype: str, t: int) -> Framed:
    """Colour image -> Framed(frame, rgb (H, W, 3) uint8).

    Image (rgb8, bgr8, rgba8, bgra8) or CompressedImage (JPEG, PNG).
    """
    if msgtype == "sensor_msgs/msg/CompressedImage":
        try:
            from PIL import Image, UnidentifiedImageError
        except ImportError:
            raise BagError("compressed images need Pillow (pip install 'keylfd[ros]')") from None
        try:
            with Image.open(io.BytesIO(np.asarray(msg.data, dtype=np.uint8).tobytes())) as im:
                rgb = np.asarray(im.convert("RGB"))
        except (UnidentifiedImageError, OSError) as err:
            raise BagError(f"compressed image (format {msg.format!r}): cannot decode ({err})") from None
        return Framed(msg.header.frame_id, rgb)
    enc = msg.encoding
    if enc not in COLOR_ENCODINGS:
        raise BagError(f"colour image encoding {enc!r}, expected one of {', '.join(COLOR_ENCODINGS)}")
    px = _pixels(msg, 4 if enc.endswith("a8") else 3, np.uint8, COLOR_ENCODINGS)
    rgb = px[..., :3] if enc.startswith("rgb") else px[..., 2::-1]
    return Framed(msg.header.frame_id, np.ascontiguousarray(rgb))


def depth_image(msg: Any, msgtype: str, t: int) -> Framed:
    """Depth image -> Framed(frame, metres (H, W), NaN = missing).

    Image 16UC1 (millimetres, 0 = missing) or 32FC1 (metres, NaN or 0 = missing).
    """
    enc = msg.encoding
    if enc not in DEPTH_ENCODINGS:
        raise BagError(f"depth image encoding {enc!r}, expected one of {', '.join(DEPTH_ENCODINGS)}")
    if enc == "32FC1":
        z = _pixels(msg, 1, np.float32, DEPTH_ENCODINGS)[..., 0].astype(np.float64)
    else:
        z = _pixels(msg, 1, np.uint16, DEPTH_ENCODINGS)[..., 0] * 1e-3
    return Framed(msg.header.frame_id, np.where(z > 0, z, np.nan))


def mask_image(msg: Any, msgtype: str, t: int) -> Framed:
    """Image mono8 -> Framed(frame, bool (H, W)), non-zero = the robot's own pixels."""
    if msg.encoding not in MASK_ENCODINGS:
        raise BagError(f"self-mask encoding {msg.encoding!r}, expected one of {', '.join(MASK_ENCODINGS)}")
    return Framed(msg.header.frame_id, _pixels(msg, 1, np.uint8, MASK_ENCODINGS)[..., 0] > 0)


@dataclass(frozen=True, eq=False)
class Intrinsics:
    """A CameraInfo: the pinhole matrix K (3, 3) for images of ``width`` x ``height``."""

    frame: str
    k: np.ndarray
    width: int
    height: int


def camera_info(msg: Any, msgtype: str, t: int) -> Intrinsics:
    # the field is k in ROS 2, K in ROS 1
    k = np.asarray(msg.k if hasattr(msg, "k") else msg.K, dtype=np.float64).reshape(3, 3)
    if not np.isfinite(k).all() or k[0, 0] <= 0 or k[1, 1] <= 0:
        raise BagError(f"camera info K {k.ravel().tolist()}: expected positive focal lengths "
                       "(an uncalibrated camera?)")
    return Intrinsics(msg.header.frame_id, k, int(msg.width), int(msg.height))


def string(msg: Any, msgtype: str, t: int) -> str:
    return str(msg.data)


def vector(msg: Any, msgtype: str, t: int) -> np.ndarray:
    v = np.asarray(msg.data, dtype=np.float64)
    if not np.isfinite(v).all():
        raise BagError("Float64MultiArray: expected finite values")
    return v


def vector3(msg: Any, msgtype: str, t: int) -> Framed:
    v = np.array([msg.vector.x, msg.vector.y, msg.vector.z], dtype=np.float64)
    if not np.isfinite(v).all():
        raise BagError("Vector3Stamped: expected finite values")
    return Framed(msg.header.frame_id, v)


_FLOAT32 = 7  # sensor_msgs/PointField.FLOAT32


def point_cloud(msg: Any, msgtype: str, t: int) -> Framed:
    """PointCloud2 with FLOAT32 x, y, z and a packed ``rgb`` FLOAT32 field -> Framed(frame, (xyz, rgb))."""
    fields = {f.name: f for f in msg.fields}
    missing = [n for n in ("x", "y", "z", "rgb") if n not in fields or fields[n].datatype != _FLOAT32]
    if missing:
        raise BagError(f"PointCloud2: expected FLOAT32 fields x, y, z, rgb; missing or of another type: "
                       f"{', '.join(missing)}")
    n, step = int(msg.width) * int(msg.height), int(msg.point_step)
    data = np.asarray(msg.data, dtype=np.uint8)
    if data.size < n * step or step < 16:
        raise BagError(f"PointCloud2: {n} points of {step} bytes need {n * step} bytes, has {data.size}")
    order = ">" if msg.is_bigendian else "<"
    dt = np.dtype({"names": ["x", "y", "z", "rgb"], "formats": [order + "f4"] * 3 + [order + "u4"],
                   "offsets": [fields[k].offset for k in ("x", "y", "z", "rgb")], "itemsize": step})
    rec = np.frombuffer(data[:n * step].tobytes(), dtype=dt, count=n)
    xyz = np.stack([rec["x"], rec["y"], rec["z"]], axis=1).astype(np.float32)
    packed = rec["rgb"].astype(np.uint32)
    rgb = np.stack([(packed >> 16) & 255, (packed >> 8) & 255, packed & 255], axis=1).astype(np.uint8)
    return Framed(msg.header.frame_id, (xyz, rgb))
