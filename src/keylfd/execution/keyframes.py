"""Plan keyframes that were demonstrated: each state's medoid keyframe, or its two clusters.

Alg. 1 (Sec. 4.6) executes the emission *means* along a state path.  A state whose
demonstrated keyframes are of two kinds -- the cup tipped half-way and fully,
or upright and tipped -- has a mean that is neither: measured on the pour
demonstrations (``benchmarks/tilt_analysis.py``), one teacher's tilt state
averages 54-100 degree keyframes to 68 degrees, another's 1-123 degree keyframes
to 59, and the beans stay in the cup.  The keyframe rules here go through
keyframes a teacher actually showed instead:

``"means"``
    The emission means (Alg. 1's line 13).
``"medoids"``
    Each state's medoid: the demonstrated keyframe assigned to it (by the
    demonstrations' Viterbi paths) with the smallest summed pose distance to
    the state's other keyframes.
``"clusters"``
    As ``"medoids"``, except that a state whose keyframes' orientations form two
    clusters (2-medoids on the rotation angle between keyframes, mean silhouette at
    least :data:`SPLIT_SILHOUETTE`, each cluster at least :data:`MIN_CLUSTER`
    keyframes, the two medoids at least :data:`SPLIT_ANGLE_DEG` apart: more than a
    hand's noise) becomes the clusters' medoids in the order
    the demonstrations went through them within one visit of the state (the most
    frequent such order; upright -> tipped -> upright is one).  When no
    demonstration shows both clusters in one visit they are alternatives, and the
    larger cluster's medoid is taken.
``"split_means"``
    The emission means, except a state whose keyframes form two clusters (the test of
    ``"clusters"``), which is gone through as there.  A mean stands for keyframes of
    one kind and smooths a teacher's noise; where it averages two kinds it is no pose
    a teacher showed.  Measured on the seed-1 study's close_box demonstrations
    (``benchmarks/planners.py``, 40 scenes), where no state splits: the medoids of
    ``"clusters"`` pushed the box where the means did not (8 against 17 successes).

Orientation only decides a split: the teachers' position noise (1-2 cm) weighs as much as a 45
degree difference in pose distance (measured: pose-distance silhouettes of 0.54 for a state of
55 and 100 degree keyframes, of 0.56 for one of upright keyframes with position noise only; on
rotation angles 0.81 and 0.63, the latter's medoids 7 degrees apart).

Pose distance (medoids): position distance (m) plus :data:`keylfd.execution.action.ROTATION_WEIGHT` times the
rotation angle (rad).  A state no demonstrated keyframe is assigned to, or a
skill learned without its keyframes in ``info`` (saved before they were kept),
falls back to the mean.
"""

from __future__ import annotations

from collections import Counter
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

from keylfd.errors import DataError, InvalidChoiceError
from keylfd.execution import poses
from keylfd.execution.action import ROTATION_WEIGHT

__all__ = ["KEYFRAME_RULES", "MIN_CLUSTER", "SPLIT_ANGLE_DEG", "SPLIT_SILHOUETTE", "path_keyframe_visits",
           "path_keyframes", "pose_distances", "rotation_distances", "state_keyframes", "two_medoids"]

#: Where a plan's keyframes come from (see the module docstring).
KEYFRAME_RULES: tuple[str, ...] = ("means", "medoids", "clusters", "split_means")
#: Mean silhouette from which a state's two clusters count as two keyframes ("reasonable structure",
#: Rousseeuw 1987); the angle gate :data:`SPLIT_ANGLE_DEG` keeps noise from splitting (upright states
#: with a few degrees of noise reach 0.7).
SPLIT_SILHOUETTE = 0.5
#: Fewest keyframes of each cluster of a split state.
MIN_CLUSTER = 2
#: Smallest angle (degrees) between the two clusters' medoid orientations of a split state.
SPLIT_ANGLE_DEG = 20.0


