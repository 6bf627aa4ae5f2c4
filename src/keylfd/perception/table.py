"""The supporting table: a plane fitted robustly to an organized cloud.

RANSAC runs on a regular sub-grid of the image (every ``stride``-th pixel in
both directions), scoring hypotheses on a random subset of those points; the
winner is refined by least squares (total least squares through the inliers'
centroid) on all sub-grid inliers.  The table is the dominant plane of the
view, which holds for a camera looking down at a table top.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from keylfd.errors import ObjectNotFound


@dataclass(frozen=True, eq=False)
class TablePlane:
    """A table plane ``normal . p + offset = 0`` with an in-plane basis.

    Attributes
    ----------
    normal : array, shape (3,)
        Unit normal pointing to the side the camera is on ("up").
    offset : float
        Plane offset; ``height(p) = normal . p + offset`` is the signed height above the table.
    axes : array, shape (2, 3)
        Orthonormal in-plane basis e1, e2 with e1 x e2 = normal; e1 is the
        frame's x-axis projected on the plane (its y-axis when x is nearly
        parallel to the normal).  Yaw angles are measured from e1 towards e2.
    inlier_fraction : float
        Fraction of the sub-grid's measured points within the inlier threshold.
    """

    normal: np.ndarray
    offset: float
    axes: np.ndarray
    inlier_fraction: float

    def height(self, xyz: np.ndarray) -> np.ndarray:
        """Signed height above the table of points, shape (..., 3) -> (...); NaN stays NaN."""
        return xyz @ self.normal + self.offset

    def origin(self) -> np.ndarray:
        """The point of the plane closest to the frame origin, shape (3,)."""
        return -self.offset * self.normal

    def to_plane(self, xyz: np.ndarray) -> np.ndarray:
        """In-plane coordinates (along e1, e2), shape (..., 2), of points (..., 3)."""
        return (xyz - self.origin()) @ self.axes.T


def fit_table(
    xyz: np.ndarray,
    viewpoint: np.ndarray | None = None,
    *,
    inlier_threshold: float = 0.01,
    stride: int = 4,
    n_hypotheses: int = 100,
    n_score: int = 1000,
    min_inlier_fraction: float = 0.2,
    min_points: int = 50,
    random_state: int | None = 0,
) -> TablePlane:
    """Fit the table plane to an organized cloud.

    Parameters
    ----------
    xyz : array, shape (H, W, 3)
        Organized points, NaN where missing.
    viewpoint : array, shape (3,), optional
        Sensor position; the normal is turned towards it.  Without one (or when
        it lies within 5 cm of the plane) the normal is turned towards the
        frame origin (the sensor of a camera-frame cloud), and when that too
        lies within 5 cm of the plane, towards the frame's +z axis.  A world
        frame whose origin is off the table (e.g. on the floor) needs the viewpoint.
    inlier_threshold : float
        Distance (m) within which a point counts as on the plane.
    stride : int
        Sub-grid step in pixels for RANSAC.
    min_inlier_fraction : float
        Below this share of the sub-grid's points on the best plane there is no table.

    Raises
    ------
    ObjectNotFound
        Too few measured points, or no plane holding ``min_inlier_fraction`` of them.
    """
    sub = xyz[::stride, ::stride].reshape(-1, 3)  # NaN rows stay: they never count as inliers
    valid = np.flatnonzero(~np.isnan(sub[:, 0]))
    m = len(valid)
    if m < max(min_points, 3):
        raise ObjectNotFound(
            f"no table: only {m} measured points on the sampling grid (need {max(min_points, 3)})")
    rng = np.random.default_rng(random_state)
    picks = valid[rng.integers(0, m, size=(n_hypotheses, 3))]
    p0 = sub[picks[:, 0]]
    normals = np.cross(sub[picks[:, 1]] - p0, sub[picks[:, 2]] - p0)
    norms = np.linalg.norm(normals, axis=1)
    ok = norms > 1e-9
    if not ok.any():
        raise ObjectNotFound("no table: the measured points are degenerate (collinear)")
    normals = normals[ok] / norms[ok, None]
    offsets = -np.einsum("ij,ij->i", normals, p0[ok])
    score_pts = sub[valid[rng.integers(0, m, size=n_score)]]
    counts = (np.abs(score_pts @ normals.T + offsets) < inlier_threshold).sum(axis=0)
    best = int(np.argmax(counts))
    normal, offset = normals[best], float(offsets[best])
    # Least-squares refinement on the winner's inliers (total least squares through their centroid).
    with np.errstate(invalid="ignore"):
        inl = sub[np.abs(sub @ normal + offset) < inlier_threshold]
    if len(inl) >= 3:
        centre = inl.sum(axis=0) / len(inl)
        centred = inl - centre
        _, vecs = np.linalg.eigh(centred.T @ centred)
        normal = vecs[:, 0]
        offset = float(-normal @ centre)
    with np.errstate(invalid="ignore"):
        fraction = float((np.abs(sub @ normal + offset) < inlier_threshold).sum()) / m
    if fraction < min_inlier_fraction:
        raise ObjectNotFound(
            f"no table: the best plane holds {fraction:.0%} of the measured points "
            f"(need {min_inlier_fraction:.0%})"
        )
    if viewpoint is not None and abs(normal @ viewpoint + offset) > 0.05:
        sign = np.sign(normal @ viewpoint + offset)
    elif abs(offset) > 0.05:
        sign = np.sign(offset)  # the frame origin's side: the sensor, for a cloud in the camera frame
    else:
        sign = np.sign(normal[2]) or 1.0  # a world frame through the table: z up
    normal, offset = sign * normal, sign * offset
    return TablePlane(normal, offset, _plane_axes(normal), fraction)


def _plane_axes(normal: np.ndarray) -> np.ndarray:
    ref = np.array([1.0, 0.0, 0.0]) if abs(normal[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
    e1 = ref - (ref @ normal) * normal
    e1 /= np.linalg.norm(e1)
    e2 = np.cross(normal, e1)
    return np.stack([e1, e2])
