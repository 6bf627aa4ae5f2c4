"""Recording a live teaching session on the simulator as a ROS driver would, and writing it as bags.

:class:`Recorder` stands between the live :class:`~keylfd.teach.session.Session` and the
simulated world: every frame the session's camera takes, every end-effector pose it reads,
every command said, and some frames between keyframes are kept with their time.
:func:`write_bag` writes such a recording with rosbags' own writers (ROS 1 ``.bag``, ROS 2
sqlite3, ROS 2 mcap); the messages are built here from the ROS message definitions, not
with keylfd's decoders, so a decoding mistake cannot cancel an encoding one.
"""

from __future__ import annotations

import atexit
import functools
import io
import shutil
import tempfile
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from PIL import Image

from keylfd.execution import poses
from keylfd.sim import layout

START_NS = 1_765_000_000 * 1_000_000_000  # an ordinary Unix time, so header stamps are non-zero
BASE, OPTICAL, TOOL = "base_link", "camera_color_optical_frame", "tool0"


@dataclass
class Recording:
    """What the driver published: per topic kind, (time ns, payload) rows."""

    commands: list[tuple[int, str]] = field(default_factory=list)
    frames: list[tuple[int, Any]] = field(default_factory=list)  # keylfd.robot.Capture
    ee: list[tuple[int, np.ndarray]] = field(default_factory=list)
    camera_pose: np.ndarray | None = None


class Recorder:
    """Robot and camera for a live Session (forwarding to ``sim``) that records what they give.

    Time: ``tick()`` moves the recording's clock to the world's time (plus what was simulated
    before a reset), at least 1 ms past the previous tick; frames and poses are stamped with
    the clock as it stands, so a keyframe's command, frame and pose share one time.
    """

    def __init__(self, sim: Any):
        self.sim = sim
        self.rec = Recording()
        self.offset, self.last_world = 0.0, 0.0
        self.t = START_NS

    def tick(self) -> int:
        w = self.sim.world.time
        if w < self.last_world:  # the world was reset: its clock starts again
            self.offset += self.last_world
        self.last_world = w
        self.t = max(START_NS + int(round((self.offset + w) * 1e9)), self.t + 1_000_000)
        return self.t

    def seconds(self) -> float:
        return self.t * 1e-9

    def command(self, text: str) -> None:
        self.rec.commands.append((self.tick(), text))

    def between(self) -> None:
        """What the driver publishes while the teacher moves the arm: a frame and a pose."""
        self.tick()
        self.capture()
        self.ee_pose()

    # Robot and Camera as the session sees them
    def capture(self):
        cap = self.sim.world.capture()
        if self.rec.camera_pose is None:
            self.rec.camera_pose = cap.camera_pose.copy()
        assert np.array_equal(cap.camera_pose, self.rec.camera_pose), "the overhead camera does not move"
        self.rec.frames.append((self.t, cap))
        return cap

    def ee_pose(self) -> np.ndarray:
        pose = self.sim.world.ee_pose()
        self.rec.ee.append((self.t, pose.copy()))
        return pose

    def __getattr__(self, name: str) -> Any:
        return getattr(self.__dict__["sim"], name)


# -- messages ---------------------------------------------------------------------------------------

@dataclass(frozen=True)
class Style:
    """How a bag encodes things (each bag format gets another, to cover the decoders)."""

    color: str = "rgb8"  # rgb8 | bgr8 | png (CompressedImage)
    depth: str = "32FC1"  # 32FC1 | 16UC1
    ee: str = "pose"  # pose (PoseStamped topic) | tf (/tf base_link -> tool0)
    mask: bool = True


