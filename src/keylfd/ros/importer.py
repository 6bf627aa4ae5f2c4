"""``keylfd import``: a recording of a real robot and camera -> demonstrations in a session store.

The recording is replayed through :class:`keylfd.teach.session.Session` exactly as a live
teaching session runs: every recorded command (or, with ``keyframes_at``, the commands of one
demonstration at those times) goes to ``Session.handle`` at its time, with a bag-backed robot
(:class:`~keylfd.ros.robot.BagRobot`) and camera (:class:`~keylfd.ros.camera.BagCamera`)
serving the frames nearest that time, the same perception and the same keyframe capture.
"learn" and "try it" are not replayed (a recording cannot act).  A keyframe is taken at its
command's time; for "close / open your hand" a live session takes it after the gripper has moved,
a recording at the moment the command was given.

All or nothing: the session runs into an in-memory store; only when the whole recording went
through are its demonstrations copied into the target store, in one transaction
(:meth:`keylfd.teach.store.Store.absorb`).  Any problem -- a missing topic, an unknown encoding,
no CameraInfo, a keyframe without a frame within the tolerance, a command the session refuses,
a demonstration without "end here", a truncated or foreign file -- is one :class:`BagError`
and leaves the target store as it was.

Inputs
------
Images (the default topics follow the RealSense ROS wrapper), or, when the bag has no colour
topic but ``/keylfd/goal``, the percepts of a bag written by :mod:`keylfd.ros.exporter`
(goal vector, object box and points per keyframe, replayed instead of perceived).
"""

from __future__ import annotations

import contextlib
import logging
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np

from keylfd.execution import poses
from keylfd.errors import InvalidChoiceError
from keylfd.ros import BagError, messages as m
from keylfd.ros.bag import Bag, Decode, Stream
from keylfd.ros.camera import BagCamera, RecordedPercepts
from keylfd.ros.robot import BagRobot, EePoses, Playhead
from keylfd.ros.tf import TfTree
from keylfd.teach.phrases import Command, parse_command

NOT_REPLAYED = (Command.LEARN, Command.TRY)


@dataclass(frozen=True)
class Topics:
    """Topic names (each a ``keylfd import`` option)."""

    ee_pose: str = "/keylfd/ee_pose"
    color: str = "/camera/color/image_raw"
    depth: str = "/camera/aligned_depth_to_color/image_raw"
    camera_info: str = "/camera/color/camera_info"
    command: str = "/keylfd/command"
    tf: str = "/tf"
    tf_static: str = "/tf_static"
    self_mask: str | None = None
    goal: str = "/keylfd/goal"
    object_pose: str = "/keylfd/object_pose"
    object_size: str = "/keylfd/object_size"
    object_points: str = "/keylfd/object_points"


@dataclass(frozen=True)
class ImportOptions:
    """How to read a recording.

    Parameters
    ----------
    topics : Topics
    tolerance : float
        Largest gap in seconds between a keyframe and a frame (or pose) used for it.
    ee_frame, base_frame : str, optional
        Look the end-effector pose up in TF (``base_frame`` -> ``ee_frame``) instead of the pose topic.
    camera_frame : str, optional
        The camera's optical frame in TF (default: the colour image's ``frame_id``).
    camera_pose : array, shape (7,), optional
        Fixed camera pose in the base frame (OpenCV optical axes) instead of TF.
    keyframes_at : sequence of float, optional
        Keyframe times in seconds from the recording's start, for a recording without commands:
        one demonstration, "start here" at the first, "end here" at the last.
    goal_only : bool
        With ``keyframes_at``: a goal-only demonstration (an execution to monitor, a teacher showing).
    near : array, shape (3,), optional
        Where the object is expected at a demonstration's first keyframe (robot frame).
    stamps : {"header", "bag"}
        Message times: header stamps or recorder log times.
    """

    topics: Topics = field(default_factory=Topics)
    tolerance: float = 0.1
    ee_frame: str | None = None
    base_frame: str | None = None
    camera_frame: str | None = None
    camera_pose: np.ndarray | None = None
    keyframes_at: Sequence[float] | None = None
    goal_only: bool = False
    near: np.ndarray | None = None
    stamps: str = "header"