def rotation_distances(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Rotation angles (rad) between every pose of ``a`` (n, 7) and of ``b`` (m, 7): shape (n, m)."""
    a, b = poses.check_pose(np.atleast_2d(a), "a"), poses.check_pose(np.atleast_2d(b), "b")
    return 2.0 * np.arccos(np.clip(np.abs(a[:, 3:] @ b[:, 3:].T), 0.0, 1.0))


def pose_distances(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Pose distances between every pose of ``a`` (n, 7) and of ``b`` (m, 7): shape (n, m).

    Position distance (m) plus ``ROTATION_WEIGHT`` times the rotation angle (rad); q and -q are
    one rotation.
    """
    a, b = poses.check_pose(np.atleast_2d(a), "a"), poses.check_pose(np.atleast_2d(b), "b")
    dpos = np.linalg.norm(a[:, None, :3] - b[None, :, :3], axis=-1)
    return dpos + ROTATION_WEIGHT * rotation_distances(a, b)


def two_medoids(d: np.ndarray) -> tuple[np.ndarray, tuple[int, int], float]:
    """The best split of n >= 2 items with distance matrix ``d`` (n, n) into two clusters around two of them.

    Exhaustive over the pairs of medoids (the summed distance to the nearer medoid is smallest).
    Returns the labels (n,) in {0, 1}, the medoid indices (cluster 0's, cluster 1's) and the mean
    silhouette of the split (Rousseeuw 1987; a singleton's silhouette is 0).
    """
    d = np.asarray(d, dtype=np.float64)
    n = len(d)
    if n < 2:
        raise DataError(f"two_medoids: needs at least 2 poses, got {n}")
    best, pair = np.inf, (0, 1)
    for i in range(n):
        for j in range(i + 1, n):
            cost = float(np.minimum(d[i], d[j]).sum())
            if cost < best - 1e-12:
                best, pair = cost, (i, j)
    labels = (d[pair[1]] < d[pair[0]]).astype(int)
    labels[list(pair)] = [0, 1]
    sil = np.zeros(n)
    for k in range(n):
        own = labels == labels[k]
        if own.sum() > 1:
            a = d[k, own].sum() / (own.sum() - 1)
            b = d[k, ~own].mean()
            sil[k] = (b - a) / max(a, b) if max(a, b) > 0 else 0.0
    return labels, pair, float(sil.mean())


def _medoid(points: np.ndarray) -> int:
    return int(np.argmin(pose_distances(points, points).sum(axis=1)))


def _members(info: Mapping[str, Any], n_states: int) -> list[list[tuple[int, int]]] | None:
    """Per state, the (demonstration, keyframe) indices its demonstrated keyframes have; None without them."""
    keyframes, paths = info.get("action_keyframes"), info.get("action_paths")
    if not keyframes or not paths or len(keyframes) != len(paths):
        return None
    out: list[list[tuple[int, int]]] = [[] for _ in range(n_states)]
    for d, (seq, path) in enumerate(zip(keyframes, paths)):
        if len(seq) != len(path):
            raise DataError(f"info: demonstration {d} has {len(seq)} keyframes and a path of {len(path)}")
        for k, s in enumerate(path):
            if 0 <= int(s) < n_states:
                out[int(s)].append((d, k))
    return out


def _visit_order(members: list[tuple[int, int]], labels: np.ndarray, path_of: Sequence[Sequence[int]],
                 state: int) -> tuple[int, ...]:
    """The clusters in the order the demonstrations went through them within one visit of ``state``."""
    label = {m: int(c) for m, c in zip(members, labels)}
    orders: Counter[tuple[int, ...]] = Counter()
    for d, path in enumerate(path_of):
        k = 0
        while k < len(path):
            if int(path[k]) != state:
                k += 1
                continue
            run: list[int] = []
            while k < len(path) and int(path[k]) == state:
                if not run or run[-1] != label[(d, k)]:
                    run.append(label[(d, k)])
                k += 1
            if len(set(run)) == 2:
                orders[tuple(run)] += 1
    if not orders:
        sizes = np.bincount(labels, minlength=2)
        return (int(np.argmax(sizes)),)
    # Most frequent, then the shortest, then the first cluster first (deterministic).
    return min(orders, key=lambda o: (-orders[o], len(o), o))


def state_keyframes(model: Any, info: Mapping[str, Any], rule: str = "medoids") -> list[np.ndarray]:
    """Per state of ``model``, the keyframes (k_s, 7), object frame, that ``rule`` plans for one visit.

    ``rule`` is one of :data:`KEYFRAME_RULES`; ``info`` holds the demonstrations' keyframes
    (``action_keyframes``, as prepared for the model) and Viterbi paths (``action_paths``).
    """
    if rule not in KEYFRAME_RULES:
        raise InvalidChoiceError("keyframe rule", rule, KEYFRAME_RULES)
    means = np.asarray(model.means_, dtype=np.float64)
    out = [means[s][None, :] for s in range(len(means))]
    members = None if rule == "means" else _members(info, len(means))
    if members is None:
        return out
    keyframes = [np.asarray(seq, dtype=np.float64).reshape(-1, 7) for seq in info["action_keyframes"]]
    for s, mem in enumerate(members):
        if not mem:
            continue
        points = np.stack([keyframes[d][k] for d, k in mem])
        if rule != "split_means":
            out[s] = points[[_medoid(points)]]
        if rule == "medoids" or len(points) < 2 * MIN_CLUSTER:
            continue
        angles = rotation_distances(points, points)
        labels, pair, silhouette = two_medoids(angles)
        if (silhouette < SPLIT_SILHOUETTE or np.bincount(labels, minlength=2).min() < MIN_CLUSTER
                or np.degrees(angles[pair]) < SPLIT_ANGLE_DEG):
            continue
        medoids = [points[labels == c][_medoid(points[labels == c])] for c in (0, 1)]
        out[s] = np.stack([medoids[c] for c in _visit_order(mem, labels, info["action_paths"], s)])
    return out


def path_keyframes(model: Any, info: Mapping[str, Any], states: Sequence[int],
                   rule: str = "medoids") -> np.ndarray:
    """The plan's keyframes along ``states`` under ``rule``: shape (K, 7), object frame, K >= len(states).

    Consecutive repeats of one pose (a split state's last cluster followed by the same cluster) are
    merged.
    """
    return path_keyframe_visits(model, info, states, rule)[0]


def path_keyframe_visits(model: Any, info: Mapping[str, Any], states: Sequence[int],
                         rule: str = "medoids") -> tuple[np.ndarray, np.ndarray]:
    """:func:`path_keyframes` and, for each of its K keyframes, the position in ``states`` it plans (K,)."""
    per_state = state_keyframes(model, info, rule)
    if not states or min(states) < 0 or max(states) >= len(per_state):
        raise DataError(f"path_keyframes: path {list(states)} has states outside 0..{len(per_state) - 1}")
    rows: list[np.ndarray] = []
    visits: list[int] = []
    for i, s in enumerate(states):
        for kf in per_state[int(s)]:
            if not rows or not np.array_equal(rows[-1], kf):
                rows.append(kf)
                visits.append(i)
    return np.stack(rows), np.asarray(visits, dtype=np.intp)
