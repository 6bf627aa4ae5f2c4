"""Benchmark of ``keylfd import``: keyframes per second from 640 x 480 RGB-D bags (target >= 10).

A recording like a real one: colour (rgb8) and aligned depth (16UC1) at ``--rate`` Hz with their
CameraInfo, the end-effector pose at 30 Hz, the camera in /tf_static and one teaching command per
keyframe (3-keyframe kinesthetic demonstrations, keyframes 1 s apart and off the frame grid, as a
teacher's voice is).  The frames are rendered once by the simulator (close_box scene, the lid at a
few angles) and repeated; the bag is written by rosbags' own writers in each format.  The time
measured is the whole import: reading every message of the bag, choosing the frames nearest each
keyframe, back-projection, perception, the session and the store commit.  Perception's own share
is the CPU time of the ``perceive`` calls.  On a shared machine the CPU-time rate (keyframes per
CPU second of this process) is the figure that does not depend on what else runs.

    MUJOCO_GL=egl python benchmarks/bench_import.py [--keyframes 21] [--rate 6] [--spacing 1] [--repeats 2]
"""

from __future__ import annotations

import argparse
import os
import platform
import shutil
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
from rich.console import Console
from rich.table import Table

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))  # the tests' bag writer
from _ros_bags import NEAR, START_NS, Recording, Style, write_bag

from keylfd.perception import perceive
from keylfd.ros.importer import ImportOptions, import_bags


def recording(n_keyframes: int, rate: float, spacing: float = 1.0, seed: int = 0) -> Recording:
    from keylfd.sim.scenes import make_scene
    from keylfd.sim.world import World
    from keylfd.teach.frontends.simulation import set_lid

    world = World(make_scene("close_box", 1, seed=seed), seed=seed)
    captures = []
    for angle in (100.0, 70.0, 40.0, 0.0):
        set_lid(world, angle)
        captures.append(world.capture())
    ee = world.ee_pose()
    world.close()
    rec = Recording(camera_pose=captures[0].camera_pose)
    rec.commands += [(START_NS, "let's begin the experiment"),
                     (START_NS + 1_000_000, "let's learn a new skill")]
    n_keyframes -= n_keyframes % 3
    span = n_keyframes * spacing + 1.0
    for j in range(int(span * rate)):
        t = START_NS + int(j / rate * 1e9)
        rec.frames.append((t, captures[j % len(captures)]))
    for j in range(int(span * 30)):
        rec.ee.append((START_NS + int(j / 30 * 1e9), ee))
    for k in range(n_keyframes):
        t = START_NS + int((k * spacing + 0.54) * 1e9)  # off the frame grid
        rec.commands.append((t, ("start here", "go here", "end here")[k % 3]))
    return rec


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--keyframes", type=int, default=21)
    parser.add_argument("--rate", type=float, default=6.0, help="camera frame rate in the bag (Hz)")
    parser.add_argument("--spacing", type=float, default=1.0, help="seconds between keyframes")
    parser.add_argument("--formats", nargs="+", default=["ros1", "sqlite3", "mcap"],
                        choices=("ros1", "sqlite3", "mcap"))
    parser.add_argument("--repeats", type=int, default=2)
    args = parser.parse_args()
    console = Console(width=140)
    rec = recording(args.keyframes, args.rate, args.spacing)
    n_kf = sum(1 for _, c in rec.commands if c in ("start here", "go here", "end here"))
    table = Table("format", "bag size", "frames", "keyframes", "import (median)", "keyframes / s",
                  "keyframes / CPU s", "CPU per keyframe (perception)",
                  title=f"keylfd import, 640 x 480 RGB-D at {args.rate:g} Hz, "
                        f"keyframes {args.spacing:g} s apart")
    tmp = Path(tempfile.mkdtemp(prefix="bench-import-"))
    try:
        for fmt in args.formats:
            bag = write_bag(rec, tmp / f"rec.{'bag' if fmt == 'ros1' else fmt}", fmt,
                            Style(depth="16UC1", mask=False))
            size = sum(p.stat().st_size for p in ([bag] if bag.is_file() else bag.rglob("*")))
            walls, cpus, shares = [], [], []
            for r in range(args.repeats):
                spent = [0.0]

                def timed(cloud, near=None):
                    t0 = time.process_time()
                    try:
                        return perceive(cloud, near=near)
                    finally:
                        spent[0] += time.process_time() - t0

                db = tmp / f"{fmt}-{r}.sqlite"
                t0, c0 = time.perf_counter(), time.process_time()
                report = import_bags([bag], db, teacher="bench", skill="close_box",
                                     options=ImportOptions(near=NEAR), perceive=timed)
                walls.append(time.perf_counter() - t0)
                cpus.append(time.process_time() - c0)
                shares.append(spent[0] / report.n_keyframes)
                assert report.n_keyframes == n_kf
            shutil.rmtree(bag, ignore_errors=True) if bag.is_dir() else bag.unlink()
            wall = float(np.median(walls))
            table.add_row(fmt, f"{size / 1e6:.0f} MB", str(len(rec.frames)), str(n_kf), f"{wall:.2f} s",
                          f"[bold]{n_kf / wall:.1f}[/bold]", f"{n_kf / float(np.median(cpus)):.1f}",
                          f"{1000 * float(np.median(cpus)) / n_kf:.0f} ms "
                          f"({1000 * float(np.median(shares)):.0f} ms)")
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    console.print(table)
    load = ", ".join(f"{v:.1f}" for v in os.getloadavg())
    console.print(f"{time.strftime('%Y-%m-%d %H:%M UTC', time.gmtime())}, {platform.machine()}, "
                  f"{os.cpu_count()} cores, load average {load}, Python {platform.python_version()}, "
                  f"numpy {np.__version__}")


if __name__ == "__main__":
    main()
