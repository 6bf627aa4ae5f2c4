"""Object candidates above the table: organized connected components (after Trevor et al. 2013).

1. **Candidates**: measured pixels more than ``min_height`` above the table
   plane, searched within the rectangle around the candidates of every 4th
   pixel widened by 8 pixels (a part farther than that from every coarse
   candidate -- a spike under 4 pixels wide sticking out -- is not seen).
2. **Components**: 4-neighbours on the image grid are joined when both are
   candidates, their 3-D distance is below ``join_distance`` and their RGB
   distance (Euclidean, 0..255 per channel) below ``color_distance``.  The
   grid-edge graph (over the crop around the candidates) is drawn on a doubled
   grid and labelled by ``scipy.ndimage.label`` (no loop over pixels).  Components with
   fewer than ``min_component`` points are dropped as speckle.
3. **Intruders** (a hand or an arm in view): a component is never an object if
   it reaches within ``border`` pixels of the image border (an arm enters the
   view from outside; an object cut by the border cannot be measured either)
   or if its *lowest* point is more than ``max_object_height`` above the table
   (nothing resting on the table has its lowest visible point that high).
4. **Merging**: two non-intruder components are one object when they *touch*
   -- at least ``min_touch`` neighbouring pixel pairs across their boundary are
   within ``join_distance`` in 3-D, so only colour separated them -- or have
   *like mean colours* (within ``color_distance``: pieces of one surface that
   dropped pixels or an edge-on view split), *and their footprints overlap*: at
   least ``min_overlap`` of one's points, projected on the table, lie inside
   the other's projected convex hull.  A lid on its box, beans in a bowl, a
   label on a can, the walls of an open box come out as one object; two objects
   merely standing side by side, or an object and a hand beside it, do not.
   *Contents* join their container whatever their colour: a smaller component
   with at least ``min_contained`` of its footprint inside a bigger one's and
   no point higher than the bigger one's top (beans on a bowl's bottom, which
   itself is too close to the table to be a candidate).

Known limits: a hand of another colour than its sleeve, touching the object
from above and inside its footprint, can be merged with it (keep hands out
of the view at goal keyframes).  A part whose visible surface does not touch
the rest -- a small block standing on a big one, seen straight from above with
its vertical sides hidden -- stays a separate object.  Walls thinner than
about three pixels (a bowl at 320 x 240) can fall apart into several objects.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy import ndimage
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components
from scipy.spatial import ConvexHull, QhullError

from keylfd.perception.table import TablePlane


#: Step of the coarse grid that locates the candidates (pixels).
_COARSE = 4
#: Like-coloured pairs are looked for among at most this many components (in label order).
_MAX_COLOUR_PAIRS = 24
#: Contents are looked for inside at most this many of the largest components.
_MAX_HOSTS = 4


@dataclass(frozen=True)
class SegmentParams:
    """Thresholds of the segmentation (metres, 0..255 colour units, pixels); see the module docstring."""

    min_height: float = 0.01
    join_distance: float = 0.015
    color_distance: float = 45.0
    min_component: int = 30
    min_touch: int = 5
    min_overlap: float = 0.5
    min_contained: float = 0.9
    max_object_height: float = 0.4
    border: int = 4


@dataclass(frozen=True, eq=False)
class Segmentation:
    """Result of :func:`segment_objects`.

    Attributes
    ----------
    objects : tuple of arrays, each shape (n_i,)
        Flat (row-major) grid indices of each candidate object, largest first.
    intruders : tuple of arrays
        Flat grid indices of each rejected component (hand, arm, cut-off object).
    n_candidates : int
        Number of pixels above the table.
    """

    objects: tuple[np.ndarray, ...]
    intruders: tuple[np.ndarray, ...]
    n_candidates: int


def segment_objects(
    xyz: np.ndarray,
    rgb: np.ndarray,
    table: TablePlane,
    params: SegmentParams = SegmentParams(),
    ignore: np.ndarray | None = None,
) -> Segmentation:
    """Segment the objects standing on ``table`` in an organized cloud.

    Parameters
    ----------
    xyz : array, shape (H, W, 3)
        Organized points, NaN where missing.
    rgb : array, shape (H, W, 3), uint8
    table : TablePlane
    params : SegmentParams
    ignore : array, shape (H, W), bool, optional
        Pixels that are never candidates, e.g. the robot's own pixels from a
        simulator's segmentation image or a robot self-filter.
    """
    big_h, big_w = xyz.shape[:2]
    # Where to look: the rectangle around candidates on a coarse sub-grid, widened by two grid steps.
    s = _COARSE
    with np.errstate(invalid="ignore"):
        coarse = table.height(xyz[::s, ::s]) > params.min_height
    if ignore is not None:
        coarse &= ~ignore[::s, ::s]
    rows, cols = np.flatnonzero(coarse.any(axis=1)), np.flatnonzero(coarse.any(axis=0))
    if len(rows) == 0:
        return Segmentation((), (), 0)
    r0, r1 = max(rows[0] * s - 2 * s, 0), min(rows[-1] * s + 2 * s + 1, big_h)
    c0, c1 = max(cols[0] * s - 2 * s, 0), min(cols[-1] * s + 2 * s + 1, big_w)
    crop_h = table.height(xyz[r0:r1, c0:c1])
    with np.errstate(invalid="ignore"):
        cand = crop_h > params.min_height
    if ignore is not None:
        cand &= ~ignore[r0:r1, c0:c1]
    # Contiguous float32 coordinate and colour planes of the crop: every edge test is a plane operation.
    pts = [xyz[r0:r1, c0:c1, k].astype(np.float32) for k in range(3)]
    col = [rgb[r0:r1, c0:c1, k].astype(np.float32) for k in range(3)]
    jd2, cd2 = np.float32(params.join_distance**2), np.float32(params.color_distance**2)
    h, w = cand.shape
    # The grid-edge graph drawn on a doubled grid: pixel (i, j) at (2i, 2j), the edge to its right
    # neighbour at (2i, 2j + 1), to the one below at (2i + 1, 2j).  Its 4-connected components
    # (ndimage.label) are exactly the connected components of the graph.
    graph = np.zeros((2 * h - 1, 2 * w - 1), dtype=bool)
    graph[::2, ::2] = cand
    touches = []
    for lo, hi, edge in (((slice(None), slice(None, -1)), (slice(None), slice(1, None)), graph[::2, 1::2]),
                         ((slice(None, -1), slice(None)), (slice(1, None), slice(None)), graph[1::2, ::2])):
        with np.errstate(invalid="ignore"):
            near = cand[lo] & cand[hi] & (sum((p[hi] - p[lo]) ** 2 for p in pts) < jd2)
        same = sum((q[hi] - q[lo]) ** 2 for q in col) < cd2
        edge[...] = near & same
        touches.append((lo, hi, near & ~same))
    # Bridges over one missing pixel (sensors drop pixels at edges; thin walls would fall apart):
    # the missing pixel's cell and both its edges join the two ends.
    valid = ~np.isnan(pts[0])
    for axis in (1, 0):
        lo, mid, hi = ((slice(None), slice(a, b)) if axis == 1 else (slice(a, b), slice(None))
                       for a, b in ((None, -2), (1, -1), (2, None)))
        gi, gj = np.nonzero(cand[lo] & cand[hi] & ~valid[mid])
        hi_i, hi_j = (gi + 2, gj) if axis == 0 else (gi, gj + 2)
        ok = (sum((p[gi, gj] - p[hi_i, hi_j]) ** 2 for p in pts) < 4 * jd2) & (
            sum((q[gi, gj] - q[hi_i, hi_j]) ** 2 for q in col) < cd2)
        gi, gj = gi[ok], gj[ok]
        for step in (1, 2, 3):  # edge, middle pixel, edge
            graph[2 * gi + (step if axis == 0 else 0), 2 * gj + (step if axis == 1 else 0)] = True
    doubled, _ = ndimage.label(graph)
    label = np.where(cand, doubled[::2, ::2] - 1, -1)  # -1 off the candidates (and on bridged gaps)
    n_comp = int(label.max()) + 1
    counts = np.bincount(label[cand], minlength=n_comp)
    big_ids = np.flatnonzero(counts >= params.min_component)
    members = {}  # flat grid indices (row-major) of each big component
    b = params.border
    intruder = np.zeros(n_comp, dtype=bool)
    for k in big_ids:
        sel = label == k
        ii, jj = np.nonzero(sel)
        ii, jj = ii + r0, jj + c0
        members[int(k)] = ii * big_w + jj  # row-major, hence sorted
        on_border = ii[0] < b or ii[-1] >= big_h - b or jj.min() < b or jj.max() >= big_w - b
        intruder[k] = on_border or crop_h[sel].min() > params.max_object_height
    kept = np.zeros(n_comp, dtype=bool)
    kept[big_ids] = True
    kept &= ~intruder
    la = np.concatenate([label[lo][t] for lo, _, t in touches])
    lb = np.concatenate([label[hi][t] for _, hi, t in touches])
    groups = _merge(la, lb, kept, members, xyz.reshape(-1, 3), rgb.reshape(-1, 3), table, params)
    objects = sorted((members[g[0]] if len(g) == 1 else np.sort(np.concatenate([members[k] for k in g]))
                      for g in groups), key=len, reverse=True)
    intr = tuple(members[int(k)] for k in big_ids if intruder[k])
    return Segmentation(tuple(objects), intr, int(cand.sum()))


def _merge(
    la: np.ndarray,
    lb: np.ndarray,
    kept: np.ndarray,
    members: dict[int, np.ndarray],
    points: np.ndarray,
    colors: np.ndarray,
    table: TablePlane,
    params: SegmentParams,
) -> list[list[int]]:
    """Groups of kept components joined by (touching or like-coloured) and overlapping footprints."""
    n_comp = len(kept)
    ok = (la != lb) & kept[la] & kept[lb]
    lo, hi = np.minimum(la[ok], lb[ok]), np.maximum(la[ok], lb[ok])
    keys, n_pairs = np.unique(lo * n_comp + hi, return_counts=True)
    keys = keys[n_pairs >= params.min_touch]
    ids = np.flatnonzero(kept)[:_MAX_COLOUR_PAIRS]
    if len(ids) >= 2:  # like-coloured pieces need not touch (thin walls, faces seen edge-on)
        mean = np.array([colors[members[int(k)]].mean(axis=0) for k in ids])
        near_colour = np.linalg.norm(mean[:, None] - mean[None], axis=2) < params.color_distance
        ia, ib = np.nonzero(np.triu(near_colour, 1))
        keys = np.union1d(keys, ids[ia] * n_comp + ids[ib])
    hulls: dict[int, np.ndarray | None] = {}
    merge_a, merge_b = [], []
    for key in keys:
        a, b = divmod(int(key), n_comp)
        xa, xb = table.to_plane(points[members[a]]), table.to_plane(points[members[b]])
        overlap = max(_inside(xb, _hull(hulls, a, xa)), _inside(xa, _hull(hulls, b, xb)))
        if overlap >= params.min_overlap:
            merge_a.append(a)
            merge_b.append(b)
    for host, k in _contents(kept, members, points, table, params, hulls):
        merge_a.append(host)
        merge_b.append(k)
    ids = np.flatnonzero(kept)
    graph = coo_matrix((np.ones(len(merge_a)), (merge_a, merge_b)), shape=(n_comp, n_comp))
    _, group = connected_components(graph, directed=False)
    out: dict[int, list[int]] = {}
    for k in ids:
        out.setdefault(int(group[k]), []).append(int(k))
    return list(out.values())


def _contents(kept: np.ndarray, members: dict[int, np.ndarray], points: np.ndarray, table: TablePlane,
              params: SegmentParams, hulls: dict[int, np.ndarray | None]) -> list[tuple[int, int]]:
    """(host, content) pairs: a smaller component within a bigger one's footprint, no higher than its top.

    Beans on a bowl's bottom, a block in a box: separated from the walls by colour and by the
    bottom being too close to the table to be a candidate, they are still part of what the
    object looks like.  Anything above the host's top (a held cup, a hand) is not.
    """
    ids = sorted((int(k) for k in np.flatnonzero(kept)), key=lambda k: -len(members[k]))
    if len(ids) < 2:
        return []
    top = {k: float(np.nanmax(table.height(points[members[k]]))) for k in ids}
    pairs = []
    for host in ids[:_MAX_HOSTS]:
        equations = _hull(hulls, host, table.to_plane(points[members[host]]))
        for k in ids:
            if len(members[k]) < len(members[host]) and top[k] <= top[host] + params.join_distance and \
                    _inside(table.to_plane(points[members[k]]), equations) >= params.min_contained:
                pairs.append((host, k))
    return pairs


def _hull(cache: dict[int, np.ndarray | None], k: int, xy: np.ndarray) -> np.ndarray | None:
    """Facet equations of the convex hull of (a subsample of at most 4000 of) a component's footprint."""
    if k not in cache:
        step = max(1, len(xy) // 4000)
        try:
            cache[k] = ConvexHull(xy[::step]).equations
        except (QhullError, ValueError):
            cache[k] = None
    return cache[k]


def _inside(xy: np.ndarray, equations: np.ndarray | None, slack: float = 0.005) -> float:
    """Fraction of 2-D points within ``slack`` (m) of the inside of a hull."""
    if equations is None or len(xy) == 0:
        return 0.0
    return float(np.mean(np.all(xy @ equations[:, :2].T + equations[:, 2] <= slack, axis=1)))
