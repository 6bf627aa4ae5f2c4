"""``keylfd sim``: render a scene, run a scripted expert, replay a trajectory file.

``keylfd sim render --skill close_box --pose 2 -o scene.png``
    The overhead camera's colour image and a false-colour depth image, side by side.
``keylfd sim expert --skill pour --pose 1 [--json]``
    Run the scripted expert (:mod:`keylfd.sim.expert`) and print the outcome.
``keylfd sim replay --skill close_box --pose 1 TRAJ.csv [--json]``
    Execute a trajectory CSV (``keylfd.execution.trajectory`` format) and print the
    outcome and the tracking report.  An object-frame file is placed by the
    scene's **true** object pose by default (``--object-pose true``), or by the
    pose that :func:`keylfd.perception.perceive` measures in a camera capture
    (``--object-pose perceived``, what a real robot has; note that perception's
    box yaw is only defined up to a half turn, so it can differ from the scene's
    own x-axis by 180 deg).

The gripper is closed for ``touch`` and ``close_box`` and left open (holding
the cup) for ``pour``, as the experts do.  The exit status is 0 whether or not
the skill succeeded; user errors exit with 2 (see :mod:`keylfd.cli`).
"""

from __future__ import annotations

import argparse
import json
import os
from dataclasses import asdict, replace
from pathlib import Path
from typing import Any

import numpy as np

from keylfd.ranges import float_arg, int_arg, seed_arg

SKILLS = ("touch", "close_box", "pour")
POSES = (1, 2, 3)


def register(sub: argparse._SubParsersAction) -> None:
    sim = sub.add_parser("sim", help="the MuJoCo simulation: render scenes, run experts, replay trajectories",
                         description="Simulated skills (touch, close_box, pour) in three object poses each.")
    cmds = sim.add_subparsers(dest="sim_command", metavar="SIM_COMMAND", required=True)

    def common(p: argparse.ArgumentParser) -> None:
        p.add_argument("--skill", choices=SKILLS, required=True, help="scene to build")
        p.add_argument("--pose", type=int, choices=POSES, default=1, help="object pose 1, 2 or 3 (default 1)")
        p.add_argument("--seed", type=seed_arg, default=0,
                       help="seed of the pose jitter and the camera noise, 0..2**32-1 (default 0)")
        p.add_argument("--beans", type=int_arg(1, 64), default=None,
                       help="number of beans for pour, 1..64 (default 48)")

    p = cmds.add_parser("render", help="write the overhead camera's RGB and false-colour depth as one PNG")
    common(p)
    p.add_argument("-o", "--output", required=True, help="PNG file to write (RGB left, depth right)")
    p.set_defaults(func=cmd_render)

    p = cmds.add_parser("expert", help="run the scripted expert and print the outcome")
    common(p)
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.set_defaults(func=cmd_expert)

    p = cmds.add_parser("replay", help="execute a trajectory CSV and print outcome and tracking report")
    common(p)
    p.add_argument("trajectory", help="CSV: '# frame: robot|object', header t,x,y,z,qw,qx,qy,qz")
    p.add_argument("--object-pose", choices=("true", "perceived"), default="true",
                   help="what places an object-frame trajectory (default: the scene's true pose)")
    p.add_argument("--settle", type=float_arg(0.0, 600.0), default=1.0,
                   help="seconds to hold still before judging, 0..600 (default 1)")
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.set_defaults(func=cmd_replay)


def _world(args: argparse.Namespace, camera: bool):
    if camera and "MUJOCO_GL" not in os.environ and not os.environ.get("DISPLAY"):
        os.environ["MUJOCO_GL"] = "egl"  # headless rendering; must precede the first mujoco import
    from keylfd.sim.scenes import make_scene
    from keylfd.sim.world import World

    options: dict[str, Any] = {}
    if args.beans is not None:
        if args.skill != "pour":
            from keylfd.errors import DataError

            raise DataError(f"--beans: only the pour scene has beans, not {args.skill!r}")
        options["n_beans"] = args.beans
    return World(make_scene(args.skill, args.pose, **options), seed=args.seed, camera=camera)


def cmd_render(args: argparse.Namespace) -> int:
    from PIL import Image

    world = _world(args, camera=True)
    try:
        cap = world.capture()
    finally:
        world.close()
    picture = np.concatenate([cap.rgb, false_colour(cap.depth)], axis=1)
    out = Path(args.output)
    try:
        Image.fromarray(picture).save(out, format="PNG")
    except OSError as err:
        from keylfd.errors import DataError

        raise DataError(f"{out}: cannot write the picture: {err.strerror or err}") from None
    valid = np.isfinite(cap.depth)
    print(f"wrote {out} ({picture.shape[1]} x {picture.shape[0]}: RGB | depth "
          f"{np.nanmin(cap.depth):.3f}..{np.nanmax(cap.depth):.3f} m, {valid.mean():.1%} valid)")
    return 0


def cmd_expert(args: argparse.Namespace) -> int:
    from keylfd.sim.expert import run_expert

    world = _world(args, camera=False)
    run = run_expert(world)
    _print_result(args, world, run.outcome, run.report)
    return 0


