"""The 43-D goal-keyframe vector of Sec. 4.3.1: 16 box features + a 27-bin surface histogram.

Units: colours 0..255, lengths m, angles rad, volume m^3, area m^2.
"""

from __future__ import annotations

import numpy as np

from keylfd.perception.box import UprightBox

N_BINS = 9

#: Names of the 43 features, in order (0-based index = position in the vector).
FEATURE_NAMES: tuple[str, ...] = (
    "mean_r", "mean_g", "mean_b",  # 1. mean colour of the object's points, 0..255
    "n_points",  # 2. number of object points
    # 3. box centre (cloud frame; first-box frame in a GoalSequence)
    "centroid_x", "centroid_y", "centroid_z",
    "yaw",  # 4. box rotation about the table normal, rad in [-pi, pi)
    "volume",  # 5. box volume l*w*h, m^3
    "surface_area",  # 6. box surface 2(lw + lh + wh), m^2
    "side_x", "side_y", "side_z",  # 7. box sides: longer footprint side, shorter one, height (m)
    "aspect_ratio",  # 8. footprint shorter / longer side, in (0, 1]
    "area_per_volume",  # 9. surface area / volume / 100 (1/m scaled down to ~0.1..1)
    "volume_per_point",  # 10. volume in cm^3 / number of points
) + tuple(
    f"{angle}_bin{i}" for angle in ("alpha", "phi", "theta") for i in range(N_BINS)
)  # 11. surface histogram: 9 bins each of alpha, phi, theta; each block sums to 100

#: Index of the first histogram value and the slice of the pose-dependent features.
HISTOGRAM_START = 16
CENTROID = slice(4, 7)
YAW = 7

#: Ranges of the three Darboux angles, as PCL's VFH/FPFH bins them.
ANGLE_RANGES = ((-1.0, 1.0), (-1.0, 1.0), (-np.pi, np.pi))


def box_features(colors: np.ndarray, n_points: int, box: UprightBox) -> np.ndarray:
    """The 16 colour and box features, shape (16,), in FEATURE_NAMES order.

    Parameters
    ----------
    colors : array, shape (n, 3), uint8
    n_points : int
    box : UprightBox
    """
    lx, ly, lz = (float(s) for s in box.size)
    volume = lx * ly * lz
    area = 2.0 * (lx * ly + lx * lz + ly * lz)
    return np.concatenate(
        [
            colors.sum(axis=0, dtype=np.int64) / max(len(colors), 1),  # mean R, G, B
            [n_points],  # number of points
            box.pose[:3],  # box centre
            [box.yaw],  # rotation about the table normal
            [volume],  # l * w * h
            [area],  # 2 (lw + lh + wh)
            box.size,  # side lengths x (long), y (short), z (height)
            [min(lx, ly) / max(lx, ly)],  # footprint aspect ratio in (0, 1]
            [area / volume / 100.0],  # area / volume, scaled down by 100
            [volume * 1e6 / n_points],  # cm^3 per point
        ]
    )


def darboux_angles(points: np.ndarray, normals: np.ndarray) -> np.ndarray:
    """Centroid-to-point pair angles of PCL's VFH/FPFH, shape (n, 3): alpha, phi, theta.

    With the centroid c, its mean normal n_c (normalised) and for each point p
    with normal n_p, d = (p - c)/|p - c|: u = n_c, v = d x u (normalised, as in
    PCL's computePairFeatures), w = u x v; alpha = v . n_p, phi = u . d,
    theta = atan2(w . n_p, u . n_p).  Points at the centroid (|p - c| = 0) are dropped.

    Parameters
    ----------
    points, normals : array, shape (n, 3)
        Points with unit normals (no NaN).
    """
    alpha, phi, theta = _angles(tuple(points.T), tuple(normals.T))
    return np.stack([alpha, phi, theta], axis=1)


def _angles(points: tuple[np.ndarray, ...], normals: tuple[np.ndarray, ...]) -> tuple[np.ndarray, ...]:
    """alpha, phi, theta from point and normal components (x, y, z arrays)."""
    c = [float(np.mean(a, dtype=np.float64)) for a in points]
    u = np.array([np.mean(a, dtype=np.float64) for a in normals])
    u = (u / np.linalg.norm(u)).astype(points[0].dtype)  # u = mean normal at the centroid
    dx, dy, dz = (a - a.dtype.type(ck) for a, ck in zip(points, c))
    nx, ny, nz = normals
    vx, vy, vz = dy * u[2] - dz * u[1], dz * u[0] - dx * u[2], dx * u[1] - dy * u[0]  # v = (p - c) x u
    dist = np.sqrt(dx * dx + dy * dy + dz * dz)
    vn = np.sqrt(vx * vx + vy * vy + vz * vz)
    keep = (dist > 1e-9) & (vn > 1e-9 * dist)
    if not keep.all():
        dx, dy, dz, nx, ny, nz, vx, vy, vz, dist, vn = (
            a[keep] for a in (dx, dy, dz, nx, ny, nz, vx, vy, vz, dist, vn))
    # w = u x v with v normalised by 1/|v|; alpha = v . n_p and w . n_p share that factor.
    wx, wy, wz = u[1] * vz - u[2] * vy, u[2] * vx - u[0] * vz, u[0] * vy - u[1] * vx
    alpha = (vx * nx + vy * ny + vz * nz) / vn  # alpha = v . n_p
    phi = (u[0] * dx + u[1] * dy + u[2] * dz) / dist  # phi = u . (p - c)/|p - c|
    # theta = atan2(w . n_p, u . n_p)
    theta = np.arctan2(wx * nx + wy * ny + wz * nz, (u[0] * nx + u[1] * ny + u[2] * nz) * vn)
    return alpha, phi, theta


def surface_histogram(points: np.ndarray, normals: np.ndarray) -> np.ndarray:
    """The 27 surface features: 9 bins over each Darboux angle's range, each block summing to 100.

    Parameters
    ----------
    points : array, shape (n, 3)
    normals : array, shape (n, 3)
        Unit normals; rows with NaN (no normal could be estimated) are ignored.

    Returns
    -------
    array, shape (27,)
        Blocks alpha, phi, theta; all zero if no point has a normal.
    """
    ok = ~np.isnan(normals[:, 0])
    return histogram_of(tuple(points[ok].T), tuple(normals[ok].T))


def histogram_of(points: tuple[np.ndarray, ...], normals: tuple[np.ndarray, ...]) -> np.ndarray:
    """:func:`surface_histogram` from component arrays (x, y, z) of points and unit normals (no NaN)."""
    out = np.zeros(3 * N_BINS)
    if len(points[0]) < 2:
        return out
    angles = _angles(points, normals)
    if len(angles[0]) == 0:
        return out
    for k, (lo, hi) in enumerate(ANGLE_RANGES):
        # bin = floor(N (x - lo) / (hi - lo)), the top edge going into the last bin
        idx = np.clip(((angles[k] - lo) * (N_BINS / (hi - lo))).astype(np.int64), 0, N_BINS - 1)
        out[k * N_BINS : (k + 1) * N_BINS] = np.bincount(idx, minlength=N_BINS) * (100.0 / len(idx))
    return out
