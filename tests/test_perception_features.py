"""The 43 features: analytic box features, PCL pair angles by brute force, histograms, grid normals."""

from __future__ import annotations

import numpy as np
import pytest
from raycast import Box, cloud_of, solid_box

from keylfd.perception import FEATURE_NAMES, darboux_angles, grid_normals, perceive, surface_histogram
from keylfd.perception.features import HISTOGRAM_START
from keylfd.perception.normals import normal_planes

BOX_FEATURES = [0, 1, 2, 8, 9, 10, 11, 12, 13, 14, 15]  # all but n_points, centroid and yaw


def test_feature_names():
    assert len(FEATURE_NAMES) == 43 == len(set(FEATURE_NAMES))
    assert FEATURE_NAMES[:4] == ("mean_r", "mean_g", "mean_b", "n_points")
    assert FEATURE_NAMES[7] == "yaw" and FEATURE_NAMES[HISTOGRAM_START] == "alpha_bin0"


def test_box_features_are_the_analytic_values():
    p = perceive(cloud_of(solid_box(0.55, 0.0, (0.3, 0.2, 0.1), 0.2, color=(10, 100, 250)), color_noise=0))
    f = dict(zip(FEATURE_NAMES, p.features))
    lx, ly, lz = p.box_size
    assert (f["mean_r"], f["mean_g"], f["mean_b"]) == (10, 100, 250)
    assert f["n_points"] == p.n_points == len(p.indices) == len(p.points)
    assert f["volume"] == pytest.approx(lx * ly * lz)
    assert f["surface_area"] == pytest.approx(2 * (lx * ly + lx * lz + ly * lz))
    assert f["aspect_ratio"] == pytest.approx(ly / lx)
    assert f["area_per_volume"] == pytest.approx(2 * (lx * ly + lx * lz + ly * lz) / (lx * ly * lz) / 100)
    assert f["volume_per_point"] == pytest.approx(lx * ly * lz * 1e6 / p.n_points)
    np.testing.assert_allclose([f["side_x"], f["side_y"], f["side_z"]], [0.3, 0.2, 0.1], atol=0.005)


def _pcl_pair_angles(c, nc, p, n):
    """Centroid-to-point angles, one point at a time as PCL's computePairFeatures does.

    u is the centroid's normal.
    """
    d = p - c
    d = d / np.linalg.norm(d)
    u = nc / np.linalg.norm(nc)
    v = np.cross(d, u)
    v = v / np.linalg.norm(v)
    w = np.cross(u, v)
    return np.dot(v, n), np.dot(u, d), np.arctan2(np.dot(w, n), np.dot(u, n))


def test_darboux_angles_match_a_per_point_reference():
    rng = np.random.default_rng(4)
    pts = rng.normal(size=(50, 3))
    nrm = rng.normal(size=(50, 3))
    nrm /= np.linalg.norm(nrm, axis=1, keepdims=True)
    got = darboux_angles(pts, nrm)
    c, nc = pts.mean(axis=0), nrm.mean(axis=0)
    ref = np.array([_pcl_pair_angles(c, nc, p, n) for p, n in zip(pts, nrm)])
    np.testing.assert_allclose(got, ref, atol=1e-12)


def test_histogram_blocks_sum_to_100_and_ignore_missing_normals():
    rng = np.random.default_rng(1)
    pts = rng.normal(size=(200, 3))
    nrm = rng.normal(size=(200, 3))
    nrm /= np.linalg.norm(nrm, axis=1, keepdims=True)
    nrm[:20] = np.nan
    h = surface_histogram(pts, nrm)
    np.testing.assert_allclose(h.reshape(3, 9).sum(axis=1), 100.0)
    # rows without a normal play no part
    np.testing.assert_array_equal(h, surface_histogram(pts[20:], nrm[20:]))
    assert not surface_histogram(pts, np.full((200, 3), np.nan)).any()


def test_a_flat_patch_puts_its_mass_in_the_middle_bins():
    p = perceive(cloud_of(solid_box(0.55, 0.0, (0.25, 0.2, 0.02), 0.3)))
    blocks = p.features[HISTOGRAM_START:].reshape(3, 9)
    # Normals all equal the mean normal: alpha = 0, phi = 0, theta = 0, i.e. the centre bin of each range.
    assert (blocks[:, 4] > 90).all(), blocks