def cmd_replay(args: argparse.Namespace) -> int:
    from keylfd.sim.expert import prepare_hand, settle
    from keylfd.execution.trajectory import Trajectory

    from keylfd.execution.limits import check_motion

    traj = Trajectory.read_csv(args.trajectory)
    if traj.frame == "robot":  # an object-frame file is checked once placed, below
        check_motion(traj, where=args.trajectory)
    world = _world(args, camera=args.object_pose == "perceived")
    try:
        placed_by = None
        if traj.frame == "object":
            object_pose = world.object_pose() if args.object_pose == "true" else _perceived_pose(world)
            traj = traj.in_robot_frame(object_pose)
            placed_by = [float(v) for v in object_pose]
            check_motion(traj, world.motion_limits, where=f"{args.trajectory} (placed)")
        prepare_hand(world)
        full = with_approach(traj, world.ee_pose())
        report = world.follow(full)
        lead = full.n_samples - traj.n_samples  # name the file's rows, not the approach's
        if report.unreachable:
            report = replace(report, unreachable=tuple(max(i - lead, 0) for i in report.unreachable))
        settle(world, args.settle)
        placement = {"object_pose": placed_by, "pose_source": args.object_pose}
        _print_result(args, world, world.outcome(), report, placement)
    finally:
        world.close()
    return 0


def with_approach(traj, start: np.ndarray):
    """``traj`` (robot frame) preceded by a quintic segment from ``start`` (7,) to its first pose.

    The World checks a trajectory's reachability sample by sample from where the
    arm is; a dense approach segment is checked (and tracked) like the rest.
    """
    from keylfd.execution import poses
    from keylfd.execution.trajectory import Trajectory, spline

    first = traj.poses()[0]
    dp, da = poses.pose_error(start, first)
    if dp < 1e-3 and da < np.radians(0.5):
        return traj
    lead = spline(np.stack([start, first]), v_avg=0.15, dt=0.01, angular_speed=1.0)
    n = lead.n_samples - 1
    times = np.concatenate([lead.times[:-1], lead.times[-1] + traj.times - traj.times[0]])
    positions = np.concatenate([lead.positions[:-1], traj.positions])
    quats = poses.align_quaternion_signs(np.concatenate([lead.quaternions[:-1], traj.quaternions]))
    return Trajectory(times, positions, quats, np.asarray(traj.keyframe_index) + n, "robot")


def _perceived_pose(world) -> np.ndarray:
    from keylfd.perception import perceive

    return perceive(world.capture().cloud, near=world.object_pose()[:3]).box_pose


def _print_result(
    args: argparse.Namespace, world, outcome, report, extra: dict[str, Any] | None = None
) -> None:
    tracking = {k: v for k, v in asdict(report).items() if k != "observations"}
    tracking["unreachable"] = list(tracking["unreachable"])
    if args.json:
        out = {"skill": args.skill, "pose": args.pose, "seed": args.seed, **outcome.to_dict(),
               "quantities": {k: float(v) for k, v in outcome.quantities.items()}, "tracking": tracking,
               "sim_time": world.time}
        out.update(extra or {})
        print(json.dumps(out, sort_keys=True))
        return
    print(f"{args.skill} pose {args.pose} seed {args.seed}: {'SUCCESS' if outcome.success else 'FAILURE'} "
          f"- {outcome.reason}")
    for k, v in outcome.quantities.items():
        print(f"  {k:<20} {v:.4g}")
    if not report.executed:
        print(f"  trajectory NOT executed: {len(report.unreachable)} unreachable poses "
              f"(first sample {report.unreachable[0] if report.unreachable else '?'})")
    print(f"  tracking: max position error {1000 * report.max_position_error:.1f} mm, max orientation error "
          f"{np.degrees(report.max_orientation_error):.2f} deg, {report.duration:.2f} s")


#: Anchor colours of the depth colour map (near -> far), roughly "turbo".
_ANCHORS = np.array([[48, 18, 59], [70, 134, 251], [27, 229, 181], [164, 252, 60], [251, 185, 56],
                     [228, 70, 10], [122, 4, 3]], dtype=float)


def false_colour(depth: np.ndarray, near: float | None = None, far: float | None = None) -> np.ndarray:
    """RGB picture, shape (H, W, 3) uint8, of a depth image (H, W) in metres; missing depth is black.

    Depths from ``near`` to ``far`` run through the colour map; default: from
    0.5 m above the table top to just beyond it, as the overhead camera sees
    them (everything on the table spans the map, the floor saturates).
    """
    from keylfd.sim import layout

    table = float(layout.CAMERA_POSITION[2] - layout.TABLE_TOP_Z)
    near = table - 0.5 if near is None else float(near)
    far = table + 0.02 if far is None else float(far)
    d = np.asarray(depth, dtype=float)
    out = np.zeros(d.shape + (3,), dtype=np.uint8)
    valid = np.isfinite(d) & (d > 0)
    if not valid.any():
        return out
    t = np.clip((d[valid] - near) / max(far - near, 1e-9), 0.0, 1.0) * (len(_ANCHORS) - 1)
    i = np.minimum(t.astype(int), len(_ANCHORS) - 2)
    f = (t - i)[:, None]
    out[valid] = np.round(_ANCHORS[i] * (1 - f) + _ANCHORS[i + 1] * f).astype(np.uint8)
    return out
