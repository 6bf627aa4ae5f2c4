"""Malformed recordings: one clear error, exit status 2, and the session store exactly as it was."""

from __future__ import annotations

import dataclasses
import hashlib
import shutil
import sys

import pytest

pytest.importorskip("mujoco", reason="the simulator (sim extra) renders the recorded frames")
pytest.importorskip("rosbags", reason="the ros extra reads and writes the bags")

from _ros_bags import START_NS, Msgs, Style, live_session, messages, write_bag
from rosbags.typesys import Stores, get_typestore

from keylfd.cli import main

#: One malformed recording (a missing topic) runs by default, on test_ros_import's live session; the other
#: malformations are its slower variants.
slow = pytest.mark.slow
ARGS = ["--teacher", "ann", "--skill", "close_box", "--mask-topic", "/keylfd/self_mask"]


@pytest.fixture(scope="module")
def live():
    return live_session()


@pytest.fixture
def target(live, tmp_path):
    """A session store that already holds the live session; its bytes must not change."""
    db = tmp_path / "store.sqlite"
    shutil.copy(live[2], db)
    return db


def _digest(db) -> tuple[str, list[str]]:
    return hashlib.sha256(db.read_bytes()).hexdigest(), sorted(p.name for p in db.parent.iterdir())


def _fails(args, db, capsys, *expected: str) -> str:
    before = _digest(db)
    code = main(["import", *args, "-o", str(db), *ARGS])
    err = capsys.readouterr().err.strip()
    assert code == 2, err
    assert len(err.splitlines()) == 1 and err.startswith("keylfd import: error: "), err
    for text in expected:
        assert text in err, err
    assert _digest(db) == before  # not one byte of the store changed, no journal left beside it
    return err


def _rows(live, style=Style()):
    return messages(live[0], Msgs(get_typestore(Stores.ROS2_HUMBLE), False), style)


def _command_time(live, text, n=1) -> int:
    return [t for t, c in live[0].commands if c == text][n - 1]


def _bag(live, tmp_path, rows):
    return str(write_bag(live[0], tmp_path / "bad", "sqlite3", rows=rows))


def test_a_missing_topic_is_named(live, tmp_path, target, capsys):
    rows = [r for r in _rows(live) if r[1] != "depth"]
    _fails([_bag(live, tmp_path, rows)], target, capsys,
           "no topic '/camera/aligned_depth_to_color/image_raw'")


@slow
def test_no_camera_info(live, tmp_path, target, capsys):
    rows = [r for r in _rows(live) if r[1] != "info"]
    _fails([_bag(live, tmp_path, rows)], target, capsys, "'/camera/color/camera_info'", "CameraInfo")


@slow
def test_an_unknown_encoding_lists_the_known_ones(live, tmp_path, target, capsys):
    rows = [(t, k, dataclasses.replace(m, encoding="yuv422") if k == "color" else m)
            for t, k, m in _rows(live)]
    _fails([_bag(live, tmp_path, rows)], target, capsys, "'yuv422'", "rgb8, bgr8", "/camera/color/image_raw")


@slow
def test_a_keyframe_without_a_frame_near_it_names_the_keyframe_and_the_gap(live, tmp_path, target, capsys):
    t = _command_time(live, "go here", 1)
    rows = [r for r in _rows(live) if not (r[1] == "color" and abs(r[0] - t) < 500_000_000)]
    gap = min(abs(r[0] - t) for r in rows if r[1] == "color")  # farther than the part of the bag read
    assert gap > 1.2e9
    _fails([_bag(live, tmp_path, rows)], target, capsys, "'go here'", "keyframe 2 of demonstration 1",
           f"at {(t - START_NS) * 1e-9:.3f} s", "within 0.100 s", f"nearest {gap * 1e-9:.3f} s away")


@slow
def test_a_command_out_of_order(live, tmp_path, target, capsys):
    t = _command_time(live, "let's learn a new skill")
    rows = _rows(live)
    rows.append((t + 1000, "command", Msgs(get_typestore(Stores.ROS2_HUMBLE), False).string("go here")))
    rows.sort(key=lambda r: r[0])
    _fails([_bag(live, tmp_path, rows)], target, capsys, "'go here'", "no demonstration is in progress")