@dataclass(frozen=True)
class ImportReport:
    """What an import did.

    Attributes
    ----------
    demo_ids : tuple of int
        The new demonstrations' ids in the target store (empty without one).
    n_keyframes : int
    skipped : tuple of str
        Commands not replayed ("learn", "try it") and their times.
    source : str
        "images" or "percepts" (a bag written by the exporter).
    goals : tuple of arrays, shape (K, 43)
        Each demonstration's goal keyframes.
    object_poses : tuple of arrays, shape (7,)
        Each demonstration's object frame (the box at its first keyframe), robot frame.
    """

    demo_ids: tuple[int, ...]
    n_keyframes: int
    skipped: tuple[str, ...]
    source: str
    goals: tuple[np.ndarray, ...]
    object_poses: tuple[np.ndarray, ...]


def _timeline_topics(bag: Bag, opts: ImportOptions) -> dict[str, Stream]:
    """Pass 1 over the bag: all of the commands and the static transforms (both sparse)."""
    t = opts.topics
    want: dict[str, Decode] = {}
    if opts.keyframes_at is None:
        bag.require(t.command, m.STRING_TYPES, "keyframe commands; or give --keyframes-at")
        want[t.command] = m.string
    for topic in (t.tf_static, t.tf):
        if bag.has(topic):
            bag.require(topic, m.TF_TYPES, "transforms")
    if bag.has(t.tf_static):
        want[t.tf_static] = m.transforms
    return bag.streams(want)


def _near_topics(bag: Bag, opts: ImportOptions, times: list[int], tol: int) -> tuple[dict[str, Stream], str]:
    """Pass 2, over the parts of the bag near the command times: poses, frames or percepts nearest them."""
    t = opts.topics
    want: dict[str, Decode] = {}
    if opts.ee_frame is None and bag.has(t.ee_pose):
        bag.require(t.ee_pose, m.POSE_TYPES, "end-effector poses")
        want[t.ee_pose] = m.pose_stamped
    if not bag.has(t.color) and bag.has(t.goal):
        source = "percepts"
        for topic, types, what, decode in _percept_topics(t):
            bag.require(topic, types, what)
            want[topic] = decode
    else:
        source = "images"
        bag.require(t.color, m.COLOR_TYPES, "colour images")
        bag.require(t.depth, m.IMAGE_TYPES, "depth images aligned to colour")
        bag.require(t.camera_info, m.INFO_TYPES, "the colour camera's CameraInfo")
        want.update({t.color: m.color_image, t.depth: m.depth_image, t.camera_info: m.camera_info})
        if t.self_mask is not None:
            bag.require(t.self_mask, m.IMAGE_TYPES, "self-mask images")
            want[t.self_mask] = m.mask_image
    near = bag.nearest(want, times, reach=tol)
    if t.camera_info in want and not len(near[t.camera_info]):
        # A driver may publish (latch) CameraInfo once: look for it in the whole recording.
        near.update(bag.nearest({t.camera_info: m.camera_info}, times))
        if not len(near[t.camera_info]):
            raise BagError(f"{bag.name}: topic {t.camera_info!r} has no CameraInfo message")
    return near, source


def _percept_topics(t: Topics) -> tuple:
    return ((t.goal, m.VECTOR_TYPES, "goal vectors", m.vector),
            (t.object_pose, m.POSE_TYPES, "object poses", m.pose_stamped),
            (t.object_size, m.VECTOR3_TYPES, "object sizes", m.vector3),
            (t.object_points, m.CLOUD_TYPES, "object points", m.point_cloud))