class Msgs:
    def __init__(self, ts: Any, ros1: bool):
        self.g, self.ros1 = ts.types, ros1

    def header(self, ns: int, frame: str) -> Any:
        stamp = self.g["builtin_interfaces/msg/Time"](sec=ns // 10**9, nanosec=ns % 10**9)
        h = self.g["std_msgs/msg/Header"]
        return h(seq=0, stamp=stamp, frame_id=frame) if self.ros1 else h(stamp=stamp, frame_id=frame)

    def image(self, ns: int, arr: np.ndarray, encoding: str) -> Any:
        data = np.ascontiguousarray(arr)
        h, w = data.shape[:2]
        return self.g["sensor_msgs/msg/Image"](header=self.header(ns, OPTICAL), height=h, width=w,
                                               encoding=encoding, is_bigendian=0, step=data.nbytes // h,
                                               data=np.frombuffer(data.tobytes(), dtype=np.uint8))

    def compressed(self, ns: int, rgb: np.ndarray) -> Any:
        buf = io.BytesIO()
        Image.fromarray(rgb).save(buf, format="PNG")
        return self.g["sensor_msgs/msg/CompressedImage"](header=self.header(ns, OPTICAL), format="png",
                                                         data=np.frombuffer(buf.getvalue(), dtype=np.uint8))

    def info(self, ns: int, k: np.ndarray, w: int, h: int) -> Any:
        g = self.g
        roi = g["sensor_msgs/msg/RegionOfInterest"](x_offset=0, y_offset=0, height=0, width=0,
                                                    do_rectify=False)
        p = np.hstack([k, np.zeros((3, 1))]).ravel()
        fields = dict(d=np.zeros(5), k=k.ravel().copy(), r=np.eye(3).ravel(), p=p)
        if self.ros1:
            fields = {key.upper(): v for key, v in fields.items()}
        return g["sensor_msgs/msg/CameraInfo"](header=self.header(ns, OPTICAL), height=h, width=w,
                                               distortion_model="plumb_bob", binning_x=0, binning_y=0,
                                               roi=roi, **fields)

    def pose(self, ns: int, p: np.ndarray) -> Any:
        g = self.g
        pose = g["geometry_msgs/msg/Pose"](
            position=g["geometry_msgs/msg/Point"](x=p[0], y=p[1], z=p[2]),
            orientation=g["geometry_msgs/msg/Quaternion"](x=p[4], y=p[5], z=p[6], w=p[3]))
        return g["geometry_msgs/msg/PoseStamped"](header=self.header(ns, BASE), pose=pose)

    def tf(self, ns: int, parent: str, child: str, p: np.ndarray) -> Any:
        g = self.g
        tr = g["geometry_msgs/msg/Transform"](
            translation=g["geometry_msgs/msg/Vector3"](x=p[0], y=p[1], z=p[2]),
            rotation=g["geometry_msgs/msg/Quaternion"](x=p[4], y=p[5], z=p[6], w=p[3]))
        stamped = g["geometry_msgs/msg/TransformStamped"](header=self.header(ns, parent),
                                                          child_frame_id=child, transform=tr)
        return g["tf2_msgs/msg/TFMessage"](transforms=[stamped])

    def string(self, text: str) -> Any:
        return self.g["std_msgs/msg/String"](data=text)


TYPES = {"color": "sensor_msgs/msg/Image", "png": "sensor_msgs/msg/CompressedImage",
         "depth": "sensor_msgs/msg/Image", "info": "sensor_msgs/msg/CameraInfo",
         "mask": "sensor_msgs/msg/Image", "ee": "geometry_msgs/msg/PoseStamped",
         "tf": "tf2_msgs/msg/TFMessage", "tf_static": "tf2_msgs/msg/TFMessage",
         "command": "std_msgs/msg/String"}
TOPICS = {"color": "/camera/color/image_raw", "png": "/camera/color/image_raw/compressed",
          "depth": "/camera/aligned_depth_to_color/image_raw", "info": "/camera/color/camera_info",
          "mask": "/keylfd/self_mask", "ee": "/keylfd/ee_pose", "tf": "/tf", "tf_static": "/tf_static",
          "command": "/keylfd/command"}


def messages(
    rec: Recording, msgs: Msgs, style: Style, skip: tuple[str, ...] = ()
) -> list[tuple[int, str, Any]]:
    """(time ns, kind, message) of the whole recording; ``skip`` leaves kinds out (malformed bags)."""
    out: list[tuple[int, str, Any]] = []
    cam = poses.pose_from_matrix(rec.camera_pose)
    out.append((START_NS, "tf_static", msgs.tf(START_NS, BASE, OPTICAL, cam)))
    for t, text in rec.commands:
        out.append((t, "command", msgs.string(text)))
    for t, p in rec.ee:
        out.append((t, "tf", msgs.tf(t, BASE, TOOL, p)) if style.ee == "tf" else (t, "ee", msgs.pose(t, p)))
    for t, cap in rec.frames:
        h, w = cap.depth.shape
        if style.color == "png":
            out.append((t, "png", msgs.compressed(t, cap.rgb)))
        else:
            rgb = cap.rgb if style.color == "rgb8" else cap.rgb[..., ::-1]
            out.append((t, "color", msgs.image(t, rgb, style.color)))
        if style.depth == "32FC1":
            out.append((t, "depth", msgs.image(t, cap.depth.astype(np.float32), "32FC1")))
        else:
            mm = np.where(np.isfinite(cap.depth), np.round(cap.depth * 1000.0), 0).astype(np.uint16)
            out.append((t, "depth", msgs.image(t, mm, "16UC1")))
        out.append((t, "info", msgs.info(t, cap.intrinsics, w, h)))
        if style.mask:
            out.append((t, "mask", msgs.image(t, cap.cloud.self_mask.astype(np.uint8) * 255, "mono8")))
    out = [row for row in out if row[1] not in skip]
    out.sort(key=lambda r: r[0])
    return out


def write_bag(rec: Recording, path: Path, fmt: str, style: Style = Style(), skip: tuple[str, ...] = (),
              rows: list[tuple[int, str, Any]] | None = None) -> Path:
    """Write ``rec`` as a ``fmt`` bag ("ros1", "sqlite3" or "mcap") at ``path``; returns what to import."""
    from rosbags.rosbag1 import Writer as Writer1
    from rosbags.rosbag2 import StoragePlugin, Writer as Writer2
    from rosbags.typesys import Stores, get_types_from_msg, get_typestore

    ros1 = fmt == "ros1"
    ts = get_typestore(Stores.ROS1_NOETIC if ros1 else Stores.ROS2_HUMBLE)
    if ros1:  # rosbags' Noetic store lacks tf2_msgs; its definition is one line
        ts.register(get_types_from_msg("geometry_msgs/TransformStamped[] transforms",
                                       "tf2_msgs/msg/TFMessage"))
    rows = messages(rec, Msgs(ts, ros1), style, skip) if rows is None else rows
    if ros1:
        writer = Writer1(path)
    else:
        plugin = StoragePlugin.MCAP if fmt == "mcap" else StoragePlugin.SQLITE3
        writer = Writer2(path, version=Writer2.VERSION_LATEST, storage_plugin=plugin)
    serialize = ts.serialize_ros1 if ros1 else ts.serialize_cdr
    with writer:
        conns = {}
        for t, kind, msg in rows:
            if kind not in conns:
                conns[kind] = writer.add_connection(TOPICS[kind], TYPES[kind], typestore=ts)
            writer.write(conns[kind], t, serialize(msg, TYPES[kind]))
    return path


# -- the live session every ROS test starts from ------------------------------------------------------

Q = "0.1305 0 0.9914 0"  # fingers down, pitched 15 deg towards the box's front (as test_teach_frontend)


def kinesthetic(dy: float) -> list[str]:
    """Behind the lid, (unmarked) down under it, over it pushing it, on it: three keyframes.

    The arm is guided between them.
    """
    path = [(-0.28, 0.375, "start here"), (-0.26, 0.125, None), (-0.08, 0.185, "go here"),
            (0.06, 0.135, "end here")]
    lines = ["close your hand", "release your arm"]
    for x, z, mark in path:
        lines += [f"move {x} {dy} {z} {Q}"] + ([mark] if mark else [])
    return lines + ["hold your arm", "reset"]


SCRIPT = (["let's begin the experiment", "let's learn a new skill"] + kinesthetic(0.0) + kinesthetic(0.01)
          + ["watch me do it", "start here", "lid 45", "go here", "lid 0", "end here", "learn"])


NEAR = np.array([*layout.OBJECT_CENTRE_XY, layout.TABLE_TOP_Z])  # where `keylfd teach` expects the object


@functools.cache
def live_session() -> tuple[Recording, Any, Path]:
    """Run SCRIPT live on the simulator (once per test process): the recording, the DemoSet, the store."""
    from keylfd.teach.frontends.simulation import SimulatedWorld
    from keylfd.teach.frontends.terminal import ACTIONS, Frontend
    from keylfd.teach.session import Session
    from keylfd.teach.store import Store

    sim = SimulatedWorld("close_box", seed=0, pose=1)
    rec = Recorder(sim)
    tmp = Path(tempfile.mkdtemp(prefix="keylfd-live-"))
    atexit.register(shutil.rmtree, tmp, True)
    db = tmp / "live.sqlite"
    store = Store(db)
    session = Session(rec, rec, store, teacher="ann", skills=("close_box",), near=NEAR, clock=rec.seconds,
                      learner=lambda demos: None, early_stop=False)
    front = Frontend(session, sim, out=io.StringIO())
    try:
        for line in SCRIPT:
            if line.split()[0] in ACTIONS:
                front.run_line(line)
                rec.between()
            else:
                rec.command(line)
                before = len(store.events())
                front.run_line(line)
                assert store.events()[before]["ok"], store.events()[before]["message"]
        demos = store.to_demoset(teacher="ann", skill="close_box")
    finally:
        session.close()
        store.close()
        sim.world.close()
    assert [d.n_keyframes for d in demos] == [3, 3, 3]
    return rec.rec, demos, db
