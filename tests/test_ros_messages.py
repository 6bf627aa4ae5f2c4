"""Decoding ROS messages (keylfd.ros.messages) and frame look-ups (keylfd.ros.tf) against hand-built data."""

from __future__ import annotations

import io

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

pytest.importorskip("rosbags", reason="the ros extra builds the messages")

from rosbags.typesys import Stores, get_typestore

from keylfd.ros import BagError
from keylfd.ros import messages as m
from keylfd.ros.tf import TfTree

G = get_typestore(Stores.ROS2_HUMBLE).types
R1 = get_typestore(Stores.ROS1_NOETIC).types


def header(frame="cam"):
    return G["std_msgs/msg/Header"](stamp=G["builtin_interfaces/msg/Time"](sec=5, nanosec=7), frame_id=frame)


def image(rows: np.ndarray, w: int, h: int, encoding: str, bigendian=0):
    step = rows.shape[1]
    return G["sensor_msgs/msg/Image"](header=header(), height=h, width=w, encoding=encoding,
                                      is_bigendian=bigendian, step=step, data=rows.ravel())


def test_colour_encodings_with_row_padding():
    rng = np.random.default_rng(0)
    rgb = rng.integers(0, 256, (4, 5, 3), dtype=np.uint8)
    pad = np.zeros((4, 3), dtype=np.uint8)
    bgr_rows = np.hstack([rgb[..., ::-1].reshape(4, 15), pad])  # step 18 > 15: padded rows
    bgr = m.color_image(image(bgr_rows, 5, 4, "bgr8"), "sensor_msgs/msg/Image", 0)
    np.testing.assert_array_equal(bgr.value, rgb)
    rgba = np.concatenate([rgb, np.full((4, 5, 1), 9, np.uint8)], axis=2).reshape(4, 20)
    np.testing.assert_array_equal(m.color_image(image(rgba, 5, 4, "rgba8"), "", 0).value, rgb)
    with pytest.raises(BagError, match="'yuv422', expected one of rgb8, bgr8"):
        m.color_image(image(bgr_rows, 5, 4, "yuv422"), "", 0)
    with pytest.raises(BagError, match="expected 72"):
        m.color_image(image(bgr_rows[:3], 5, 4, "bgr8"), "", 0)  # a row short


def test_compressed_png_jpeg_and_garbage():
    from PIL import Image

    rgb = np.zeros((8, 8, 3), dtype=np.uint8)
    rgb[:, 4:] = (200, 40, 10)
    for fmt, atol in (("PNG", 0), ("JPEG", 8)):
        if fmt == "JPEG":
            rgb[:] = (200, 40, 10)  # JPEG smears edges (chroma subsampling); a flat colour survives it
        buf = io.BytesIO()
        Image.fromarray(rgb).save(buf, format=fmt, quality=95)
        msg = G["sensor_msgs/msg/CompressedImage"](header=header(), format=fmt.lower(),
                                                   data=np.frombuffer(buf.getvalue(), dtype=np.uint8))
        out = m.color_image(msg, "sensor_msgs/msg/CompressedImage", 0).value
        assert np.abs(out.astype(int) - rgb).max() <= atol
    bad = G["sensor_msgs/msg/CompressedImage"](header=header(), format="jpeg",
                                               data=np.arange(50, dtype=np.uint8))
    with pytest.raises(BagError, match="cannot decode"):
        m.color_image(bad, "sensor_msgs/msg/CompressedImage", 0)


def test_depth_millimetres_big_endian_and_metres():
    mm = np.array([[0, 1000, 1234], [65535, 1, 500]], dtype=np.uint16)
    big_endian = mm.astype(">u2").view(np.uint8).reshape(2, 6)
    z = m.depth_image(image(big_endian, 3, 2, "16UC1", bigendian=1), "", 0).value
    np.testing.assert_array_equal(z, [[np.nan, 1.0, 1.234], [65.535, 0.001, 0.5]])
    f = np.array([[np.nan, 0.0, 0.75]], dtype=np.float32)
    z = m.depth_image(image(f.view(np.uint8).reshape(1, 12), 3, 1, "32FC1"), "", 0).value
    np.testing.assert_array_equal(z, [[np.nan, np.nan, 0.75]])
    with pytest.raises(BagError, match="'rgb8', expected one of 16UC1"):
        m.depth_image(image(np.zeros((1, 9), np.uint8), 3, 1, "rgb8"), "", 0)


