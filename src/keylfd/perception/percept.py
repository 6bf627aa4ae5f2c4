"""One organized cloud -> the object of attention, its upright box and its 43-D feature vector.

Object of attention (the paper assumes a single one per skill):
* with ``near`` (a 3-D point, shape (3,), or a pose, shape (7,), e.g. the
  previous keyframe's box pose): the candidate whose point centroid is nearest to it;
* otherwise the candidate with the most points whose point centroid lies in
  the region of interest ``roi`` (default: the whole view).
Candidates are the merged, non-intruder segments of :mod:`keylfd.perception.segment`
(arms/hands reaching in from the image border and things floating high above
the table are rejected there) with at least ``min_object_points`` points;
pixels known to be the robot's can be excluded outright with ``ignore=``.
A segment that stands up off one side of another (:func:`hangs_on`: an open
lid on its hinge behind its box -- it has more visible points than the box)
is a part of that object, never an object of attention itself.

Object frame: the box's symmetric frames (a square footprint has four) are
told apart by the object itself (:func:`keylfd.perception.box.upright_box`):
with ``reference_yaw`` by continuity, else by the largest part standing up off it,
the x-axis pointing away from that part's centroid; an object with neither
gets the frame nearest yaw 0.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from scipy.spatial import cKDTree

from keylfd.errors import DataError, ObjectNotFound
from keylfd.perception.box import UprightBox, upright_box
from keylfd.perception.cloud import PointCloud
from keylfd.perception.features import box_features, histogram_of
from keylfd.perception.normals import normal_planes
from keylfd.perception.segment import SegmentParams, segment_objects
from keylfd.perception.table import TablePlane, fit_table

#: Smallest grid perception accepts: segmentation needs image neighbours.
MIN_GRID = 8


@dataclass(frozen=True)
class PerceptionParams:
    """Hyperparameters of :func:`perceive` (metres unless stated).

    Attributes
    ----------
    table_threshold : float
        RANSAC inlier distance of the table plane.
    table_stride : int
        RANSAC sub-grid step, pixels.
    segment : SegmentParams
        Segmentation thresholds.
    min_object_points : int
        An object with fewer points is implausibly small: ObjectNotFound.
    top_quantile : float
        Height quantile taken as the object's top.
    square_tolerance : float
        Footprints whose sides differ less than this are square (four frames fit, see the module docstring).
    attach_distance : float
        Distance and height margin of a part standing up off an object, see :func:`hangs_on`.
    normal_radius, normal_window : int
        Grid normal estimation: difference half-step and smoothing window, pixels.
    random_state : int or None
        Seed of the table RANSAC.
    """

    table_threshold: float = 0.01
    table_stride: int = 4
    segment: SegmentParams = field(default_factory=SegmentParams)
    min_object_points: int = 100
    top_quantile: float = 0.99
    square_tolerance: float = 0.01
    attach_distance: float = 0.02
    normal_radius: int = 2
    normal_window: int = 5
    random_state: int | None = 0


@dataclass(frozen=True, eq=False)
class Percept:
    """The object of attention in one cloud.

    Attributes
    ----------
    features : array, shape (43,)
        The goal-keyframe vector, in ``FEATURE_NAMES`` order (centroid/yaw in the cloud's frame).
    box_pose : array, shape (7,)
        x, y, z, qw, qx, qy, qz of the upright box centre in the cloud's frame (z-axis = table normal).
    box_size : array, shape (3,)
        Box sides along its x (longer footprint side), y and z axes, metres.
    yaw : float
        Box rotation about the table normal, rad in [-pi, pi).
    n_points : int
    visible_fraction : float
        Points now / points expected (1.0 when nothing was expected), clipped to [0, 1].
    indices : array, shape (n_points,)
        Flat row-major indices of the object's pixels in the H x W grid.
    points : array, shape (n_points, 3)
    colors : array, shape (n_points, 3), uint8
    table : TablePlane
    """

    features: np.ndarray
    box_pose: np.ndarray
    box_size: np.ndarray
    yaw: float
    n_points: int
    visible_fraction: float
    indices: np.ndarray
    points: np.ndarray
    colors: np.ndarray
    table: TablePlane

    def mask(self, shape: tuple[int, int]) -> np.ndarray:
        """Boolean (H, W) mask of the object's pixels."""
        m = np.zeros(shape[0] * shape[1], dtype=bool)
        m[self.indices] = True
        return m.reshape(shape)


def perceive(
    cloud: PointCloud,
    near: np.ndarray | None = None,
    *,
    roi: tuple[np.ndarray, np.ndarray] | None = None,
    reference_yaw: float | None = None,
    expected_points: int | None = None,
    ignore: np.ndarray | None = None,
    params: PerceptionParams = PerceptionParams(),
) -> Percept:
    """Find the object of attention in an organized cloud and compute its features.

    Parameters
    ----------
    cloud : PointCloud
        Organized (H x W, both >= 8) cloud of a table top seen from above.
    near : array, shape (3,) or (7,), optional
        A point or pose; the candidate nearest to it is chosen.
    roi : (lo, hi), arrays of shape (3,), optional
        Axis-aligned region of the cloud's frame the chosen object's centroid must lie in.
    reference_yaw : float, optional
        Yaw (rad) whose nearest symmetric frame is kept (tracking), instead of the frame from an
        attached part.
    expected_points : int, optional
        Point count of the unoccluded object (e.g. from an earlier keyframe), for ``visible_fraction``.
    ignore : array, shape (H, W), bool, optional
        Pixels never taken for an object, in addition to the cloud's ``self_mask``
        (the robot's own pixels, when the driver knows them).
    params : PerceptionParams

    Raises
    ------
    DataError
        Not an organized cloud, bad ``near`` / ``roi`` / ``ignore``.
    ObjectNotFound
        Empty or all-NaN cloud, no table, no candidate, or an implausibly small object.
    """
    if not isinstance(cloud, PointCloud):
        raise DataError(f"perceive: expected a PointCloud, got {type(cloud).__name__}")
    h, w = cloud.shape
    if h < MIN_GRID or w < MIN_GRID:
        raise DataError(
            f"perceive: needs an organized cloud of at least {MIN_GRID} x {MIN_GRID} pixels, got {h} x {w} "
            "(an unorganized cloud, e.g. from PLY, has no image neighbourhoods)"
        )
    target = _check_near(near)
    box_roi = _check_roi(roi)
    table = fit_table(
        cloud.xyz, cloud.viewpoint, inlier_threshold=params.table_threshold, stride=params.table_stride,
        random_state=params.random_state,
    )
    if ignore is not None:
        ignore = np.asarray(ignore)
        if ignore.shape != (h, w) or ignore.dtype != bool:
            raise DataError(f"perceive: ignore: expected a bool mask of shape {(h, w)}, "
                            f"got {ignore.dtype} {ignore.shape}")
    if cloud.self_mask is not None:
        ignore = cloud.self_mask if ignore is None else ignore | cloud.self_mask
    seg = segment_objects(cloud.xyz, cloud.rgb, table, params.segment, ignore)
    flat_xyz = cloud.xyz.reshape(-1, 3)
    # Speckle (flying pixels at a rim) is neither an object nor a part that could turn its frame.
    sized = [idx for idx in seg.objects if len(idx) >= params.min_object_points]
    shapes = [_Footprint.of(flat_xyz[idx], table) for idx in sized]
    d = params.attach_distance
    candidates = [idx for k, idx in enumerate(sized)
                  if not any(hangs_on(shapes[k], other, d) for j, other in enumerate(shapes) if j != k)]
    if box_roi is not None:
        candidates = [idx for idx in candidates if _in_box(flat_xyz[idx].mean(axis=0), box_roi)]
    if not candidates:
        largest = max((len(o) for o in seg.objects), default=0)
        raise ObjectNotFound(
            f"no object on the table: {seg.n_candidates} points above it, largest plausible segment "
            f"{largest} points (need {params.min_object_points}), "
            f"{len(seg.intruders)} rejected as hand/arm/cut off"
        )
    pick = 0  # segments come largest first
    if target is not None:
        pick = int(np.argmin([np.linalg.norm(flat_xyz[idx].mean(axis=0) - target) for idx in candidates]))
    chosen = candidates[pick]
    cue = None
    if reference_yaw is None:
        host = shapes[next(k for k, o in enumerate(sized) if o is chosen)]
        parts = [idx for idx, shape in zip(sized, shapes) if hangs_on(shape, host, d)]  # largest first
        cue = flat_xyz[parts[0]].mean(axis=0) if parts else None
    return describe(cloud, chosen, table, reference_yaw=reference_yaw, away_from=cue,
                    expected_points=expected_points, params=params)


@dataclass(frozen=True, eq=False)
class _Footprint:
    """What :func:`hangs_on` needs of a segment: lowest and top height (m), a subsample of its footprint."""

    low: float
    top: float
    xy: np.ndarray

    @classmethod
    def of(cls, points: np.ndarray, table: TablePlane, stride: int = 4) -> _Footprint:
        # every stride-th point: a part touches along an edge, not at one point
        h = table.height(points)
        return cls(float(h.min()), float(np.quantile(h, 0.99)), table.to_plane(points[::stride]))


def hangs_on(part: _Footprint, host: _Footprint, distance: float) -> bool:
    """Whether a segment stands up off one side of another: an open lid on its box's hinge.

    The part reaches down no lower than the host's top (less ``distance``), rises above it by more
    than ``distance``, and comes within ``distance`` (m, in the table plane) of it.  A segment of
    the same height beside another -- two blocks side by side, a piece of a rim -- does not.  Known
    limit: a tall box touching a low one, seen straight from above (no side visible), looks the same.
    """
    if part.low < host.top - distance or part.top <= host.top + distance:
        return False
    gap, _ = cKDTree(host.xy).query(part.xy, distance_upper_bound=distance)
    return bool(np.isfinite(gap).any())


def describe(
    cloud: PointCloud,
    indices: np.ndarray,
    table: TablePlane,
    *,
    reference_yaw: float | None = None,
    away_from: np.ndarray | None = None,
    expected_points: int | None = None,
    params: PerceptionParams = PerceptionParams(),
) -> Percept:
    """Box and features of a given object (flat grid ``indices``) standing on ``table``.

    ``reference_yaw`` and ``away_from`` choose among the box's symmetric frames, see
    :func:`keylfd.perception.box.upright_box`.
    """
    h, w = cloud.shape
    flat_xyz = cloud.xyz.reshape(-1, 3)
    points = flat_xyz[indices]
    colors = cloud.rgb.reshape(-1, 3)[indices]
    n = len(indices)
    rr, cc = np.divmod(indices, w)
    pad = params.normal_radius + params.normal_window
    r0, r1 = max(rr.min() - pad, 0), min(rr.max() + pad + 1, h)
    c0, c1 = max(cc.min() - pad, 0), min(cc.max() + pad + 1, w)
    mask = np.zeros((r1 - r0, c1 - c0), dtype=bool)
    mask[rr - r0, cc - c0] = True
    crop = cloud.xyz[r0:r1, c0:c1]
    found = normal_planes(crop, mask, cloud.viewpoint, table.normal, radius=params.normal_radius,
                          window=params.normal_window)
    if found is None:
        hist, spacing, lattice = histogram_of((np.empty(0),) * 3, (np.empty(0),) * 3), 0.0, 0.0
    else:
        ok = found.ok
        hist = histogram_of(tuple(p[ok] for p in found.points), tuple(c[ok] for c in found.normals))
        # Ground-sample distance and row direction, for the hull's sampling correction: the top face
        # dominates from above and is parallel to the table.
        along = table.axes @ found.row_step
        spacing, lattice = float(np.hypot(*along)), float(np.arctan2(along[1], along[0]))
    box: UprightBox = upright_box(
        points, table, sample_spacing=spacing, lattice_angle=lattice, top_quantile=params.top_quantile,
        reference_yaw=reference_yaw, away_from=away_from, square_tolerance=params.square_tolerance,
    )
    features = np.concatenate([box_features(colors, n, box), hist])
    visible = 1.0 if not expected_points else float(min(1.0, n / expected_points))
    return Percept(features, box.pose, box.size, box.yaw, n, visible, indices, points, colors, table)


def _in_box(point: np.ndarray, box: tuple[np.ndarray, np.ndarray]) -> bool:
    return bool(np.all(point >= box[0]) and np.all(point <= box[1]))


def _check_near(near: np.ndarray | None) -> np.ndarray | None:
    if near is None:
        return None
    arr = np.asarray(near, dtype=np.float64)
    if arr.shape not in ((3,), (7,)) or not np.isfinite(arr).all():
        raise DataError(f"perceive: near: expected a finite point (3,) or pose (7,), got shape {arr.shape}")
    return arr[:3]


def _check_roi(roi: tuple[np.ndarray, np.ndarray] | None) -> tuple[np.ndarray, np.ndarray] | None:
    if roi is None:
        return None
    try:
        lo, hi = (np.asarray(r, dtype=np.float64) for r in roi)
    except (TypeError, ValueError):
        raise DataError("perceive: roi: expected a pair (lo, hi) of 3-D corners") from None
    if (lo.shape != (3,) or hi.shape != (3,) or not (np.isfinite(lo).all() and np.isfinite(hi).all())
            or np.any(lo > hi)):
        raise DataError("perceive: roi: expected finite corners lo <= hi, each shape (3,)")
    return lo, hi