def test_box_features_and_histogram_invariant_to_placement():
    """Turning a tilted box about the vertical keeps every feature but centroid and yaw.

    Moving a surface with slanted faces across the view changes how much of each face the overhead
    camera sees (parallax: ~25 histogram units per 3 cm here), so translation is checked on a flat top.
    """
    size = (0.2, 0.12, 0.12)

    def feats(x, y, yaw):
        return perceive(cloud_of([Box((x, y, 0.03), size, yaw, (200, 40, 40), roll=0.5)], seed=3)).features

    ref = feats(0.55, 0.0, 0.0)
    assert ref[HISTOGRAM_START:].reshape(3, 9).max() < 90  # a non-trivial surface, unlike a flat top
    for x, y, yaw in [(0.55, 0.0, 0.35), (0.55, 0.0, -1.1), (0.55, 0.0, 1.45), (0.55, 0.0, 2.5)]:
        f = feats(x, y, yaw)
        np.testing.assert_allclose(f[BOX_FEATURES], ref[BOX_FEATURES], rtol=0.06, atol=0.005)
        assert f[3] == pytest.approx(ref[3], rel=0.1)  # number of points
        l1 = np.abs(f[HISTOGRAM_START:] - ref[HISTOGRAM_START:]).reshape(3, 9).sum(axis=1)
        assert (l1 < 15).all(), l1  # of 200 possible per block
    # Moving a flat-topped box anywhere changes neither its box features nor its (flat) histogram.
    a = perceive(cloud_of(solid_box(0.5, -0.1, (0.2, 0.12, 0.08), 0.1))).features
    b = perceive(cloud_of(solid_box(0.68, 0.12, (0.2, 0.12, 0.08), -1.2))).features
    np.testing.assert_allclose(a[BOX_FEATURES], b[BOX_FEATURES], rtol=0.06, atol=0.005)
    assert np.abs(a[HISTOGRAM_START:] - b[HISTOGRAM_START:]).sum() < 10


def test_grid_normals_on_a_tilted_plane_and_guards():
    v, u = np.mgrid[0:40, 0:50].astype(float)
    xyz = np.stack([u * 0.003, v * 0.003, 1.0 + 0.5 * u * 0.003], axis=-1)  # plane z = 1 + 0.5 x
    true = np.array([-0.5, 0.0, 1.0]) / np.linalg.norm([-0.5, 0.0, 1.0])
    mask = np.ones((40, 50), dtype=bool)
    n = grid_normals(xyz, mask, viewpoint=np.array([0.0, 0.0, 5.0]), up=np.array([0.0, 0.0, 1.0]))
    ok = ~np.isnan(n[..., 0])
    assert ok[4:-4, 4:-4].all()  # all but the radius + window // 2 border
    np.testing.assert_allclose(n[ok], np.broadcast_to(true, n[ok].shape), atol=2e-5)
    # Facing away from a viewpoint below: the normals flip.
    down = grid_normals(xyz, mask, viewpoint=np.array([0.0, 0.0, -5.0]), up=np.array([0.0, 0.0, 1.0]))
    np.testing.assert_allclose(down[ok], -n[ok], atol=2e-5)
    # A missing pixel: its neighbours get no normal rather than a wrong one.
    holed = xyz.copy()
    holed[20, 25] = np.nan
    nh = grid_normals(holed, mask, None, np.array([0.0, 0.0, 1.0]))
    assert np.isnan(nh[20, 27]).all() and np.isnan(nh[22, 25]).all() and np.isnan(nh[20, 25]).all()
    good = ~np.isnan(nh[..., 0])
    np.testing.assert_allclose(nh[good], np.broadcast_to(true, nh[good].shape), atol=2e-5)
    # A depth step of 5 cm: pixels whose differences cross it get no normal.
    step = xyz.copy()
    step[:, 25:, 2] += 0.05
    ns = grid_normals(step, mask, None, np.array([0.0, 0.0, 1.0]))
    assert np.isnan(ns[:, 24:26]).all()
    fine = ~np.isnan(ns[..., 0])
    np.testing.assert_allclose(ns[fine], np.broadcast_to(true, ns[fine].shape), atol=2e-5)


@pytest.mark.filterwarnings("error::RuntimeWarning")
def test_a_patch_of_one_repeated_point_has_no_normals_and_no_nan():
    # Every smoothed difference is 0, so the discontinuity rule (relative to the median one) leaves no
    # pixel: no normals, rather than a row step that is the median of nothing.
    xyz = np.broadcast_to(np.array([0.5, 0.1, 0.8]), (30, 30, 3)).copy()
    mask = np.ones((30, 30), dtype=bool)
    assert normal_planes(xyz, mask, None, np.array([0.0, 0.0, 1.0])) is None
    assert np.isnan(grid_normals(xyz, mask, None, np.array([0.0, 0.0, 1.0]))).all()
