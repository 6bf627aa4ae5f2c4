"""Surface normals on the organized grid (no neighbour search).

In the spirit of PCL's integral-image normal estimation (average 3-D
gradient): the object's points are box-filtered over a ``window`` x ``window``
image neighbourhood using only object pixels (so the table never blends in),
then the normal is the cross product of the smoothed horizontal and vertical
central differences ``radius`` pixels apart.  Guards: a pixel gets no normal
(NaN) when any of its four difference neighbours is missing or off the
object, when a smoothed difference is longer than ``discontinuity`` times
the object's median difference, or when the smoothing window or the stencil
reaches a raw neighbour step longer than ``step`` metres (a depth
discontinuity such as a bowl's rim above its beans).

Arithmetic is float32 on contiguous coordinate planes (round-off ~1e-7 m,
far below sensor noise); box sums are shifted adds, exact and cheap for small windows.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True, eq=False)
class NormalPlanes:
    """Result of :func:`normal_planes`, all planes float32 over ``core`` of the patch.

    Attributes
    ----------
    core : (slice, slice)
        The part of the patch the planes cover.
    ok : array, bool
        Where a normal was estimated.
    normals, points : tuple of 3 arrays
        Unit normal and point components (meaningless where not ``ok``).
    row_step : array, shape (3,)
        Median 3-D step between horizontally adjacent pixels (smoothed): the
        pixel spacing and direction of the image rows on the surface.
    """

    core: tuple[slice, slice]
    ok: np.ndarray
    normals: tuple[np.ndarray, ...]
    points: tuple[np.ndarray, ...]
    row_step: np.ndarray


def _box_sum(a: np.ndarray, k: int) -> np.ndarray:
    """Sums over k x k windows, 'valid' mode: shape (h - k + 1, w - k + 1)."""
    rows = a[: a.shape[0] - k + 1].copy()
    for i in range(1, k):
        rows += a[i : a.shape[0] - k + 1 + i]
    out = rows[:, : a.shape[1] - k + 1].copy()
    for j in range(1, k):
        out += rows[:, j : a.shape[1] - k + 1 + j]
    return out


def grid_normals(
    xyz: np.ndarray, mask: np.ndarray, viewpoint: np.ndarray | None, up: np.ndarray, **options: float
) -> np.ndarray:
    """Unit normals of the masked pixels of an organized patch, as one array over the whole patch.

    Parameters
    ----------
    xyz, mask, viewpoint, up, **options
        As :func:`normal_planes` (options ``radius``, ``window``, ``discontinuity``, ``step``).

    Returns
    -------
    array, shape (h, w, 3)
        Unit normals; NaN where none could be estimated (always within
        ``radius + window // 2`` pixels of the patch border) or outside the mask.
    """
    h, w = mask.shape
    out = np.full((h, w, 3), np.nan)
    found = normal_planes(xyz, mask, viewpoint, up, **options)
    if found is not None:
        for k in range(3):
            out[found.core[0], found.core[1], k] = np.where(found.ok, found.normals[k], np.nan)
    return out


def normal_planes(
    xyz: np.ndarray,
    mask: np.ndarray,
    viewpoint: np.ndarray | None,
    up: np.ndarray,
    *,
    radius: int = 2,
    window: int = 5,
    discontinuity: float = 3.0,
    step: float = 0.02,
) -> NormalPlanes | None:
    """Normals as float32 planes over the patch's core, the fast path of :func:`grid_normals`.

    Parameters
    ----------
    xyz : array, shape (h, w, 3)
        Organized points (NaN where missing), typically a crop around the object.
    mask : array, shape (h, w), bool
        Object pixels; only they contribute and only they get normals.
    viewpoint : array, shape (3,) or None
        Normals are turned towards it; when None, towards ``up``.
    up : array, shape (3,)
        The table normal.
    radius, window : int
        Half-distance of the central differences and (odd) smoothing window, pixels.
    discontinuity : float
        No normal where a smoothed difference is longer than this many times the object's median one.
    step : float
        No normal where the window or the stencil reaches a raw neighbour step longer than this, metres.

    Returns
    -------
    NormalPlanes or None
        None when no pixel gets a normal.
    """
    h, w = mask.shape
    r, half = radius, window // 2
    e = r + half  # border without normals
    if h <= 2 * e or w <= 2 * e:
        return None
    m = mask & ~np.isnan(xyz[..., 0])
    planes = [xyz[..., k].astype(np.float32) for k in range(3)]
    off = ~m
    for p in planes:
        p[off] = 0.0  # only object pixels contribute (and no NaN)
    count = _box_sum(m.astype(np.float32), window)  # centred at (i + half, j + half)
    inv = np.where(count > 0, 1.0 / np.maximum(count, 1.0), 0.0).astype(np.float32)
    smooth = [_box_sum(p, window) * inv for p in planes]
    hs, ws = count.shape
    dx = [s[r : hs - r, 2 * r :] - s[r : hs - r, : ws - 2 * r] for s in smooth]  # centred at (i + e, j + e)
    dy = [s[2 * r :, r : ws - r] - s[: hs - 2 * r, r : ws - r] for s in smooth]
    core = (slice(e, h - e), slice(e, w - e))
    ok = (m[core] & m[e : h - e, e + r : w - e + r] & m[e : h - e, e - r : w - e - r]
          & m[e + r : h - e + r, e : w - e] & m[e - r : h - e - r, e : w - e])
    if not ok.any():
        return None
    # Raw neighbour steps longer than ``step``: no normal where the window or stencil reaches one.
    jump = np.zeros((h, w), dtype=np.float32)
    for a, b in (((slice(None), slice(1, None)), (slice(None), slice(None, -1))),
                 ((slice(1, None), slice(None)), (slice(None, -1), slice(None)))):
        d2 = sum((p[a] - p[b]) ** 2 for p in planes)
        big = (d2 > step**2) & m[a] & m[b]
        jump[a] += big
        jump[b] += big
    if jump.any():
        reach = half + r
        near = _box_sum(np.pad(jump, reach), 2 * reach + 1)[core] > 0
        ok &= ~near
    lx = dx[0] ** 2 + dx[1] ** 2 + dx[2] ** 2
    ly = dy[0] ** 2 + dy[1] ** 2 + dy[2] ** 2
    if not ok.any():
        return None
    typical = np.median(lx[ok][::4])  # squared lengths: compare with discontinuity**2
    ok &= (lx < discontinuity**2 * typical) & (ly < discontinuity**2 * typical)
    if not ok.any():  # e.g. a patch of one repeated point (typical 0): no step to measure, no normal
        return None
    row_step = np.array([np.median(d[ok][::4]) for d in dx], dtype=np.float64) / (2 * r)
    nx = dx[1] * dy[2] - dx[2] * dy[1]
    ny = dx[2] * dy[0] - dx[0] * dy[2]
    nz = dx[0] * dy[1] - dx[1] * dy[0]
    norm = np.sqrt(nx * nx + ny * ny + nz * nz)
    ok &= norm > 0
    if viewpoint is not None:
        v = np.asarray(viewpoint, dtype=np.float32)
        facing = nx * (v[0] - planes[0][core]) + ny * (v[1] - planes[1][core]) + nz * (v[2] - planes[2][core])
    else:
        facing = nx * np.float32(up[0]) + ny * np.float32(up[1]) + nz * np.float32(up[2])
    scale = np.where(facing < 0, np.float32(-1.0), np.float32(1.0)) / np.where(ok, norm, np.float32(1.0))
    return NormalPlanes(core, ok, (nx * scale, ny * scale, nz * scale), tuple(p[core] for p in planes),
                        row_step)