def test_camera_info_in_ros1_and_ros2_and_uncalibrated():
    k = np.array([[600.0, 0, 320], [0, 601, 240], [0, 0, 1]])
    roi = G["sensor_msgs/msg/RegionOfInterest"](x_offset=0, y_offset=0, height=0, width=0, do_rectify=False)
    info = G["sensor_msgs/msg/CameraInfo"](header=header(), height=480, width=640, distortion_model="",
                                           d=np.zeros(5), k=k.ravel(), r=np.eye(3).ravel(), p=np.zeros(12),
                                           binning_x=0, binning_y=0, roi=roi)
    out = m.camera_info(info, "", 0)
    np.testing.assert_array_equal(out.k, k)
    assert (out.width, out.height, out.frame) == (640, 480, "cam")
    h1 = R1["std_msgs/msg/Header"](seq=1, stamp=R1["builtin_interfaces/msg/Time"](sec=0, nanosec=0),
                                   frame_id="c")
    roi1 = R1["sensor_msgs/msg/RegionOfInterest"](x_offset=0, y_offset=0, height=0, width=0, do_rectify=False)
    ros1 = R1["sensor_msgs/msg/CameraInfo"](header=h1, height=480, width=640, distortion_model="",
                                            D=np.zeros(5), K=k.ravel(), R=np.eye(3).ravel(), P=np.zeros(12),
                                            binning_x=0, binning_y=0, roi=roi1)
    np.testing.assert_array_equal(m.camera_info(ros1, "", 0).k, k)
    with pytest.raises(BagError, match="uncalibrated"):
        m.camera_info(G["sensor_msgs/msg/CameraInfo"](**{**info.__dict__, "k": np.zeros(9)}), "", 0)


def test_point_cloud_with_other_layout_and_missing_fields():
    xyz = np.array([[0.1, 0.2, 0.3], [-1.0, 2.0, 0.5]], dtype=np.float32)
    rgb = np.array([[255, 0, 10], [1, 2, 3]], dtype=np.uint8)
    # 32-byte points: intensity first, x y z at 4..16, rgb at 20 (another driver's layout).
    rec = np.zeros(2, dtype=[("i", "<f4"), ("x", "<f4"), ("y", "<f4"), ("z", "<f4"), ("pad", "<f4"),
                             ("rgb", "<u4"), ("more", "<f8")])
    rec["x"], rec["y"], rec["z"] = xyz.T
    rec["rgb"] = (rgb[:, 0].astype(np.uint32) << 16) | (rgb[:, 1].astype(np.uint32) << 8) | rgb[:, 2]
    field = G["sensor_msgs/msg/PointField"]
    fields = [field(name=n, offset=o, datatype=7, count=1)
              for n, o in (("i", 0), ("x", 4), ("y", 8), ("z", 12), ("rgb", 20))]
    msg = G["sensor_msgs/msg/PointCloud2"](header=header("base"), height=1, width=2, fields=fields,
                                           is_bigendian=False, point_step=32, row_step=64,
                                           data=np.frombuffer(rec.tobytes(), np.uint8), is_dense=True)
    out = m.point_cloud(msg, "", 0)
    np.testing.assert_array_equal(out.value[0], xyz)
    np.testing.assert_array_equal(out.value[1], rgb)
    msg.fields = fields[:4]
    with pytest.raises(BagError, match="missing or of another type: rgb"):
        m.point_cloud(msg, "", 0)


