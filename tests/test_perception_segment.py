"""Table fit, organized segmentation, merging, object choice and rejection of hands/arms."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from raycast import Box, beans, cloud_of, lid, open_box, render, solid_box

from keylfd.errors import DataError, KeylfdError
from keylfd.perception import ObjectNotFound, PointCloud, fit_table, perceive, segment_objects

BOX = (0.2, 0.14, 0.09)


def _segments(cloud: PointCloud):
    return segment_objects(cloud.xyz, cloud.rgb, fit_table(cloud.xyz, cloud.viewpoint))


def test_table_plane_of_a_tilted_scene():
    cloud = cloud_of(solid_box(0.5, 0.05, BOX, 0.2))
    table = fit_table(cloud.xyz, cloud.viewpoint)
    np.testing.assert_allclose(table.normal, [0, 0, 1], atol=2e-3)
    assert abs(table.offset) < 1e-3
    # Rotate the whole scene by 20 degrees about x: the normal follows, still facing the camera.
    c, s = np.cos(0.35), np.sin(0.35)
    m = np.eye(4)
    m[1:3, 1:3] = [[c, -s], [s, c]]
    tilted = fit_table(cloud.transformed(m, "tilted").xyz, m[:3, :3] @ cloud.viewpoint)
    np.testing.assert_allclose(tilted.normal, m[:3, :3] @ [0, 0, 1], atol=2e-3)


def test_ransac_is_seeded():
    cloud = cloud_of(solid_box(0.5, 0.05, BOX, 0.2), noise_at_1m2=0.004)
    a = fit_table(cloud.xyz, random_state=3)
    b = fit_table(cloud.xyz, random_state=3)
    np.testing.assert_array_equal(a.normal, b.normal)


def test_no_table_all_nan_and_empty_views_raise():
    rng = np.random.default_rng(0)
    blob = rng.uniform(-1, 1, (40, 40, 3))
    with pytest.raises(ObjectNotFound, match="no table"):
        fit_table(blob)
    nan = np.full((40, 40, 3), np.nan)
    with pytest.raises(ObjectNotFound, match="no table"):
        perceive(PointCloud(nan, np.zeros((40, 40, 3), np.uint8)))
    empty_table = cloud_of([], 64, 48)
    with pytest.raises(ObjectNotFound, match="no object"):
        perceive(empty_table)


def test_box_with_a_differently_coloured_lid_is_one_object():
    cloud = cloud_of(open_box(0.55, 0.02, BOX, 0.4) + lid(0.55, 0.02, BOX, 0.4), 320, 240)
    seg = _segments(cloud)
    assert len(seg.objects) == 1
    colours = {tuple(c) for c in (cloud.rgb.reshape(-1, 3)[seg.objects[0]] // 40)}
    assert len(colours) >= 2  # lid and box walls are both in


def test_bowl_and_its_beans_are_one_object_and_the_bowl_alone_is_whole():
    size = (0.15, 0.15, 0.07)
    full = cloud_of(open_box(0.6, -0.05, size, 0.2, color=(230, 230, 240)) + beans(0.6, -0.05, size, 0.2),
                    640, 480)
    seg = _segments(full)
    assert len(seg.objects) == 1
    empty = cloud_of(open_box(0.6, -0.05, size, 0.2, color=(230, 230, 240)), 640, 480)
    p = perceive(empty)
    np.testing.assert_allclose(p.box_size, size, atol=0.005)


def test_separate_objects_stay_separate_and_near_picks_one():
    small = solid_box(0.35, 0.2, (0.08, 0.08, 0.06), 0.0, color=(30, 160, 30))
    big = solid_box(0.7, -0.1, (0.2, 0.15, 0.1), 0.5)
    cloud = cloud_of(small + big)
    seg = _segments(cloud)
    assert len(seg.objects) == 2
    default = perceive(cloud)
    np.testing.assert_allclose(default.box_pose[:2], [0.7, -0.1], atol=0.005)  # the largest
    chosen = perceive(cloud, near=np.array([0.3, 0.25, 0.0]))
    np.testing.assert_allclose(chosen.box_pose[:2], [0.35, 0.2], atol=0.005)
    pose_near = np.array([0.36, 0.19, 0.03, 1.0, 0.0, 0.0, 0.0])
    assert perceive(cloud, near=pose_near).n_points == chosen.n_points
    roi = (np.array([0.2, 0.0, -0.1]), np.array([0.5, 0.4, 0.5]))
    np.testing.assert_allclose(perceive(cloud, roi=roi).box_pose[:2], [0.35, 0.2], atol=0.005)


def test_an_arm_reaching_in_from_the_border_is_not_the_object():
    scene = solid_box(0.55, 0.0, BOX, 0.0)
    arm = Box((0.95, 0.0, 0.3), (0.8, 0.09, 0.05), 0.0, color=(60, 60, 60))  # reaches past the image edge
    alone = perceive(cloud_of(scene))
    cloud = cloud_of(scene + [arm])
    seg = _segments(cloud)
    assert len(seg.intruders) == 1 and len(seg.objects) == 1
    p = perceive(cloud)
    assert p.n_points < alone.n_points  # the arm hides part of the box ...
    np.testing.assert_allclose(p.box_size[2], BOX[2], atol=0.005)  # ... but its points are not taken in


def test_something_floating_high_above_the_table_is_rejected():
    floating = Box((0.7, 0.05, 0.6), (0.2, 0.2, 0.04), 0.0, (90, 60, 50))
    scene = solid_box(0.45, 0.0, (0.08, 0.08, 0.05)) + [floating]
    seg = _segments(cloud_of(scene))
    assert len(seg.objects) == 1 and len(seg.intruders) == 1


def test_bad_arguments_raise_clear_errors():
    cloud = cloud_of(solid_box(0.55, 0.0, BOX))
    with pytest.raises(DataError, match="organized"):
        perceive(PointCloud(cloud.xyz.reshape(1, -1, 3), cloud.rgb.reshape(1, -1, 3)))
    with pytest.raises(DataError, match="near"):
        perceive(cloud, near=np.array([1.0, np.nan, 0.0]))
    with pytest.raises(DataError, match="near"):
        perceive(cloud, near=np.zeros(4))
    with pytest.raises(DataError, match="roi"):
        perceive(cloud, roi=(np.ones(3), np.zeros(3)))
    with pytest.raises(ObjectNotFound):
        perceive(cloud, roi=(np.array([2.0, 2.0, 0.0]), np.array([3.0, 3.0, 1.0])))
    with pytest.raises(KeylfdError):
        perceive("cloud.pcd")  # type: ignore[arg-type]


def test_simulator_like_view_with_floor_beyond_the_table_and_an_arm():
    """640 x 480, as simulated: the table top fills ~60 % of the view, the floor (0.75 m lower) the rest."""
    arm = Box((-0.1, 0.1, 0.35), (0.9, 0.08, 0.08), 0.2, (70, 70, 80))  # from the robot's side, out of view
    scene = solid_box(0.6, 0.05, (0.2, 0.14, 0.09), 0.6) + [arm]
    cloud = cloud_of(scene, 640, 480, table_rect=(0.6, 0.0, 0.4, 0.55))
    p = perceive(cloud)
    np.testing.assert_allclose(p.table.normal, [0, 0, 1], atol=2e-3)
    np.testing.assert_allclose(p.box_size, (0.2, 0.14, 0.09), atol=0.005)
    np.testing.assert_allclose(p.box_pose[:3], (0.6, 0.05, 0.045), atol=0.005)


def test_camera_frame_cloud_with_or_without_viewpoint():
    rgb, depth, k, _ = render(solid_box(0.6, 0.05, (0.2, 0.14, 0.09), 0.6))
    cam = PointCloud.from_rgbd(rgb, depth, k, np.eye(4), frame="camera")
    for cloud in (cam, PointCloud(cam.xyz, cam.rgb, "camera")):  # the origin is the sensor
        p = perceive(cloud)
        np.testing.assert_allclose(p.table.normal, [0, 0, -1], atol=2e-3)  # towards the camera
        np.testing.assert_allclose(p.box_size, (0.2, 0.14, 0.09), atol=0.005)
        np.testing.assert_allclose(p.box_pose[2], 1.2 - 0.045, atol=0.005)


def test_ignored_pixels_are_never_the_object():
    gripper = [Box((0.7, 0.1, 0.25), (0.12, 0.1, 0.05), 0.0, (20, 20, 20))]  # floats above, off the border
    box = solid_box(0.5, -0.05, (0.1, 0.08, 0.06))
    rgb, depth, k, pose = render(box + gripper)
    cloud = PointCloud.from_rgbd(rgb, depth, k, pose)
    assert perceive(cloud).box_size[2] > 0.2  # the bigger floating gripper wins by size ...
    robot = np.all(rgb < 40, axis=2)  # ... unless its pixels are known, as a simulator knows them
    p = perceive(cloud, ignore=robot)
    np.testing.assert_allclose(p.box_size, (0.1, 0.08, 0.06), atol=0.005)
    # The same through the cloud's own self-filter mask, as a robot driver supplies it.
    masked = dataclasses.replace(cloud, self_mask=robot)
    np.testing.assert_allclose(perceive(masked).box_size, (0.1, 0.08, 0.06), atol=0.005)
    with pytest.raises(DataError, match="ignore"):
        perceive(cloud, ignore=robot[:-1])


def test_a_hand_touching_a_block_from_the_border_does_not_take_the_blocks_with_it():
    """The touch practice: a fingertip on the blue block, the arm reaching out of the view.

    The hand is rejected as an intruder (it reaches the border); the blocks, of other colours, stay objects
    at their full size even where the hand touches one (components are joined by colour, and intruders are
    never merged with anything).  When the touch practice's last keyframe finds no object, it is because
    nothing of the blocks is in view (tests/test_study_protocol.py), not because perception threw them away.
    """
    block = (0.04, 0.04, 0.04)
    red = solid_box(0.50, -0.06, block, color=(200, 40, 40))
    blue = solid_box(0.50, 0.06, block, color=(40, 70, 200))
    # Fingertip resting on the blue block's top edge; the forearm rises from it out through the image border.
    # z 0.04 (the block's top) .. 0.13
    finger = Box((0.50, 0.08, 0.085), (0.02, 0.02, 0.09), 0.0, (220, 175, 140))
    arm = Box((0.50, 0.45, 0.125), (0.06, 0.72, 0.05), 0.0, (220, 175, 140))
    # the simulated Xtion's resolution: blocks of ~400 points
    cloud = cloud_of(red + blue + [finger, arm], 640, 480)
    seg = _segments(cloud)
    assert len(seg.intruders) == 1
    sizes = []
    for idx in seg.objects:
        p = perceive(cloud, near=cloud.xyz.reshape(-1, 3)[idx].mean(axis=0))
        sizes.append(np.sort(p.box_size[:2]))
    assert len(seg.objects) == 2, [len(o) for o in seg.objects]
    np.testing.assert_allclose(sizes, [[0.04, 0.04]] * 2, atol=0.008)

