"""One run of Lloyd's k-means from given centroids, operation for operation as scikit-learn's.

Baum-Welch starts from one k-means run (:mod:`keylfd.hmm._init`).  It used to be
``sklearn.cluster.KMeans(n_clusters=k, init=centroids, n_init=1).fit(Z)`` (scikit-learn 1.3-1.9,
``algorithm="lloyd"``, one thread).  For keyframe data (tens of frames) that call spent most of
its time validating arguments and limiting thread pools, and importing scikit-learn cost a
``keylfd learn`` more than the learning.  This module repeats the same arithmetic in numpy, in
the same order, so that the centroids and labels are the same numbers:

- the data and the initial centroids are centred on the data's mean, the tolerance is
  ``mean(var(Z, axis=0)) * 1e-4`` of the uncentred data;
- each iteration assigns every frame to the centroid minimising ``||c||^2 - 2 x.c`` (the first
  on ties), sums each cluster's frames in frame order, relocates empty clusters to the frames
  farthest from their centroid, multiplies the sums by ``1 / count``, and stops when no label
  changes (or the squared centroid shift is within the tolerance, then relabels once);
- the centroids are moved back by the mean.

``tests/test_hmm_kmeans.py`` checks labels and centroids against scikit-learn's bit for bit
on random and degenerate data.
"""

from __future__ import annotations

import hashlib

import numpy as np

from keylfd.hmm._memo import Memo

#: scikit-learn's defaults for KMeans: iterations and relative tolerance.
MAX_ITER = 300
TOL = 1e-4


def _labels(X: np.ndarray, centers: np.ndarray) -> np.ndarray:
    """Index of the nearest centroid per frame, by ``||c||^2 - 2 x.c`` (scikit-learn's gemm form)."""
    norms = np.einsum("ij,ij->i", centers, centers)
    distances = norms[None, :] + -2.0 * (X @ centers.T)
    return np.argmin(distances, axis=1).astype(np.int32)  # argmin takes the first of equal minima


def _shift(old: np.ndarray, new: np.ndarray) -> np.ndarray:
    """Euclidean distance per centroid, summed as scikit-learn's unrolled loop (blocks of 4)."""
    d = new - old
    sq = d * d
    n4 = (sq.shape[1] // 4) * 4
    out = np.zeros(len(sq))
    for i in range(0, n4, 4):
        out += ((sq[:, i] + sq[:, i + 1]) + sq[:, i + 2]) + sq[:, i + 3]
    for i in range(n4, sq.shape[1]):
        out += sq[:, i]
    return np.sqrt(out)


def _update(X: np.ndarray, centers: np.ndarray, labels: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """New centroids from ``labels`` (sums in frame order, empty clusters relocated) and their shifts."""
    k, D = centers.shape
    sums = np.zeros((k, D))
    np.add.at(sums, labels, X)  # unbuffered, in frame order: the same sums as a sequential loop
    weight = np.bincount(labels, minlength=k).astype(np.float64)
    empty = np.flatnonzero(weight == 0).astype(np.int32)
    if len(empty):
        distances = ((X - centers[labels]) ** 2).sum(axis=1)
        far = np.argpartition(distances, -len(empty))[:-len(empty) - 1:-1].astype(np.int32)
        if np.max(distances) != 0:
            for new_id, far_idx in zip(empty, far):
                old_id = labels[far_idx]
                sums[old_id] -= X[far_idx]
                sums[new_id] = X[far_idx]
                weight[new_id] = 1.0
                weight[old_id] -= 1.0
    biggest = int(np.argmax(weight))
    for j in range(k):  # in order: an empty cluster copies the heaviest as it stands at that point
        if weight[j] > 0:
            sums[j] *= 1.0 / weight[j]
        else:
            sums[j] = sums[biggest]
    return sums, _shift(centers, sums)


def lloyd(Z: np.ndarray, init: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(labels, centroids) of k-means on frames ``Z`` (n, D) from centroids ``init`` (k, D), k <= n."""
    X = np.array(Z, dtype=np.float64, order="C")
    tol = float(np.mean(np.var(X, axis=0)) * TOL)
    mean = X.mean(axis=0)
    X -= mean
    centers = np.array(init, dtype=np.float64, order="C")
    centers -= mean
    labels_old = np.full(len(X), -1, dtype=np.int32)
    strict = False
    for _ in range(MAX_ITER):
        labels = _labels(X, centers)
        centers, shift = _update(X, centers, labels)
        if np.array_equal(labels, labels_old):
            strict = True
            break
        if (shift ** 2).sum() <= tol:
            break
        labels_old = labels
    if not strict:
        labels = _labels(X, centers)
    centers += mean
    return labels, centers


#: k-means runs of this process by the bytes of their frames and initial centroids.
_MEMO = Memo(512)


def lloyd_memo(Z: np.ndarray, init: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """:func:`lloyd`, remembered: a ridge search repeats the same k-means for every ridge of its grid."""
    z = np.ascontiguousarray(Z, dtype=np.float64)
    c = np.ascontiguousarray(init, dtype=np.float64)
    h = hashlib.sha256(repr((z.shape, c.shape)).encode())
    h.update(z.tobytes())
    h.update(c.tobytes())
    key = h.hexdigest()
    found = _MEMO.get(key)
    if found is None:
        found = lloyd(z, c)
        for a in found:
            a.flags.writeable = False  # shared by every hit
        _MEMO.put(key, found)
    return found
