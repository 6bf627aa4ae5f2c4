"""Sessions out as ROS 2 mcap bags, readable by ROS tools, and back in as the same demonstrations."""

from __future__ import annotations

import numpy as np
import pytest

pytest.importorskip("rosbags", reason="the ros extra reads and writes the bags")

from _teach_fakes import FakeWorld, box_pose
from rosbags.highlevel import AnyReader

from keylfd.cli import main
from keylfd.teach.session import Session
from keylfd.teach.store import Store


def teach(db, skills=("close_box",), teacher="ann"):
    """Fake-world demonstrations of each skill (kinesthetic with a hand keyframe, goal-only), in order."""
    world = FakeWorld()
    clock = iter(1_765_000_000.0 + 0.5 * np.arange(1000))
    with Store(db) as store:
        s = Session(world, world, store, teacher=teacher, skills=skills, perceive=world.perceive,
                    clock=lambda: next(clock))
        assert s.handle("let's begin the experiment").ok
        for _ in skills:
            assert s.handle("let's learn a new skill").ok
            for j, plan in enumerate((["start here", "go here", "close your hand", "end here"],
                                      ["watch me do it", "start here", "go here", "end here"],
                                      ["start here", "end here"])):
                for i, cmd in enumerate(plan):
                    world.box = box_pose(0.5 + 0.01 * i, 0.02 * j, 10.0 * i)
                    world.ee = world.ee + np.array([0.01, 0.0, -0.01, 0, 0, 0, 0])
                    assert s.handle(cmd).ok, cmd
    return db


def _export(db, out, *extra):
    return main(["sessions", "export", str(db), "--format", "bag", "-o", str(out), *extra])


def _demos(db, skill="close_box"):
    with Store(db, recover=False) as store:
        demos = store.to_demoset(teacher="ann", skill=skill)
        raw = [store.keyframe_data(d.meta["store_id"]) for d in demos]
    return demos, raw


def _same(a, b) -> None:
    (da, ra), (db_, rb) = a, b
    assert [d.kind for d in da] == [d.kind for d in db_]
    assert [d.meta["commands"] for d in da] == [d.meta["commands"] for d in db_]
    for x, y, kx, ky in zip(da, db_, ra, rb):
        np.testing.assert_array_equal(x.goals(), y.goals())  # bit for bit
        np.testing.assert_array_equal(x.object_pose, y.object_pose)
        if x.kind == "kinesthetic":
            np.testing.assert_array_equal(x.actions(), y.actions())
        for p, q in zip(kx, ky):
            for key in ("object_xyz", "object_rgb", "box_size", "box_pose"):
                np.testing.assert_array_equal(p[key], q[key])
            assert p["time"] == q["time"]


def test_export_is_a_ros2_bag_and_its_import_gives_the_same_demonstrations(tmp_path, capsys):
    db = teach(tmp_path / "s.sqlite")
    out = tmp_path / "out"
    assert _export(db, out, "--teacher", "ann", "--skill", "close_box") == 0
    assert "3 demonstrations (9 keyframes)" in capsys.readouterr().out
    assert len(list(out.glob("*.mcap"))) == 1
    with AnyReader([out]) as reader:  # an independent reader: the bag is what ROS tools see
        topics = {name: (info.msgtype, info.msgcount) for name, info in reader.topics.items()}
        commands = [reader.deserialize(raw, c.msgtype).data for c, _, raw in reader.messages(
            [c for c in reader.connections if c.topic == "/keylfd/command"])]
        clouds = [reader.deserialize(raw, c.msgtype) for c, _, raw in reader.messages(
            [c for c in reader.connections if c.topic == "/keylfd/object_points"])]
    assert topics == {
        "/keylfd/command": ("std_msgs/msg/String", 2 + 3 + 9),
        "/keylfd/ee_pose": ("geometry_msgs/msg/PoseStamped", 6),
        "/keylfd/object_points": ("sensor_msgs/msg/PointCloud2", 9),
        "/keylfd/goal": ("std_msgs/msg/Float64MultiArray", 9),
        "/keylfd/object_pose": ("geometry_msgs/msg/PoseStamped", 9),
        "/keylfd/object_size": ("geometry_msgs/msg/Vector3Stamped", 9)}
    assert commands[:3] == ["let's begin the experiment", "let's learn a new skill", "I will guide you"]
    assert commands[3:7] == ["start here", "go here", "close your hand", "end here"]
    assert commands[7:9] == ["watch me do it", "start here"]
    _, raw = _demos(db)
    first = raw[0][0]
    cloud = clouds[0]
    assert [f.name for f in cloud.fields] == ["x", "y", "z", "rgb"]
    assert cloud.width == len(first["object_xyz"])
    rec = np.frombuffer(cloud.data.tobytes(),
                        dtype=[("x", "<f4"), ("y", "<f4"), ("z", "<f4"), ("rgb", "<u4")])
    np.testing.assert_array_equal(np.stack([rec["x"], rec["y"], rec["z"]], 1), first["object_xyz"])
    assert np.array_equal(rec["rgb"] >> 16, first["object_rgb"][:, 0])

    back = tmp_path / "back.sqlite"
    assert main(["import", str(out), "-o", str(back), "--teacher", "ann", "--skill", "close_box"]) == 0
    assert "from percepts" in capsys.readouterr().out
    _same(_demos(back), _demos(db))


def test_export_refuses_an_existing_output_and_a_mixed_selection(tmp_path, capsys):
    db = teach(tmp_path / "s.sqlite", skills=("close_box", "pour"))
    out = tmp_path / "out"
    assert _export(db, out) == 2
    err = capsys.readouterr().err
    assert "several skills (close_box, pour)" in err and len(err.strip().splitlines()) == 1
    assert not out.exists()
    assert _export(db, out, "--skill", "pour") == 0
    assert _export(db, out, "--skill", "pour") == 2
    assert "exists already" in capsys.readouterr().err
    assert _export(db, tmp_path / "x", "--skill", "touch") == 2
    assert "no complete demonstration" in capsys.readouterr().err and not (tmp_path / "x").exists()
    _same(_demos(_import(out, tmp_path / "b.sqlite", "pour"), "pour"), _demos(db, "pour"))


def _import(bag, db, skill):
    assert main(["import", str(bag), "-o", str(db), "--teacher", "ann", "--skill", skill]) == 0
    return db
