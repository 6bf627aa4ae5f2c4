"""Sub-command ``keylfd import`` (ROS bags -> session store); ``sessions export --format bag`` is in teach.

Nothing here imports ``rosbags`` until a command runs, so ``keylfd --help`` works without the
``ros`` extra, and a missing extra is one line naming it.
"""

from __future__ import annotations

import argparse
from typing import Any

import numpy as np

from keylfd.errors import DataError


def _import(args: argparse.Namespace) -> int:
    from keylfd.data.container import write_container
    from keylfd.ros.importer import ImportOptions, Topics, import_bags

    if args.output is None and args.observations is None:
        raise DataError("import: give -o SESSION.sqlite (the session store) and/or --observations FILE.npz")
    topics = Topics(ee_pose=args.ee_topic, color=args.color_topic, depth=args.depth_topic,
                    camera_info=args.info_topic, command=args.command_topic, self_mask=args.mask_topic)
    options = ImportOptions(
        topics=topics, tolerance=args.tolerance, ee_frame=args.ee_frame, base_frame=args.base_frame,
        camera_frame=args.camera_frame,
        camera_pose=None if args.camera_pose is None else np.array(args.camera_pose),
        keyframes_at=args.keyframes_at, goal_only=args.goal_only,
        near=None if args.near is None else np.array(args.near), stamps=args.stamps)
    report = import_bags(args.bags, args.output, teacher=args.teacher, skill=args.skill, options=options,
                         progress=True)
    if args.observations is not None:
        if len(report.goals) != 1:
            raise DataError(f"--observations: the recording holds {len(report.goals)} demonstrations, "
                            "expected one (an execution: use --keyframes-at)")
        write_container(args.observations, "keylfd.observations", 1, {"source": [str(b) for b in args.bags]},
                        {"observations": report.goals[0], "object_pose": report.object_poses[0]})
    where = ""
    if args.output:
        where = f" into {args.output} (demonstrations {', '.join(map(str, report.demo_ids))})"
    print(f"imported {len(report.goals)} demonstrations, {report.n_keyframes} keyframes from "
                  f"{report.source}{where}")
    for i, pose in enumerate(report.object_poses):
        print(f"  demonstration {i + 1}: {len(report.goals[i])} keyframes, object pose (robot frame) "
                      + " ".join(f"{v:.4f}" for v in pose))
    if report.skipped:
        print(f"not replayed (a recording cannot act): {', '.join(report.skipped)}")
    if args.observations is not None:
        print(f"wrote {len(report.goals[0])} goal observations to {args.observations}")
    return 0


def register(subparsers: Any) -> None:
    """Add ``import``."""
    p = subparsers.add_parser(
        "import", help="import ROS bags of a real robot and camera as demonstrations (extra 'ros')",
        description="Replay ROS 1 .bag files or a ROS 2 bag (sqlite3 or mcap) through a teaching session: "
                    "the recorded commands (Table 1 phrases on --command-topic) or --keyframes-at mark "
                    "keyframes; at each, the frames nearest in time go through the same perception and "
                    "session store as 'keylfd teach'.  All or nothing: on any error the store is left as it "
                    "was.")
    p.add_argument("bags", nargs="+", metavar="BAG", help="ROS 1 .bag file(s) or one ROS 2 bag directory")
    p.add_argument("-o", "--output", metavar="SESSION", help="session store to add the demonstrations to")
    p.add_argument("--teacher", required=True, help="the teacher's name")
    p.add_argument("--skill", required=True, help="the skill demonstrated")
    p.add_argument("--observations", metavar="FILE.npz",
                   help="also write the goal keyframes ('observations', for 'keylfd monitor') and the object "
                        "pose ('object_pose', for 'keylfd plan') of the (one) demonstration")
    p.add_argument("--ee-topic", default="/keylfd/ee_pose", help="end-effector PoseStamped in the base frame")
    p.add_argument("--ee-frame",
                   help="look the end-effector up in /tf as this frame instead (needs --base-frame)")
    p.add_argument("--base-frame", help="the robot (base) frame (default: the ee poses' frame_id)")
    p.add_argument("--color-topic", default="/camera/color/image_raw",
                   help="Image (rgb8, bgr8) or CompressedImage")
    p.add_argument("--depth-topic", default="/camera/aligned_depth_to_color/image_raw",
                   help="Image 16UC1 (mm) or 32FC1 (m), aligned to colour")
    p.add_argument("--info-topic", default="/camera/color/camera_info", help="the colour camera's CameraInfo")
    p.add_argument("--mask-topic", help="mono8 Image of the robot's own pixels (a self-filter), if recorded")
    p.add_argument("--camera-frame",
                   help="the camera's optical frame in /tf_static (default: the images' frame_id)")
    p.add_argument("--camera-pose", type=float, nargs=7, metavar=("X", "Y", "Z", "QW", "QX", "QY", "QZ"),
                   help="fixed optical-frame pose in the base frame instead of /tf_static")
    p.add_argument("--command-topic", default="/keylfd/command", help="std_msgs/String teaching commands")
    p.add_argument("--keyframes-at", type=float, nargs="+", metavar="T",
                   help="keyframe times (s from the bag's start) of one demonstration, "
                        "for a bag without commands")
    p.add_argument("--goal-only", action="store_true", help="with --keyframes-at: a goal-only demonstration")
    p.add_argument("--near", type=float, nargs=3, metavar=("X", "Y", "Z"),
                   help="where the object is expected (base frame) at a demonstration's first keyframe")
    p.add_argument("--tolerance", type=float, default=0.1,
                   help="largest gap in s between a keyframe and a frame or pose used (default 0.1)")
    p.add_argument("--stamps", choices=("header", "bag"), default="header",
                   help="message times: header stamps (default) or the recorder's log times")
    p.set_defaults(func=_import)