def test_pose_needs_a_unit_quaternion():
    g = G
    pose = g["geometry_msgs/msg/PoseStamped"](header=header("base"), pose=g["geometry_msgs/msg/Pose"](
        position=g["geometry_msgs/msg/Point"](x=1.0, y=2.0, z=3.0),
        orientation=g["geometry_msgs/msg/Quaternion"](x=0.0, y=0.0, z=0.0, w=1.0)))
    out = m.pose_stamped(pose, "", 0)
    assert out.frame == "base" and out.value.tolist() == [1, 2, 3, 1, 0, 0, 0]
    pose.pose.orientation.w = 2.0
    with pytest.raises(BagError, match="unit quaternion"):
        m.pose_stamped(pose, "", 0)


def _pose(rot: Rotation, t) -> np.ndarray:
    return np.concatenate([t, rot.as_quat(scalar_first=True)])


def _matrix(p: np.ndarray) -> np.ndarray:
    out = np.eye(4)
    out[:3, :3] = Rotation.from_quat(p[3:], scalar_first=True).as_matrix()
    out[:3, 3] = p[:3]
    return out


S = 1_000_000_000  # ns


def test_tf_chains_inverts_and_picks_the_nearest_dynamic_transform():
    rng = np.random.default_rng(1)
    a, b, c, d1, d2 = (_pose(Rotation.random(random_state=rng), rng.normal(size=3)) for _ in range(5))
    tree = TfTree(static=[("base", "camera_link", 0, a), ("camera_link", "optical", 0, b),
                          ("world", "base", 0, c)],
                  dynamic=[("base", "tool", S, d1), ("base", "tool", 3 * S, d2)])
    got = tree.lookup("base", "optical", 0, 10)
    np.testing.assert_allclose(_matrix(got), _matrix(a) @ _matrix(b), atol=1e-12)
    got = tree.lookup("optical", "world", 0, 10)  # up and down the tree: inverses on the way
    up_and_down = np.linalg.inv(_matrix(a) @ _matrix(b)) @ np.linalg.inv(_matrix(c))
    np.testing.assert_allclose(_matrix(got), up_and_down, atol=1e-12)
    np.testing.assert_array_equal(tree.lookup("base", "tool", 19 * S // 10, S), d1)
    np.testing.assert_array_equal(tree.lookup("base", "tool", 21 * S // 10, S), d2)
    with pytest.raises(BagError, match=r"no /tf message within 1\.000 s \(nearest 2\.000 s away\)"):
        tree.lookup("base", "tool", 5 * S, S)
    with pytest.raises(BagError, match="frame 'gripper' is in no /tf"):
        tree.lookup("base", "gripper", 0, 10)
    lonely = TfTree(static=[("base", "a", 0, a), ("other", "b", 0, b)])
    with pytest.raises(BagError, match="not connected"):
        lonely.lookup("base", "b", 0, 10)


def test_the_bag_robot_and_camera_are_the_robot_protocols():
    from keylfd.errors import CommandError
    from keylfd.robot import Camera, Robot
    from keylfd.ros.bag import Stream
    from keylfd.ros.camera import BagCamera
    from keylfd.ros.robot import BagRobot, EePoses, Playhead

    head = Playhead(2 * S, 0)
    poses = Stream("/keylfd/ee_pose", np.array([S, 3 * S]), (m.Framed("base", np.arange(7.0)),
                                                              m.Framed("base", np.ones(7))))
    robot = BagRobot(EePoses(stream=poses), head, tolerance=S)
    assert isinstance(robot, Robot)
    np.testing.assert_array_equal(robot.ee_pose(), np.arange(7.0))  # equal gaps: the earlier one
    head.t = 5 * S
    with pytest.raises(BagError, match=r"within 1\.000 s \(nearest 2\.000 s away\)"):
        robot.ee_pose()
    with pytest.raises(CommandError, match="a recorded robot cannot move"):
        robot.follow(None)
    with pytest.raises(BagError, match="no topic"):
        BagRobot(EePoses(missing="no topic '/keylfd/ee_pose'"), head, S).ee_pose()
    empty = Stream("/x", np.zeros(0, dtype=np.int64), ())
    assert isinstance(BagCamera(empty, empty, empty, head, S), Camera)
