"""keylfd.hmm._kmeans against scikit-learn's KMeans(init=..., n_init=1): the same numbers, bit for bit.

The HMM's initialisation used scikit-learn; the study's results stay the same bytes only if the numpy
run gives exactly its numbers, including with empty clusters, duplicate frames and many frames.
"""

from __future__ import annotations

import warnings

import numpy as np
import pytest
from threadpoolctl import threadpool_limits

from keylfd.hmm._kmeans import lloyd

sklearn_cluster = pytest.importorskip("sklearn.cluster")


def _sklearn(Z: np.ndarray, init: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    with warnings.catch_warnings(), threadpool_limits(1):  # one thread, as the HMM's fits run it
        warnings.simplefilter("ignore")
        km = sklearn_cluster.KMeans(n_clusters=len(init), init=init, n_init=1).fit(Z)
    return km.labels_, km.cluster_centers_


def _cases():
    rng = np.random.default_rng(7)
    for case in range(60):
        n = int(rng.integers(3, 400))
        D = int(rng.choice([1, 3, 7, 43]))
        k = int(rng.integers(1, min(n, 9) + 1))
        groups = rng.normal(size=(k, D)) * rng.uniform(0.1, 5.0)
        Z = groups[rng.integers(0, k, size=n)] + rng.normal(size=(n, D)) * rng.uniform(0.01, 1.0)
        if case % 5 == 0:  # duplicate frames, as a demonstration that holds still
            Z[: n // 2] = Z[0]
        if case % 7 == 0:  # a constant feature
            Z[:, 0] = 1.5
        Z = (Z - Z.mean(axis=0)) / np.where(Z.std(axis=0) > 0, Z.std(axis=0), 1.0)
        # centroids drawn in the bounding box, as the HMM does: often clusters start empty
        init = rng.uniform(Z.min(axis=0), Z.max(axis=0), size=(k, D))
        yield Z, init


@pytest.mark.parametrize("Z, init", list(_cases()))
def test_lloyd_equals_sklearn_bit_for_bit(Z, init):
    labels, centers = lloyd(Z, init)
    ref_labels, ref_centers = _sklearn(Z, init)
    np.testing.assert_array_equal(labels, ref_labels)
    assert labels.dtype == ref_labels.dtype
    assert centers.tobytes() == ref_centers.tobytes()


def test_lloyd_leaves_its_inputs_alone():
    rng = np.random.default_rng(1)
    Z, init = rng.normal(size=(20, 3)), rng.normal(size=(4, 3))
    z0, i0 = Z.copy(), init.copy()
    lloyd(Z, init)
    assert Z.tobytes() == z0.tobytes() and init.tobytes() == i0.tobytes()


def test_all_frames_equal_keeps_one_cluster_and_copies_it():
    Z = np.ones((6, 2))
    labels, centers = lloyd(Z, np.array([[1.0, 1.0], [5.0, 5.0]]))
    assert set(labels) == {0}
    np.testing.assert_array_equal(centers, np.ones((2, 2)))
