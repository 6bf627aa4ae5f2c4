"""PCD (ASCII, binary, as PCL writes them) and PLY round trips and bad files."""

from __future__ import annotations

import struct

import numpy as np
import pytest
from raycast import cloud_of, solid_box

from keylfd.errors import FormatError
from keylfd.perception import PointCloud, read_pcd, read_ply, write_pcd, write_ply


@pytest.fixture(scope="module")
def perception_small_cloud() -> PointCloud:
    return cloud_of(solid_box(0.55, 0.0, (0.1, 0.08, 0.05), 0.3), 40, 30, drop=0.05)


@pytest.mark.parametrize("binary", [True, False])
def test_pcd_round_trip_keeps_grid_nan_colour_and_viewpoint(tmp_path, perception_small_cloud, binary):
    cloud = perception_small_cloud
    path = tmp_path / "c.pcd"
    write_pcd(path, cloud, binary=binary)
    back = read_pcd(path)
    assert back.shape == cloud.shape
    np.testing.assert_array_equal(np.isnan(back.xyz), np.isnan(cloud.xyz))
    assert np.isnan(cloud.xyz).any()
    np.testing.assert_allclose(back.xyz, cloud.xyz, atol=1e-6, equal_nan=True)  # float32 storage
    np.testing.assert_array_equal(back.rgb, cloud.rgb)
    np.testing.assert_allclose(back.viewpoint, cloud.viewpoint, atol=1e-6)
    text = path.read_bytes()[:400].decode("ascii", errors="replace")
    assert "WIDTH 40" in text and "HEIGHT 30" in text and "FIELDS x y z rgb" in text


def _pcl_header(fields, size, type_, count, w, h, data):
    return (
        "# .PCD v0.7 - Point Cloud Data file format\nVERSION 0.7\n"
        f"FIELDS {fields}\nSIZE {size}\nTYPE {type_}\nCOUNT {count}\nWIDTH {w}\nHEIGHT {h}\n"
        f"VIEWPOINT 0 0 0 1 0 0 0\nPOINTS {w * h}\nDATA {data}\n"
    ).encode()


def test_reads_pcl_ascii_with_rgb_as_old_float_or_new_integer(tmp_path):
    packed = (10 << 16) | (20 << 8) | 30
    as_float = struct.unpack("<f", struct.pack("<I", packed))[0]
    for token in (f"{as_float:.9g}", str(packed)):
        path = tmp_path / "a.pcd"
        body = f"1 2 3 {token}\nnan nan nan {token}\n"
        header = _pcl_header("x y z rgb", "4 4 4 4", "F F F F", "1 1 1 1", 2, 1, "ascii")
        path.write_bytes(header + body.encode())
        cloud = read_pcd(path)
        assert cloud.shape == (1, 2)
        np.testing.assert_allclose(cloud.xyz[0, 0], [1, 2, 3])
        assert np.isnan(cloud.xyz[0, 1]).all()
        np.testing.assert_array_equal(cloud.rgb[0, 0], [10, 20, 30])


def test_reads_pcl_binary_with_extra_fields_and_padding(tmp_path):
    # PointXYZRGBNormal as PCL lays it out: x y z _ rgb normal_x normal_y normal_z curvature, with padding.
    rec = np.dtype([("x", "<f4"), ("y", "<f4"), ("z", "<f4"), ("_", "<f4"), ("rgb", "<u4"),
                    ("nx", "<f4"), ("ny", "<f4"), ("nz", "<f4"), ("curvature", "<f4")])
    data = np.zeros(6, dtype=rec)
    data["x"] = np.arange(6)
    data["z"] = 0.5
    data["x"][2] = np.nan
    data["rgb"] = (200 << 16) | (1 << 8) | 7
    header = _pcl_header("x y z _ rgb normal_x normal_y normal_z curvature", "4 4 4 4 4 4 4 4 4",
                         "F F F F F F F F F", "1 1 1 1 1 1 1 1 1", 3, 2, "binary")
    path = tmp_path / "b.pcd"
    path.write_bytes(header + data.tobytes())
    cloud = read_pcd(path)
    assert cloud.shape == (2, 3)
    np.testing.assert_allclose(cloud.xyz[1, 2], [5, 0, 0.5])
    assert np.isnan(cloud.xyz[0, 2]).all()
    np.testing.assert_array_equal(cloud.rgb[1, 1], [200, 1, 7])


