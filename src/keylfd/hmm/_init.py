"""Initialisation of Baum–Welch: one k-means run from centroids drawn uniformly in the data's bounding box."""

from __future__ import annotations

from contextlib import AbstractContextManager

import numpy as np
from threadpoolctl import ThreadpoolController

from keylfd.hmm._em import Batch, Params
from keylfd.hmm._kmeans import lloyd_memo

_controller: ThreadpoolController | None = None


def single_thread() -> AbstractContextManager:
    """Context limiting BLAS/OpenMP to one thread.

    Keyframe data are tens of frames: thread start-up and, on a loaded machine,
    spinning OpenMP barriers cost 10-20x the work itself (k-means went from
    0.7 ms to 13 ms per call on two busy cores).
    """
    global _controller
    if _controller is None:
        _controller = ThreadpoolController()
    return _controller.limit(limits=1)


def kmeans_init(batch: Batch, n_states: int, rng: np.random.Generator, psi: float, pseudocount: float,
                full: bool) -> Params:
    """Initial parameters from one k-means run whose centroids start uniformly in the data's bounding box.

    π, T and ζ are the counts of cluster labels at first frames, between
    consecutive frames and at last frames, plus the pseudo-count; each state's
    Gaussian is its cluster's mean and (MAP-regularised) scatter.  With fewer
    frames than states, the surplus states copy clusters cyclically; an empty
    cluster gets the average covariance of the others.
    """
    Z = batch.Z
    n, D = Z.shape
    k = min(n_states, n)
    init = rng.uniform(Z.min(axis=0), Z.max(axis=0), size=(k, D))
    # scikit-learn's KMeans(init=init, n_init=1) in numpy (same numbers, :mod:`keylfd.hmm._kmeans`);
    # fewer distinct frames than clusters is handled below (empty clusters).
    km_labels, km_centers = lloyd_memo(Z, init)
    labels = km_labels % n_states
    centers = km_centers[np.arange(n_states) % k]
    onehot = np.zeros((n, n_states))
    onehot[np.arange(n), labels] = 1.0
    counts = onehot.sum(axis=0)
    safe = np.maximum(counts, 1.0)
    diff = (Z[None, :, :] - centers[:, None, :]) * onehot.T[:, :, None]
    if full:
        covars = np.matmul(diff.transpose(0, 2, 1), diff)
        idx = np.arange(D)
        covars[:, idx, idx] += psi
        covars /= safe[:, None, None]
    else:
        covars = ((diff * diff).sum(axis=1) + psi) / safe[:, None]
    empty = counts == 0
    if empty.any():
        covars[empty] = covars[~empty].mean(axis=0)
    pi = onehot[batch.first].sum(axis=0) + pseudocount
    zeta = onehot[batch.last].sum(axis=0) + pseudocount
    inner = np.flatnonzero(batch.pos[:-1] + 1 == batch.pos[1:])
    T = np.full((n_states, n_states), pseudocount)
    np.add.at(T, (labels[inner], labels[inner + 1]), 1.0)
    return Params(pi / pi.sum(), T / T.sum(axis=1, keepdims=True), zeta / zeta.sum(), centers, covars)
