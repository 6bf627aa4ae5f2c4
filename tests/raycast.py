"""Analytic ray caster for the perception tests: boxes on a table seen by an overhead pinhole camera.

Every pixel's ray is intersected with the table plane z = 0 and with each box
(slab test in the box's own frame, vectorised over pixels); the nearest hit
gives depth along the optical axis and colour.  Depth noise grows with the
square of depth, as in structured-light sensors; pixels are dropped at random
and, more often, at depth discontinuities.  No simulator involved.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from keylfd.perception import PointCloud

CAMERA_HEIGHT = 1.2
CAMERA_XY = np.array([0.55, 0.0])


@dataclass(frozen=True)
class Box:
    """An axis-aligned box in its own frame, placed at ``centre``, tilted by ``roll`` about its x-axis
    and turned by ``yaw`` about world z (parts below the table are hidden by it)."""

    centre: tuple[float, float, float]
    size: tuple[float, float, float]
    yaw: float = 0.0
    color: tuple[int, int, int] = (200, 40, 40)
    roll: float = 0.0

    def rotation(self) -> np.ndarray:
        c, s = np.cos(self.yaw), np.sin(self.yaw)
        cr, sr = np.cos(self.roll), np.sin(self.roll)
        rz = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
        return rz @ np.array([[1.0, 0.0, 0.0], [0.0, cr, -sr], [0.0, sr, cr]])


def camera(width: int = 320, height: int = 240, fov_deg: tuple[float, float] = (58.0, 45.0)):
    """Intrinsics K (3, 3) and camera-to-world pose (4, 4) of the overhead camera (OpenCV axes)."""
    fx = (width / 2) / np.tan(np.radians(fov_deg[0]) / 2)
    fy = (height / 2) / np.tan(np.radians(fov_deg[1]) / 2)
    k = np.array([[fx, 0.0, (width - 1) / 2], [0.0, fy, (height - 1) / 2], [0.0, 0.0, 1.0]])
    pose = np.eye(4)
    pose[:3, :3] = np.array([[1.0, 0.0, 0.0], [0.0, -1.0, 0.0], [0.0, 0.0, -1.0]])  # x right, y down, z down
    pose[:3, 3] = [CAMERA_XY[0], CAMERA_XY[1], CAMERA_HEIGHT]
    return k, pose


def render(
    boxes: list[Box],
    width: int = 320,
    height: int = 240,
    *,
    noise_at_1m2: float = 0.002,
    drop: float = 0.01,
    edge_drop: float = 0.3,
    table_color: tuple[int, int, int] = (180, 180, 170),
    table_rect: tuple[float, float, float, float] | None = None,
    floor_z: float = -0.75,
    color_noise: int = 3,
    seed: int = 0,
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Ray-cast the scene: rgb (H, W, 3) uint8, depth (H, W) m (0 = missing), K, camera pose.

    ``table_rect`` = (centre x, centre y, half x, half y) bounds the table top; outside it rays
    go on to a floor at ``floor_z``.  Without it the table fills the view.
    """
    k, pose = camera(width, height)
    rng = np.random.default_rng(seed)
    u, v = np.meshgrid(np.arange(width, dtype=float), np.arange(height, dtype=float))
    d_cam = np.stack([(u - k[0, 2]) / k[0, 0], (v - k[1, 2]) / k[1, 1], np.ones_like(u)], axis=-1)
    rays = d_cam @ pose[:3, :3].T  # world directions whose optical-axis component is 1
    origin = pose[:3, 3]
    depth = -origin[2] / rays[..., 2]  # table plane z = 0
    rgb = np.broadcast_to(np.array(table_color, dtype=float), rays.shape).copy()
    if table_rect is not None:
        cx, cy, hx, hy = table_rect
        hit = origin + depth[..., None] * rays
        off = (np.abs(hit[..., 0] - cx) > hx) | (np.abs(hit[..., 1] - cy) > hy)
        depth = np.where(off, (floor_z - origin[2]) / rays[..., 2], depth)
        rgb[off] = (90, 80, 70)
    for box in boxes:
        rot = box.rotation()
        o_local = rot.T @ (origin - np.asarray(box.centre))
        d_local = rays @ rot  # = (rot.T @ d) per pixel
        half = np.asarray(box.size) / 2
        with np.errstate(divide="ignore", invalid="ignore"):
            t1 = (-half - o_local) / d_local
            t2 = (half - o_local) / d_local
        t_near = np.nanmax(np.minimum(t1, t2), axis=-1)
        t_far = np.nanmin(np.maximum(t1, t2), axis=-1)
        hit = (t_far >= t_near) & (t_near > 0) & (t_near < depth)
        depth = np.where(hit, t_near, depth)
        rgb[hit] = box.color
    depth = depth + rng.normal(0.0, 1.0, depth.shape) * noise_at_1m2 * (depth / 1.2) ** 2
    jump = np.zeros(depth.shape, dtype=bool)
    jump[:, 1:] |= np.abs(np.diff(depth, axis=1)) > 0.02
    jump[1:, :] |= np.abs(np.diff(depth, axis=0)) > 0.02
    dropped = (rng.random(depth.shape) < drop) | (jump & (rng.random(depth.shape) < edge_drop))
    depth[dropped] = 0.0
    rgb = np.clip(rgb + rng.integers(-color_noise, color_noise + 1, rgb.shape), 0, 255).astype(np.uint8)
    return rgb, depth, k, pose


