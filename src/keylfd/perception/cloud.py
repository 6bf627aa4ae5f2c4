"""Organized coloured point clouds.

A :class:`PointCloud` is an H x W grid of XYZ + RGB in a named frame, as an
RGB-D camera delivers it.  Missing depth is NaN in all three coordinates, never
zero-filled, so that grid neighbourhoods stay meaningful.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from keylfd.errors import DataError


@dataclass(frozen=True, eq=False)
class PointCloud:
    """Organized coloured point cloud.

    Parameters
    ----------
    xyz : array, shape (H, W, 3)
        Point coordinates in metres in ``frame``; NaN where depth is missing.
    rgb : array, shape (H, W, 3), uint8
        Colour of every pixel (also where depth is missing).
    frame : str
        Name of the frame the coordinates are expressed in (e.g. ``"world"``).
    viewpoint : array, shape (3,), optional
        Position of the sensor in ``frame`` (PCL's sensor origin), used to
        orient normals towards the camera; ``None`` when unknown.
    self_mask : array, shape (H, W), bool, optional
        Pixels showing the robot itself, when the driver knows them (a real
        robot's self-filter from its kinematic model, a simulator's segmentation):
        perception never takes them for an object.  ``None`` when unknown.
    """

    xyz: np.ndarray
    rgb: np.ndarray
    frame: str = "world"
    viewpoint: np.ndarray | None = None
    self_mask: np.ndarray | None = None

    def __post_init__(self) -> None:
        xyz = np.asarray(self.xyz, dtype=np.float64)
        rgb = np.asarray(self.rgb)
        if xyz.ndim != 3 or xyz.shape[2] != 3 or xyz.shape[0] == 0 or xyz.shape[1] == 0:
            raise DataError(f"PointCloud.xyz: expected shape (H, W, 3) with H, W > 0, got {xyz.shape}")
        if rgb.shape != xyz.shape:
            raise DataError(f"PointCloud.rgb: expected shape {xyz.shape} like xyz, got {rgb.shape}")
        if rgb.dtype != np.uint8:
            if not np.issubdtype(rgb.dtype, np.integer) or rgb.min() < 0 or rgb.max() > 255:
                raise DataError(f"PointCloud.rgb: expected uint8 colours 0..255, got dtype {rgb.dtype}")
            rgb = rgb.astype(np.uint8)
        finite = np.isfinite(xyz)
        nan = np.isnan(xyz)
        if not (finite | nan).all():
            raise DataError("PointCloud.xyz: infinite coordinates (missing points must be NaN)")
        # A point is either whole or missing: a partly-NaN point is made fully missing (copied only then).
        # elementwise: reductions over a length-3 axis are slow
        n0, n1, n2 = nan[..., 0], nan[..., 1], nan[..., 2]
        missing = n0 | n1 | n2
        if (missing & ~(n0 & n1 & n2)).any():
            xyz = np.where(missing[..., None], np.nan, xyz)
        if self.viewpoint is not None:
            vp = np.asarray(self.viewpoint, dtype=np.float64)
            if vp.shape != (3,) or not np.isfinite(vp).all():
                raise DataError(
                    f"PointCloud.viewpoint: expected a finite position, shape (3,), got {vp.shape}")
            object.__setattr__(self, "viewpoint", vp)
        if self.self_mask is not None:
            mask = np.asarray(self.self_mask)
            if mask.shape != xyz.shape[:2] or mask.dtype != bool:
                raise DataError(f"PointCloud.self_mask: expected a bool array of shape {xyz.shape[:2]}, "
                                f"got {mask.dtype} {mask.shape}")
            object.__setattr__(self, "self_mask", mask)
        object.__setattr__(self, "xyz", xyz)
        object.__setattr__(self, "rgb", rgb)

    @property
    def shape(self) -> tuple[int, int]:
        """(H, W) of the grid."""
        return self.xyz.shape[0], self.xyz.shape[1]

    @property
    def valid(self) -> np.ndarray:
        """Boolean mask, shape (H, W): pixels with a measured point."""
        return ~np.isnan(self.xyz[..., 0])

    @property
    def n_valid(self) -> int:
        return int(self.valid.sum())

    def points(self) -> np.ndarray:
        """Measured points, shape (n, 3), in row-major grid order."""
        return self.xyz[self.valid]

    def colors(self) -> np.ndarray:
        """Colours of the measured points, shape (n, 3), uint8."""
        return self.rgb[self.valid]

    def transformed(self, matrix: np.ndarray, frame: str) -> PointCloud:
        """The same cloud expressed in another frame.

        Parameters
        ----------
        matrix : array, shape (4, 4)
            Homogeneous transform from this cloud's frame to ``frame``.
        """
        m = _check_matrix(matrix, "matrix")
        xyz = self.xyz @ m[:3, :3].T + m[:3, 3]
        vp = None if self.viewpoint is None else m[:3, :3] @ self.viewpoint + m[:3, 3]
        return PointCloud(xyz, self.rgb, frame, vp, self.self_mask)

    @classmethod
    def from_rgbd(
        cls,
        rgb: np.ndarray,
        depth: np.ndarray,
        intrinsics: np.ndarray,
        camera_pose: np.ndarray,
        frame: str = "world",
        self_mask: np.ndarray | None = None,
    ) -> PointCloud:
        """Back-project an RGB-D image pair through a pinhole camera.

        Parameters
        ----------
        rgb : array, shape (H, W, 3), uint8
        depth : array, shape (H, W)
            Metres along the optical axis; 0 or NaN mark missing depth.
        intrinsics : array, shape (3, 3)
            Pinhole matrix K = [[fx, 0, cx], [0, fy, cy], [0, 0, 1]] in pixels.
        camera_pose : array, shape (4, 4)
            Camera-to-``frame`` transform in the OpenCV camera convention
            (x right, y down, z forward).
        self_mask : array, shape (H, W), bool, optional
            The robot's own pixels (see the class).
        """
        depth = np.asarray(depth, dtype=np.float64)
        rgb = np.asarray(rgb)
        if depth.ndim != 2 or depth.size == 0:
            raise DataError(f"from_rgbd: depth: expected shape (H, W), got {depth.shape}")
        if rgb.shape != depth.shape + (3,):
            raise DataError(f"from_rgbd: rgb: expected shape {depth.shape + (3,)}, got {rgb.shape}")
        k = np.asarray(intrinsics, dtype=np.float64)
        if k.shape != (3, 3) or not np.isfinite(k).all():
            raise DataError(f"from_rgbd: intrinsics: expected a finite 3x3 matrix K, got shape {k.shape}")
        fx, fy, cx, cy = k[0, 0], k[1, 1], k[0, 2], k[1, 2]
        if fx <= 0 or fy <= 0:
            raise DataError(f"from_rgbd: intrinsics: focal lengths must be positive, got fx={fx}, fy={fy}")
        pose = _check_matrix(camera_pose, "camera_pose")
        if np.isinf(depth).any() or (depth < 0).any():
            raise DataError("from_rgbd: depth: expected metres >= 0 (0 or NaN = missing), "
                            "got negative or infinite values")
        h, w = depth.shape
        z = np.where(depth > 0, depth, np.nan)
        u = np.arange(w, dtype=np.float64)[None, :]
        v = np.arange(h, dtype=np.float64)[:, None]
        r, t = pose[:3, :3], pose[:3, 3]
        xu, yv = (u - cx) / fx, (v - cy) / fy
        # x_world = z * (R @ [xu, yv, 1]) + t, one axis at a time (no (H, W, 3) @ (3, 3) temporary)
        xyz = np.empty((h, w, 3))
        for i in range(3):
            xyz[..., i] = z * (r[i, 0] * xu + r[i, 1] * yv + r[i, 2]) + t[i]
        return cls(xyz, rgb, frame, pose[:3, 3].copy(), self_mask)


def _check_matrix(matrix: np.ndarray, name: str) -> np.ndarray:
    m = np.asarray(matrix, dtype=np.float64)
    if m.shape != (4, 4) or not np.isfinite(m).all():
        raise DataError(f"{name}: expected a finite 4x4 homogeneous transform, got shape {m.shape}")
    r = m[:3, :3]
    if not np.allclose(r @ r.T, np.eye(3), atol=1e-6) or np.linalg.det(r) < 0:
        raise DataError(f"{name}: the rotation block is not a proper rotation matrix")
    return m
