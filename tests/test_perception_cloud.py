"""PointCloud.from_rgbd against analytic pinhole geometry, and its input checks."""

from __future__ import annotations

import numpy as np
import pytest
from raycast import CAMERA_HEIGHT, camera, render

from keylfd.errors import DataError, KeylfdError
from keylfd.perception import PointCloud


def test_from_rgbd_back_projects_known_pixels():
    k, pose = camera(64, 48)
    depth = np.full((48, 64), 2.0)
    depth[10, 20] = 0.5
    rgb = np.zeros((48, 64, 3), dtype=np.uint8)
    cloud = PointCloud.from_rgbd(rgb, depth, k, pose)
    # Pixel (u=20, v=10) at depth 0.5: camera-frame point ((u-cx)/fx*z, (v-cy)/fy*z, z).
    cam = np.array([(20 - k[0, 2]) / k[0, 0] * 0.5, (10 - k[1, 2]) / k[1, 1] * 0.5, 0.5])
    np.testing.assert_allclose(cloud.xyz[10, 20], pose[:3, :3] @ cam + pose[:3, 3], atol=1e-12)
    # The camera looks down (-z world) from CAMERA_HEIGHT: depth 2 lands 2 m below it.
    np.testing.assert_allclose(cloud.xyz[0, 0, 2], CAMERA_HEIGHT - 2.0)
    # Re-projecting every point through K gives back its pixel (vectorised back-projection).
    inv = np.linalg.inv(pose)
    cam_all = cloud.xyz @ inv[:3, :3].T + inv[:3, 3]
    uv = cam_all[..., :2] / cam_all[..., 2:] * [k[0, 0], k[1, 1]] + [k[0, 2], k[1, 2]]
    vv, uu = np.mgrid[0:48, 0:64]
    np.testing.assert_allclose(uv, np.stack([uu, vv], axis=-1), atol=1e-9)
    np.testing.assert_allclose(cloud.viewpoint, pose[:3, 3])


def test_missing_depth_is_nan_not_zero():
    k, pose = camera(32, 24)
    depth = np.ones((24, 32))
    depth[0, 0] = 0.0
    depth[1, 1] = np.nan
    cloud = PointCloud.from_rgbd(np.zeros((24, 32, 3), np.uint8), depth, k, pose)
    assert np.isnan(cloud.xyz[0, 0]).all() and np.isnan(cloud.xyz[1, 1]).all()
    assert cloud.n_valid == 24 * 32 - 2
    assert len(cloud.points()) == cloud.n_valid


def test_rendered_table_is_the_plane_z0():
    rgb, depth, k, pose = render([], 80, 60, noise_at_1m2=0.0, drop=0.0)
    cloud = PointCloud.from_rgbd(rgb, depth, k, pose)
    np.testing.assert_allclose(cloud.points()[:, 2], 0.0, atol=1e-9)


def test_transformed_moves_the_viewpoint_too():
    k, pose = camera(16, 12)
    cloud = PointCloud.from_rgbd(np.zeros((12, 16, 3), np.uint8), np.ones((12, 16)), k, pose)
    shift = np.eye(4)
    shift[:3, 3] = [1.0, 2.0, 3.0]
    moved = cloud.transformed(shift, "table")
    np.testing.assert_allclose(moved.viewpoint, pose[:3, 3] + [1.0, 2.0, 3.0])
    np.testing.assert_allclose(moved.xyz, cloud.xyz + [1.0, 2.0, 3.0])
    assert moved.frame == "table"


@pytest.mark.parametrize(
    "change, field",
    [
        (lambda a: {**a, "depth": np.ones((4, 4, 1))}, "depth"),
        (lambda a: {**a, "rgb": np.zeros((4, 5, 3), np.uint8)}, "rgb"),
        (lambda a: {**a, "intrinsics": np.full((3, 3), np.nan)}, "intrinsics"),
        (lambda a: {**a, "intrinsics": np.eye(2)}, "intrinsics"),
        (lambda a: {**a, "intrinsics": np.diag([0.0, 1.0, 1.0])}, "intrinsics"),
        (lambda a: {**a, "camera_pose": np.ones((4, 4))}, "camera_pose"),
        (lambda a: {**a, "depth": -np.ones((4, 4))}, "depth"),
        (lambda a: {**a, "depth": np.full((4, 4), np.inf)}, "depth"),
        (lambda a: {**a, "rgb": np.full((4, 4, 3), 300)}, "rgb"),
    ],
)
def test_from_rgbd_rejects_bad_input(change, field):
    args = {"rgb": np.zeros((4, 4, 3), np.uint8), "depth": np.ones((4, 4)), "intrinsics": np.eye(3),
            "camera_pose": np.eye(4)}
    with pytest.raises(DataError, match=field):
        PointCloud.from_rgbd(**change(args))


def test_pointcloud_rejects_bad_shapes_and_viewpoints():
    with pytest.raises(KeylfdError):
        PointCloud(np.zeros((0, 3, 3)), np.zeros((0, 3, 3), np.uint8))
    with pytest.raises(DataError, match="viewpoint"):
        PointCloud(np.zeros((2, 2, 3)), np.zeros((2, 2, 3), np.uint8), viewpoint=np.array([np.nan, 0, 0]))


def test_self_mask_is_validated_and_kept_by_transforms():
    xyz = np.zeros((4, 5, 3))
    rgb = np.zeros((4, 5, 3), dtype=np.uint8)
    mask = np.zeros((4, 5), dtype=bool)
    mask[1, 2] = True
    cloud = PointCloud(xyz, rgb, self_mask=mask)
    np.testing.assert_array_equal(cloud.transformed(np.eye(4), "other").self_mask, mask)
    with pytest.raises(DataError, match="self_mask"):
        PointCloud(xyz, rgb, self_mask=np.zeros((5, 4), dtype=bool))
    with pytest.raises(DataError, match="self_mask"):
        PointCloud(xyz, rgb, self_mask=np.zeros((4, 5)))
