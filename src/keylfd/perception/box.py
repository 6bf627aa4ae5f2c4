"""Upright rotated bounding box of an object standing on the table.

The box's z-axis is the table normal.  Its footprint and yaw are the
minimum-area rectangle of the object's points projected on the table plane
(convex hull, then rotating calipers: the optimal rectangle has a side on a
hull edge), widened by the expected shortfall of the hull of pixel samples
(:func:`sampling_shortfall`); its height runs from the table plane to the
object's top (a noise-robust highest point, see :func:`upright_box`); the box
centre is at table height + height / 2.  From a single overhead view this
recovers a box's true size, which a PCA or minimal 3-D oriented box of the
visible surface does not.

Which of the symmetric frames: a rectangle looks the same after a half turn,
a (near) square footprint -- sides within ``square_tolerance`` -- after a
quarter turn.  The box x-side is the longer footprint side (either side of a
square), and of the 2 (4) frames that fit, the yaw (angle from the table
basis e1 towards e2, about the normal, in [-180 deg, 180 deg)) is chosen by
the object, in this order:

1. continuity: the frame nearest (on the full circle) to ``reference_yaw``,
   e.g. the previous keyframe's -- a tracked object keeps its frame;
2. an asymmetric cue: with ``away_from`` (a point beside the object, e.g. the
   centroid of a part standing off one side of it -- an open lid behind its
   box, a handle), the frame whose x-axis points most directly away from it;
3. otherwise, one fixed choice relative to the robot: the frame nearest
   yaw 0, so a rectangle's yaw lies in [-90 deg, 90 deg) and a square's in
   [-45 deg, 45 deg).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.spatial import ConvexHull, QhullError
from scipy.spatial.transform import Rotation

from keylfd.errors import ObjectNotFound
from keylfd.perception.table import TablePlane

HALF_PI = np.pi / 2


@dataclass(frozen=True, eq=False)
class UprightBox:
    """A box standing on the table.

    Attributes
    ----------
    pose : array, shape (7,)
        x, y, z, qw, qx, qy, qz of the box centre in the cloud's frame; z-axis = table normal.
    size : array, shape (3,)
        Side lengths along the box x (longer footprint side), y and z (height) axes, metres.
    yaw : float
        Rotation about the table normal from e1, radians, in [-pi, pi).
    """

    pose: np.ndarray
    size: np.ndarray
    yaw: float


def wrap_half_turn(angle: np.ndarray | float) -> np.ndarray | float:
    """Wrap angles (rad) into [-pi/2, pi/2): the yaw range of a box, which is symmetric under a half turn."""
    return (np.asarray(angle) + HALF_PI) % np.pi - HALF_PI


def wrap_turn(angle: np.ndarray | float) -> np.ndarray | float:
    """Wrap angles (rad) into [-pi, pi)."""
    return (np.asarray(angle) + np.pi) % (2 * np.pi) - np.pi


def min_area_rectangle(xy: np.ndarray) -> tuple[np.ndarray, float, float, float]:
    """Minimum-area rectangle around 2-D points by rotating calipers over convex-hull edges.

    Parameters
    ----------
    xy : array, shape (n, 2)

    Returns
    -------
    centre : array, shape (2,)
    length, width : float
        Side lengths, ``length >= width``.
    angle : float
        Direction of the ``length`` side, radians in [-pi/2, pi/2).
    """
    try:
        cand = _drop_interior(xy)
        hull = cand[ConvexHull(cand).vertices]
    except (QhullError, ValueError) as err:
        raise ObjectNotFound(f"object footprint is degenerate ({len(xy)} points on a line): {err}") from None
    edges = np.roll(hull, -1, axis=0) - hull
    dirs = edges / np.linalg.norm(edges, axis=1, keepdims=True)
    perp = np.stack([-dirs[:, 1], dirs[:, 0]], axis=1)
    a = hull @ dirs.T  # (n_vertices, n_edges): coordinates along each candidate side direction
    b = hull @ perp.T
    ext_a = a.max(axis=0) - a.min(axis=0)
    ext_b = b.max(axis=0) - b.min(axis=0)
    k = int(np.argmin(ext_a * ext_b))
    mid_a = 0.5 * (a[:, k].max() + a[:, k].min())
    mid_b = 0.5 * (b[:, k].max() + b[:, k].min())
    centre = mid_a * dirs[k] + mid_b * perp[k]
    d = dirs[k] if ext_a[k] >= ext_b[k] else perp[k]
    length, width = max(ext_a[k], ext_b[k]), min(ext_a[k], ext_b[k])
    return centre, float(length), float(width), float(wrap_half_turn(np.arctan2(d[1], d[0])))


def _drop_interior(xy: np.ndarray) -> np.ndarray:
    """Akl-Toussaint heuristic: drop points strictly inside the octagon of extremes in 8 directions.

    Those points cannot be hull vertices, so the hull is unchanged but far cheaper to compute.
    """
    if len(xy) < 64:
        return xy
    # float32: a cheap, conservative pre-filter
    x, y = xy[:, 0].astype(np.float32), xy[:, 1].astype(np.float32)
    extremes = []
    for proj in (x, x + y, y, y - x):  # 4 directions, min and max: 8 extremes
        extremes += [int(np.argmax(proj)), int(np.argmin(proj))]
    poly = xy[np.unique(extremes)]
    if len(poly) < 3:
        return xy
    centre = poly.mean(axis=0)
    poly = poly[np.argsort(np.arctan2(poly[:, 1] - centre[1], poly[:, 0] - centre[0]))]  # counter-clockwise
    inside = np.ones(len(xy), dtype=bool)
    for a, b in zip(poly, np.roll(poly, -1, axis=0)):
        # strictly left of the CCW edge a->b: (b - a) x (p - a) > 0, i.e. ex*y - ey*x > ex*ay - ey*ax,
        # with a margin (1 mm) that keeps float32 round-off on the safe side
        ex, ey = b - a
        inside &= (np.float32(ex) * y - np.float32(ey) * x
                   > np.float32(ex * a[1] - ey * a[0] + 1e-3 * np.hypot(ex, ey)))
    return xy[~inside]


def sampling_shortfall(edge: float, angle: float, spacing: float) -> float:
    """Expected shortfall of the hull of a square pixel lattice's samples across two parallel edges.

    For edges of length ``edge`` at ``angle`` (rad) to the lattice, each
    lattice column crossing an edge contributes samples whose distances to it
    form a progression of step P = cos(angle) (angle folded to [0, 45 deg])
    with offset k sin(angle) mod P.  With g_i the gaps between those offsets
    around the circle of length P, the expected distance from an edge (at a
    uniformly random position) to the nearest sample is sum(g_i^2) / (2 P)
    spacings; two edges give twice that.  Edges along the lattice: one
    spacing in all; oblique edges with many distinct offsets: almost nothing.
    """
    a = abs(float(wrap_half_turn(angle)))
    a = min(a, HALF_PI - a)
    period = np.cos(a)
    columns = int(edge * period / spacing) + 1
    offsets = np.sort((np.arange(columns) * np.sin(a)) % period)
    gaps = np.diff(np.concatenate([offsets, [offsets[0] + period]]))
    return float(spacing * np.sum(gaps**2) / period)


def _top_height(heights: np.ndarray, quantile: float, band: float, resolution: float = 2.5e-4) -> float:
    """Median height of the points within ``band`` of the ``quantile`` height, from a height histogram.

    Binning at ``resolution`` (m) replaces two O(n log n)-ish selections by one counting pass;
    the result is exact to half a bin.
    """
    lowest = float(heights.min())
    bins = ((heights - lowest) * (1.0 / resolution)).astype(np.int64)
    cdf = np.cumsum(np.bincount(bins))
    n = len(heights)
    high = int(np.searchsorted(cdf, quantile * n))  # bin of the quantile
    first = max(high - int(band / resolution), 0)
    below = cdf[first - 1] if first > 0 else 0
    mid = int(np.searchsorted(cdf, below + 0.5 * (n - below)))  # median of the points from ``first`` up
    return lowest + (mid + 0.5) * resolution


def upright_box(
    points: np.ndarray,
    table: TablePlane,
    *,
    sample_spacing: float = 0.0,
    lattice_angle: float = 0.0,
    top_quantile: float = 0.99,
    top_band: float = 0.01,
    reference_yaw: float | None = None,
    away_from: np.ndarray | None = None,
    square_tolerance: float = 0.01,
) -> UprightBox:
    """Fit the upright box of an object's points.

    Parameters
    ----------
    points : array, shape (n, 3)
        Object points in the cloud's frame.
    table : TablePlane
    sample_spacing : float
        Ground distance between neighbouring pixels on the object (m), 0 for no sampling correction.
    lattice_angle : float
        Direction (rad, in the table basis) of the pixel rows on the table.
        The hull of pixel centres falls short of the true outline; each side
        is widened by the expected shortfall, see :func:`sampling_shortfall`.
    top_quantile, top_band : float
        The top is the median height of the points within ``top_band`` of the
        ``top_quantile`` height quantile: the highest surface, robust to depth noise and flying pixels.
    reference_yaw : float, optional
        Yaw (rad) whose nearest symmetric frame is kept (continuity; see the module docstring).
    away_from : array, shape (3,), optional
        A point (cloud frame) the x-axis should point away from, used when there is no ``reference_yaw``.
    square_tolerance : float
        Footprints whose sides differ by less than this (m) count as square.
    """
    top = _top_height(table.height(points), top_quantile, top_band)
    if top <= 0:
        raise ObjectNotFound(f"object top {top:.4f} m is not above the table")
    centre2, length, width, yaw = min_area_rectangle(table.to_plane(points))
    if sample_spacing > 0:
        width, length = (
            width + sampling_shortfall(length, yaw - lattice_angle, sample_spacing),
            length + sampling_shortfall(width, yaw + HALF_PI - lattice_angle, sample_spacing),
        )
        if width > length:
            length, width, yaw = width, length, float(wrap_half_turn(yaw + HALF_PI))
    step = HALF_PI if length - width < square_tolerance else np.pi
    candidates = wrap_turn(yaw + step * np.arange(round(2 * np.pi / step)))
    if reference_yaw is not None:
        score = -np.abs(wrap_turn(candidates - reference_yaw))
    elif away_from is not None:
        d = table.to_plane(np.asarray(away_from, dtype=np.float64)[None, :3])[0] - centre2
        score = -(np.cos(candidates) * d[0] + np.sin(candidates) * d[1])
    else:
        score = -np.abs(candidates)
    k = int(np.argmax(score))
    if k % 2 and step == HALF_PI:  # a quarter turn: the x-side is the other side of the (near) square
        length, width = width, length
    yaw = float(candidates[k])
    e1, e2 = table.axes
    x_axis = np.cos(yaw) * e1 + np.sin(yaw) * e2
    y_axis = np.cross(table.normal, x_axis)
    rot = np.stack([x_axis, y_axis, table.normal], axis=1)
    centre = table.origin() + centre2[0] * e1 + centre2[1] * e2 + 0.5 * top * table.normal
    quat = Rotation.from_matrix(rot).as_quat(scalar_first=True, canonical=True)
    return UprightBox(np.concatenate([centre, quat]), np.array([length, width, top]), yaw)