@pytest.mark.parametrize(
    "content, field",
    [
        (b"hello world\n", "header"),
        (_pcl_header("x y z rgb", "4 4 4 4", "F F F F", "1 1 1 1", 2, 2, "binary") + b"\0" * 20, "DATA"),
        (_pcl_header("x y rgb", "4 4 4", "F F F", "1 1 1", 1, 1, "ascii") + b"1 2 3\n", "FIELDS"),
        (_pcl_header("x y z", "4 4", "F F F", "1 1 1", 1, 1, "ascii") + b"1 2 3\n", "SIZE"),
        (_pcl_header("x y z", "4 4 4", "F F F", "1 1 1", 2, 1, "ascii") + b"1 2 3\n", "DATA"),
        (_pcl_header("x y z", "4 4 4", "F F F", "1 1 1", 2, 1, "ascii") + b"1 2 3\n1 2\n", "DATA"),
        (_pcl_header("x y z", "4 4 4", "F F F", "1 1 1", 1, 1, "binary_compressed") + b"\0" * 16, "DATA"),
        (_pcl_header("x y z", "4 4 4", "F F Q", "1 1 1", 1, 1, "ascii") + b"1 2 3\n", "TYPE"),
        (b"VERSION 0.7\nFIELDS x y z\nSIZE 4 4 4\nTYPE F F F\nWIDTH 1\nHEIGHT 1\nPOINTS 1\n", "DATA"),
        (b"VERSION 0.7\nFIELDS x y z\nSIZE 4 4 4\nTYPE F F F\nWIDTH one\nHEIGHT 1\nPOINTS 1\n"
         b"DATA ascii\n1 2 3\n", "WIDTH"),
        (b"VERSION 0.7\nFIELDS x y z\nSIZE 4 4 4\nTYPE F F F\nWIDTH 2\nHEIGHT 1\nPOINTS 1\n"
         b"DATA ascii\n1 2 3\n", "POINTS"),
    ],
)
def test_bad_pcd_files_raise_format_error_naming_file_and_field(tmp_path, content, field):
    _fails_naming_file_and_field(read_pcd, tmp_path / "bad.pcd", content, field)


def _fails_naming_file_and_field(read, path, content: bytes, field: str) -> None:
    path.write_bytes(content)
    with pytest.raises(FormatError, match=field) as info:
        read(path)
    assert path.name in str(info.value)


def test_missing_file_is_a_format_error(tmp_path):
    with pytest.raises(FormatError, match="nope.pcd"):
        read_pcd(tmp_path / "nope.pcd")


@pytest.mark.parametrize("binary", [True, False])
def test_ply_round_trip_keeps_measured_points(tmp_path, perception_small_cloud, binary):
    cloud = perception_small_cloud
    path = tmp_path / "c.ply"
    write_ply(path, cloud, binary=binary)
    back = read_ply(path)
    assert back.shape == (1, cloud.n_valid)
    np.testing.assert_allclose(back.xyz[0], cloud.points(), atol=1e-6)
    np.testing.assert_array_equal(back.rgb[0], cloud.colors())


def test_reads_big_endian_ply_with_faces(tmp_path):
    header = (b"ply\nformat binary_big_endian 1.0\nelement vertex 2\nproperty double x\nproperty double y\n"
              b"property double z\nproperty uchar red\nproperty uchar green\nproperty uchar blue\n"
              b"element face 1\nproperty list uchar int vertex_indices\nend_header\n")
    rec = np.array([(1.0, 2.0, 3.0, 9, 8, 7), (4.0, 5.0, 6.0, 1, 2, 3)],
                   dtype=[("x", ">f8"), ("y", ">f8"), ("z", ">f8"), ("r", "u1"), ("g", "u1"), ("b", "u1")])
    path = tmp_path / "be.ply"
    path.write_bytes(header + rec.tobytes() + b"\x03" + b"\0" * 12)
    cloud = read_ply(path)
    np.testing.assert_allclose(cloud.xyz[0], [[1, 2, 3], [4, 5, 6]])
    np.testing.assert_array_equal(cloud.rgb[0], [[9, 8, 7], [1, 2, 3]])


@pytest.mark.parametrize(
    "content, field",
    [
        (b"PLY?\n", "magic"),
        (b"ply\nformat ascii 1.0\nelement vertex 1\nproperty float x\n", "end_header"),
        (b"ply\nformat weird 1.0\nelement vertex 1\nproperty float x\nend_header\n", "format"),
        (b"ply\nformat ascii 1.0\nelement vertex 1\nproperty float x\nproperty float y\nend_header\n1 2\n",
         "property z"),
        (b"ply\nformat ascii 1.0\nelement face 1\nproperty float x\nend_header\n1\n", "vertex"),
        (b"ply\nformat binary_little_endian 1.0\nelement vertex 3\nproperty float x\nproperty float y\n"
         b"property float z\nend_header\n" + b"\0" * 20, "vertex"),
        (b"ply\nformat ascii 1.0\nelement vertex 2\nproperty float x\nproperty float y\nproperty float z\n"
         b"end_header\n1 2 3\n", "vertex"),
    ],
)
def test_bad_ply_files_raise_format_error(tmp_path, content, field):
    _fails_naming_file_and_field(read_ply, tmp_path / "bad.ply", content, field)