@slow
def test_text_that_is_no_command(live, tmp_path, target, capsys):
    rows = _rows(live)
    hello = Msgs(get_typestore(Stores.ROS2_HUMBLE), False).string("hello robot")
    rows.append((START_NS + 5, "command", hello))
    rows.sort(key=lambda r: r[0])
    _fails([_bag(live, tmp_path, rows)], target, capsys, "'hello robot'", "not one of the teaching commands")


@slow
def test_a_recording_that_ends_inside_a_demonstration_imports_nothing(live, tmp_path, target, capsys):
    last_end = _command_time(live, "end here", 3)
    rows = [r for r in _rows(live) if not (r[1] == "command" and r[0] == last_end)]
    _fails([_bag(live, tmp_path, rows)], target, capsys, "ends inside a demonstration")


@slow
def test_truncated_and_foreign_files(live, tmp_path, target, capsys):
    bag1 = write_bag(live[0], tmp_path / "rec.bag", "ros1", Style())
    data = bag1.read_bytes()
    cut = tmp_path / "cut.bag"
    cut.write_bytes(data[: len(data) // 2])
    _fails([str(cut)], target, capsys, "cut.bag")
    mcap = write_bag(live[0], tmp_path / "mc", "mcap", Style())
    (storage,) = mcap.glob("*.mcap")
    storage.write_bytes(storage.read_bytes()[: storage.stat().st_size // 3])
    _fails([str(mcap)], target, capsys, "mc")
    text = tmp_path / "notes.bag"
    text.write_text("these are my notes, not a bag\n")
    _fails([str(text)], target, capsys, "notes.bag", "not a readable ROS bag")
    _fails([str(live[2])], target, capsys, "expected a ROS 1 .bag file or a ROS 2 bag directory")
    yaml = tmp_path / "yaml"
    yaml.mkdir()
    (yaml / "metadata.yaml").write_text("just: [a, list\n")
    _fails([str(yaml)], target, capsys, "yaml")
    _fails([str(tmp_path / "nothing.bag")], target, capsys, "no such file")


@slow
def test_without_the_extra_one_line_names_it(live, tmp_path, target, capsys, monkeypatch):
    bag = _bag(live, tmp_path, _rows(live))
    monkeypatch.setitem(sys.modules, "rosbags", None)
    _fails([bag], target, capsys, "'ros' extra", "pip install")


@slow
def test_the_command_line_says_one_line_only(live, tmp_path, target):
    """In a real process (no pytest log capture) the session's own warning must not add lines."""
    import subprocess

    t = _command_time(live, "go here", 1)
    rows = [r for r in _rows(live) if not (r[1] == "color" and abs(r[0] - t) < 500_000_000)]
    bag = _bag(live, tmp_path, rows)
    before = _digest(target)
    proc = subprocess.run([sys.executable, "-m", "keylfd.cli", "import", bag, "-o", str(target), *ARGS],
                          capture_output=True, text=True, timeout=600)
    assert proc.returncode == 2, proc.stderr
    assert len(proc.stderr.splitlines()) == 1 and "keyframe 2 of demonstration 1" in proc.stderr, proc.stderr
    assert _digest(target) == before


@slow
def test_a_topic_of_another_type(live, tmp_path, target, capsys, monkeypatch):
    import _ros_bags

    monkeypatch.setitem(_ros_bags.TYPES, "ee", "std_msgs/msg/String")
    string = Msgs(get_typestore(Stores.ROS2_HUMBLE), False).string
    rows = [(t, k, string("0 0 0") if k == "ee" else m) for t, k, m in _rows(live)]
    _fails([_bag(live, tmp_path, rows)], target, capsys, "'/keylfd/ee_pose'", "is 'std_msgs/msg/String'",
           "expected 'geometry_msgs/msg/PoseStamped'")
