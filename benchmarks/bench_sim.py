"""Speed of the simulated scenes (run by hand; prints figures, asserts nothing).

    MUJOCO_GL=egl python benchmarks/bench_sim.py [--repeats 3]

Targets (one core): close_box >= 5x real time and pour with all beans >= 2x
real time while the arm tracks the expert's trajectory; one 640 x 480 RGB-D
capture <= 50 ms.  Real-time factors are given per CPU second of this process
(``time.process_time``, robust to other processes on the machine) and per
wall-clock second.
"""

from __future__ import annotations

import argparse
import os
import time

os.environ.setdefault("MUJOCO_GL", "egl")

import numpy as np

from keylfd.sim import expert
from keylfd.sim.scenes import make_scene
from keylfd.sim.world import World


def expert_rtf(skill: str, pose: int, seed: int, **options) -> dict[str, float]:
    """Real-time factor of one expert run (IK checks, tracking, settling), excluding the model build."""
    world = World(make_scene(skill, pose), seed=seed, camera=False)
    cpu, wall = time.process_time(), time.perf_counter()
    run = expert.run_expert(world, **options)
    cpu, wall = time.process_time() - cpu, time.perf_counter() - wall
    return {"sim_s": world.time, "rtf_cpu": world.time / cpu, "rtf_wall": world.time / wall,
            "success": float(run.outcome.success), "max_ncon": float(world.data.ncon)}


def capture_ms(skill: str = "close_box", repeats: int = 20) -> dict[str, float]:
    """Milliseconds per noisy 640 x 480 RGB-D capture with its organized cloud (first one excluded)."""
    world = World(make_scene(skill, 1), seed=0, camera=True)
    try:
        world.capture()
        cpu, wall = time.process_time(), time.perf_counter()
        for _ in range(repeats):
            world.capture()
        return {"capture_ms_wall": 1e3 * (time.perf_counter() - wall) / repeats,
                "capture_ms_cpu": 1e3 * (time.process_time() - cpu) / repeats}
    finally:
        world.close()


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=3, help="expert runs per case (different seeds)")
    args = ap.parse_args()
    cases = [
        ("touch", 1, {}, "touch expert"),
        ("close_box", 1, {}, "close_box expert (target >= 5x)"),
        ("close_box", 2, {"clearance": False}, "close_box, no clearance (box pushed)"),
        ("pour", 1, {}, "pour expert, 48 beans (target >= 2x)"),
        ("pour", 2, {"tilt_deg": 30.0}, "pour tilted 30 deg: beans stay in the cup (worst case)"),
    ]
    print(f"{'case':<56} {'sim s':>6} {'RTF cpu':>8} {'RTF wall':>9} {'success':>8}")
    for skill, pose, options, label in cases:
        rows = [expert_rtf(skill, pose, seed, **options) for seed in range(args.repeats)]
        med = {k: float(np.median([r[k] for r in rows])) for k in rows[0]}
        ok = sum(r["success"] for r in rows)
        print(f"{label:<56} {med['sim_s']:6.1f} {med['rtf_cpu']:7.1f}x {med['rtf_wall']:8.1f}x "
              f"{ok:>5.0f}/{len(rows)}")
    cap = capture_ms()
    print(f"{'640x480 RGB-D capture + cloud (target <= 50 ms)':<56} {cap['capture_ms_wall']:6.1f} ms wall, "
          f"{cap['capture_ms_cpu']:.1f} ms cpu")


if __name__ == "__main__":
    main()
