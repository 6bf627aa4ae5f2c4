"""``keylfd sessions export --format bag``: a session's demonstrations as a ROS 2 mcap bag.

Topics (every message stamped with its keyframe's time, frame ``base_frame``):

* ``/keylfd/command`` (``std_msgs/msg/String``): the teaching commands at their times --
  "let's begin the experiment", "let's learn a new skill", then per demonstration "I will
  guide you" or "watch me do it" and its keyframes' phrases ("start here" ... "end here");
* ``/keylfd/ee_pose`` (``geometry_msgs/msg/PoseStamped``): the end-effector pose of every
  kinesthetic keyframe;
* ``/keylfd/object_points`` (``sensor_msgs/msg/PointCloud2``, FLOAT32 x, y, z and packed rgb):
  the object's stored points at every keyframe (Foxglove and RViz show them);
* ``/keylfd/goal`` (``std_msgs/msg/Float64MultiArray``), ``/keylfd/object_pose``
  (``PoseStamped``) and ``/keylfd/object_size`` (``geometry_msgs/msg/Vector3Stamped``):
  what perception found at each keyframe.

Why the percepts are written too: a store keeps each keyframe's goal vector and the object's
segmented points, not the camera images, and perception cannot run again on a segment
without its table.  ``keylfd import`` of such a bag (no colour topic, a ``/keylfd/goal``
topic) replays these percepts through the same teaching session instead of perceiving, so
importing an export gives the same demonstrations: the same goal vectors, actions and points.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from keylfd.errors import DataError
from keylfd.ros import BagError, require_rosbags
from keylfd.teach.phrases import Command

TOPICS = {"command": "/keylfd/command", "ee_pose": "/keylfd/ee_pose",
          "object_points": "/keylfd/object_points", "goal": "/keylfd/goal",
          "object_pose": "/keylfd/object_pose", "object_size": "/keylfd/object_size"}
TYPES = {"command": "std_msgs/msg/String", "ee_pose": "geometry_msgs/msg/PoseStamped",
         "object_points": "sensor_msgs/msg/PointCloud2", "goal": "std_msgs/msg/Float64MultiArray",
         "object_pose": "geometry_msgs/msg/PoseStamped", "object_size": "geometry_msgs/msg/Vector3Stamped"}
#: Commands before a demonstration's first keyframe are put this far apart (ns).
STEP = 1_000_000


@dataclass(frozen=True)
class ExportReport:
    path: Path
    n_demos: int
    n_keyframes: int


class _Msgs:
    """Builds the exported messages from a typestore."""

    def __init__(self, ts: Any, frame: str):
        self.t, self.frame = ts.types, frame

    def header(self, ns: int) -> Any:
        stamp = self.t["builtin_interfaces/msg/Time"](sec=ns // 1_000_000_000, nanosec=ns % 1_000_000_000)
        return self.t["std_msgs/msg/Header"](stamp=stamp, frame_id=self.frame)

    def string(self, ns: int, text: str) -> Any:
        return self.t["std_msgs/msg/String"](data=text)

    def pose(self, ns: int, p: np.ndarray) -> Any:
        g = self.t
        return g["geometry_msgs/msg/PoseStamped"](header=self.header(ns), pose=g["geometry_msgs/msg/Pose"](
            position=g["geometry_msgs/msg/Point"](x=float(p[0]), y=float(p[1]), z=float(p[2])),
            orientation=g["geometry_msgs/msg/Quaternion"](w=float(p[3]), x=float(p[4]), y=float(p[5]),
                                                          z=float(p[6]))))

    def vector(self, ns: int, v: np.ndarray) -> Any:
        g = self.t
        dim = g["std_msgs/msg/MultiArrayDimension"](label="goal_features", size=len(v), stride=len(v))
        layout = g["std_msgs/msg/MultiArrayLayout"](dim=[dim], data_offset=0)
        return g["std_msgs/msg/Float64MultiArray"](layout=layout, data=np.asarray(v, dtype=np.float64))

    def size(self, ns: int, v: np.ndarray) -> Any:
        g = self.t
        vector = g["geometry_msgs/msg/Vector3"](x=float(v[0]), y=float(v[1]), z=float(v[2]))
        return g["geometry_msgs/msg/Vector3Stamped"](header=self.header(ns), vector=vector)

    def cloud(self, ns: int, xyz: np.ndarray, rgb: np.ndarray) -> Any:
        g = self.t
        n = len(xyz)
        rec = np.zeros(n, dtype=[("x", "<f4"), ("y", "<f4"), ("z", "<f4"), ("rgb", "<u4")])
        rec["x"], rec["y"], rec["z"] = xyz[:, 0], xyz[:, 1], xyz[:, 2]
        c = rgb.astype(np.uint32)
        rec["rgb"] = (c[:, 0] << 16) | (c[:, 1] << 8) | c[:, 2]  # PCL's packed rgb, read as FLOAT32 bits
        fields = [g["sensor_msgs/msg/PointField"](name=name, offset=4 * i, datatype=7, count=1)
                  for i, name in enumerate(("x", "y", "z", "rgb"))]
        return g["sensor_msgs/msg/PointCloud2"](header=self.header(ns), height=1, width=n, fields=fields,
                                                is_bigendian=False, point_step=16, row_step=16 * n,
                                                data=np.frombuffer(rec.tobytes(), dtype=np.uint8),
                                                is_dense=True)


def _timeline(
    demos: list[dict[str, Any]], data: dict[int, list[dict[str, Any]]]
) -> list[tuple[int, str, Any]]:
    """(time ns, kind, payload) of every message in teaching order, strictly increasing in time.

    Keyframes keep their stored times; the commands that precede a keyframe ("let's begin ...",
    "I will guide you") go STEP apart just before it, and a time not after the previous one moves
    to STEP after it (two sessions' demonstrations may overlap in time).  A bag's times are unsigned:
    nothing goes before 0 (a store written without clock times has every keyframe at 0).
    """
    events: list[tuple[str, Any]] = [("command", Command.BEGIN.phrase), ("command", Command.NEW_SKILL.phrase)]
    for d in demos:
        mode = Command.GUIDE if d["kind"] == "kinesthetic" else Command.WATCH
        events.append(("command", mode.phrase))
        events.extend(("keyframe", k) for k in data[d["id"]])
    out: list[tuple[int, str, Any]] = []
    for i, (kind, payload) in enumerate(events):
        j = next(j for j in range(i, len(events)) if events[j][0] == "keyframe")
        t = max(int(round(events[j][1]["time"] * 1e9)) - STEP * (j - i), 0)
        if out and t <= out[-1][0]:
            t = out[-1][0] + STEP
        out.append((t, kind, payload))
    return out


def export_bag(store: Any, out: str | Path, *, teacher: str | None = None, skill: str | None = None,
               base_frame: str = "base_link") -> ExportReport:
    """Write the complete demonstrations of ``store`` (one teacher, one skill) to a ROS 2 mcap bag ``out``.

    Raises
    ------
    BagError
        ``out`` exists, or the selection holds several teachers or skills (give both).
    DataError
        No complete demonstration matches.
    """
    require_rosbags()
    from rosbags.rosbag2 import StoragePlugin, Writer
    from rosbags.typesys import Stores, get_typestore

    out = Path(out)
    if out.exists():
        raise BagError(
            f"{out}: exists already; a bag is never overwritten (remove it or choose another name)")
    demos = [d for d in store.list_demos() if d["complete"] and teacher in (None, d["teacher"])
             and skill in (None, d["skill"])]
    if not demos:
        raise DataError(f"{store.path}: no complete demonstration for teacher={teacher!r}, skill={skill!r}")
    for key in ("teacher", "skill"):
        names = sorted({d[key] for d in demos})
        if len(names) > 1:
            raise BagError(f"{store.path}: the demonstrations are of several {key}s ({', '.join(names)}); "
                           f"a bag holds one teacher's session of one skill: give --teacher and --skill")
    data = {d["id"]: store.keyframe_data(d["id"]) for d in demos}
    demos.sort(key=lambda d: data[d["id"]][0]["time"])
    ts = get_typestore(Stores.ROS2_HUMBLE)
    msgs = _Msgs(ts, base_frame)
    n_kf = 0
    try:
        with Writer(out, version=Writer.VERSION_LATEST, storage_plugin=StoragePlugin.MCAP) as writer:
            conns = {k: writer.add_connection(TOPICS[k], TYPES[k], typestore=ts) for k in TOPICS}

            def write(kind: str, ns: int, msg: Any) -> None:
                writer.write(conns[kind], ns, ts.serialize_cdr(msg, TYPES[kind]))

            for ns, kind, payload in _timeline(demos, data):
                if kind == "command":
                    write("command", ns, msgs.string(ns, payload))
                    continue
                k, n_kf = payload, n_kf + 1
                write("command", ns, msgs.string(ns, k["command"]))
                if "ee_pose" in k:
                    write("ee_pose", ns, msgs.pose(ns, k["ee_pose"]))
                write("goal", ns, msgs.vector(ns, k["goal"]))
                write("object_pose", ns, msgs.pose(ns, k["box_pose"]))
                write("object_size", ns, msgs.size(ns, k["box_size"]))
                write("object_points", ns, msgs.cloud(ns, k["object_xyz"], k["object_rgb"]))
    except BaseException:
        import shutil

        shutil.rmtree(out, ignore_errors=True)  # no half-written bag left behind
        raise
    return ExportReport(out, len(demos), n_kf)