def cloud_of(boxes: list[Box], width: int = 320, height: int = 240, **kw) -> PointCloud:
    """The rendered scene as a world-frame PointCloud (via PointCloud.from_rgbd)."""
    rgb, depth, k, pose = render(boxes, width, height, **kw)
    return PointCloud.from_rgbd(rgb, depth, k, pose)


def solid_box(x: float, y: float, size, yaw: float = 0.0, color=(200, 40, 40)) -> list[Box]:
    """A closed box standing on the table at (x, y)."""
    return [Box((x, y, size[2] / 2), tuple(size), yaw, color)]


def open_box(x: float, y: float, size, yaw: float = 0.0, color=(40, 40, 200),
             wall: float = 0.008) -> list[Box]:
    """A box without a top: a floor slab and four walls of thickness ``wall``."""
    lx, ly, lz = size
    c, s = np.cos(yaw), np.sin(yaw)

    def at(dx: float, dy: float, z: float) -> tuple[float, float, float]:
        return (x + c * dx - s * dy, y + s * dx + c * dy, z)

    return [
        Box(at(0, 0, wall / 2), (lx, ly, wall), yaw, color),
        Box(at((lx - wall) / 2, 0, lz / 2), (wall, ly, lz), yaw, color),
        Box(at(-(lx - wall) / 2, 0, lz / 2), (wall, ly, lz), yaw, color),
        Box(at(0, (ly - wall) / 2, lz / 2), (lx - 2 * wall, wall, lz), yaw, color),
        Box(at(0, -(ly - wall) / 2, lz / 2), (lx - 2 * wall, wall, lz), yaw, color),
    ]


def lid(x: float, y: float, size, yaw: float = 0.0, color=(230, 200, 30),
        thickness: float = 0.006) -> list[Box]:
    """A lid of the box ``size`` lying closed on top of it (it adds ``thickness`` to the height)."""
    return [Box((x, y, size[2] + thickness / 2), (size[0], size[1], thickness), yaw, color)]


def beans(x: float, y: float, size, yaw: float = 0.0, fill: float = 0.5, wall: float = 0.008,
          color=(110, 70, 30)) -> list[Box]:
    """A layer of beans filling an open box/bowl of ``size`` to ``fill`` of its height."""
    inner = (size[0] - 2 * wall, size[1] - 2 * wall, fill * size[2])
    return [Box((x, y, wall + inner[2] / 2), inner, yaw, color)]