def _commands(bag: Bag, opts: ImportOptions, small: dict[str, Stream]) -> list[tuple[int, str]]:
    if opts.keyframes_at is None:
        s = small[opts.topics.command]
        if not len(s):
            raise BagError(f"{bag.name}: topic {opts.topics.command!r} has no messages")
        return list(zip((int(t) for t in s.times), s.values))
    at = [float(t) for t in opts.keyframes_at]
    if len(at) < 2 or not all(np.isfinite(at)) or any(b <= a for a, b in zip(at, at[1:])) or at[0] < 0:
        raise BagError(
            f"--keyframes-at {at}: expected at least 2 increasing times >= 0 (seconds from the start)")
    ns = [bag.start_ns + int(round(t * 1e9)) for t in at]
    mode = Command.WATCH if opts.goal_only else Command.GUIDE
    out = [(ns[0], Command.BEGIN.phrase), (ns[0], Command.NEW_SKILL.phrase), (ns[0], mode.phrase)]
    out += [(t, (Command.START if i == 0 else Command.END if i == len(ns) - 1 else Command.GO).phrase)
            for i, t in enumerate(ns)]
    return out


def _tf(bag: Bag, opts: ImportOptions, small: dict[str, Stream], times: list[int], tol: int) -> TfTree:
    """Static transforms from pass 1; the dynamic ones near the command times (another windowed pass)."""
    static = []
    if opts.topics.tf_static in small:
        static = [e for msgs in small[opts.topics.tf_static].values for e in msgs]
    dynamic = []
    if bag.has(opts.topics.tf):
        stream = bag.streams({opts.topics.tf: m.transforms}, times, reach=tol)[opts.topics.tf]
        dynamic = [e for msgs in stream.values for e in msgs]
    def far(parent: str, child: str, t: int) -> int | None:
        gaps = [abs(st - t) for msgs in bag.stream(opts.topics.tf, m.transforms).values
                for p, c, st, _ in msgs if (p, c) == (parent, child)]
        return min(gaps, default=None)

    return TfTree(static, dynamic, reach=tol, far=far)


def _robot(bag: Bag, opts: ImportOptions, near: dict[str, Stream], tf: TfTree, playhead: Playhead,
           tol: int) -> tuple[BagRobot, str | None]:
    if opts.ee_frame is not None:
        if not opts.base_frame:
            raise BagError("--ee-frame needs --base-frame (the robot frame the pose is expressed in)")
        return BagRobot(EePoses(tf=tf, ee_frame=opts.ee_frame, base_frame=opts.base_frame), playhead, tol), \
            opts.base_frame
    topic = opts.topics.ee_pose
    if topic not in near:  # a goal-only recording needs none; a kinesthetic keyframe says so
        why = f"{bag.name}: no topic {topic!r} (end-effector poses) and no --ee-frame to look them up in /tf"
        return BagRobot(EePoses(missing=why), playhead, tol), opts.base_frame
    stream = near[topic]
    frames = {v.frame for v in stream.values}
    if len(frames) > 1:
        raise BagError(f"{bag.name}: {topic!r} poses are in several frames ({', '.join(sorted(frames))}), "
                       "expected one")
    base = opts.base_frame or (frames.pop() if frames else None)
    return BagRobot(EePoses(stream=stream), playhead, tol), base


def _camera(opts: ImportOptions, near: dict[str, Stream], source: str, tf: TfTree, base: str | None,
            playhead: Playhead, tol: int) -> tuple[Any, Callable | None]:
    """The camera (and, for a bag of percepts, the perception) serving the frames read in pass 2."""
    t = opts.topics
    if source == "percepts":
        rec = RecordedPercepts(*(near[topic] for topic, *_ in _percept_topics(t)), playhead=playhead,
                               tolerance=tol)
        return rec, rec
    cam = BagCamera(near[t.color], near[t.depth], near[t.camera_info], playhead, tol,
                    camera_pose=opts.camera_pose, tf=tf, base_frame=base, camera_frame=opts.camera_frame,
                    mask=None if t.self_mask is None else near[t.self_mask])
    return cam, None


def import_bags(paths: Sequence[str | Path], store_path: str | Path | None, *, teacher: str, skill: str,
                options: ImportOptions = ImportOptions(), perceive: Callable | None = None,
                progress: bool = False) -> ImportReport:
    """Replay a recording through a teaching session into ``store_path`` (None: only report).

    Parameters
    ----------
    paths : sequence of path
        ROS 1 ``.bag`` files or one ROS 2 bag directory.
    store_path : path or None
        The session store the demonstrations go to (created if missing).
    teacher, skill : str
    options : ImportOptions
    perceive : callable, optional
        ``perceive(cloud, near=None) -> Percept``; default :func:`keylfd.perception.perceive`,
        as ``keylfd teach`` uses.  Ignored for a bag of percepts.
    progress : bool
        Show a progress bar over the commands.

    Raises
    ------
    BagError
        See the module docstring; the store is then unchanged.
    """
    from keylfd.teach import session as session_module
    from keylfd.teach.session import Session, State
    from keylfd.teach.store import Store

    session_log = session_module.log

    if not options.tolerance > 0:
        raise BagError(f"tolerance: expected seconds > 0, got {options.tolerance}")
    if options.camera_pose is not None:
        options = replace(options, camera_pose=poses.check_pose(np.asarray(options.camera_pose, float),
                                                               "--camera-pose"))
    tol = int(round(options.tolerance * 1e9))
    with Bag(paths, stamps=options.stamps) as bag:
        small = _timeline_topics(bag, options)
        commands = _commands(bag, options, small)
        times = [t for t, _ in commands]
        playhead = Playhead(commands[0][0], bag.start_ns)
        near, source = _near_topics(bag, options, times, tol)
        tf = _tf(bag, options, small, times, tol)
        robot, base = _robot(bag, options, near, tf, playhead, tol)
        camera, recorded = _camera(options, near, source, tf, base, playhead, tol)
        staged = Store(":memory:")
        session = Session(robot, camera, staged, teacher=teacher, skills=(skill,),
                          perceive=recorded or perceive, near=options.near, clock=playhead.seconds,
                          early_stop=False)
        skipped = []
        with _quiet(session_log):
            _replay(bag, session, staged, commands, playhead, skipped, progress)
        if session.state is State.DEMONSTRATING:
            raise BagError(f"{bag.name}: the recording ends inside a demonstration (no 'end here' after "
                           f"'start here'); nothing imported")
        demos = staged.list_demos()
        if not any(d["complete"] for d in demos):
            raise BagError(f"{bag.name}: the recording holds no complete demonstration")
        imported = staged.to_demoset(teacher=teacher, skill=skill)
        goals = tuple(d.goals() for d in imported)
        objects = tuple(d.object_pose for d in imported)
    ids: tuple[int, ...] = ()
    if store_path is not None:
        with Store(store_path, recover=False) as target:
            ids = tuple(target.absorb(staged))
    staged.close()
    return ImportReport(ids, sum(len(g) for g in goals), tuple(skipped), source, goals, objects)


def _replay(bag: Bag, session: Any, staged: Any, commands: list[tuple[int, str]], playhead: Playhead,
            skipped: list[str], progress: bool) -> None:
    """Every command to ``session.handle`` at its time; the first one refused is a BagError."""
    from keylfd.teach.session import State

    for i, (t, text) in enumerate(_progress(commands, progress)):
        playhead.t = t
        where = f"{bag.name}: command {i + 1} {text!r} at {playhead.since_start()}"
        try:
            cmd = parse_command(text)
        except InvalidChoiceError:
            raise BagError(f"{where}: not one of the teaching commands "
                           f"({', '.join(c.phrase for c in Command)})") from None
        if cmd in NOT_REPLAYED:
            skipped.append(f"{text!r} at {playhead.since_start()}")
            continue
        before = len(session.keyframes)
        fb = session.handle(text)
        if not fb.ok:
            kf = f" (keyframe {before + 1} of demonstration {staged.count_demos() + 1})" \
                if session.state is State.DEMONSTRATING or cmd is Command.START else ""
            raise BagError(f"{where}{kf}: {fb.message}")


def _progress(items: list, show: bool):
    from rich.console import Console

    console = Console(stderr=True)
    if not show or not console.is_terminal:  # a log file gets no bar (nor the blank line it leaves)
        yield from items
        return
    from rich.progress import track

    yield from track(items, description="importing", transient=True, console=console)


@contextlib.contextmanager
def _quiet(logger: logging.Logger):
    """Nothing below ERROR from ``logger`` meanwhile: the session logs a refused command as a
    warning, which the import turns into its own one-line error (the only line said)."""
    level = logger.level
    logger.setLevel(logging.ERROR)
    try:
        yield
    finally:
        logger.setLevel(level)
