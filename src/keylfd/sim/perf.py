"""Speed figures of the simulation, for ``benchmarks/bench_sim.py`` (no timing assertions in tests).

Run directly: ``MUJOCO_GL=egl python -m keylfd.sim.perf``.
"""

from __future__ import annotations

import time
from types import SimpleNamespace

import numpy as np

from keylfd.sim.world import World


def circle_trajectory(
    world: World, duration: float = 4.0, radius: float = 0.1, height: float = 0.2
) -> SimpleNamespace:
    """A horizontal circle above the table with the hand pointing down (a robot-frame trajectory)."""
    t = np.linspace(0.0, duration, int(duration * 20) + 1)
    phase = 2 * np.pi * t / duration
    pos = np.stack([0.5 + radius * np.cos(phase), radius * np.sin(phase), np.full_like(t, height)], axis=1)
    quat = np.repeat(world.ee_pose()[None, 3:], len(t), axis=0)
    ends = np.array([0, len(t) - 1])
    return SimpleNamespace(times=t, positions=pos, quaternions=quat, keyframe_index=ends, frame="robot")


def arm_tracking_rtf(duration: float = 4.0) -> dict[str, float]:
    """Real-time factor (simulated s per wall-clock s, one core) of tracking a circle with the bare arm.

    Includes the IK reachability check of all samples and the approach move.
    """
    world = World(camera=False)
    traj = circle_trajectory(world, duration)
    t_sim, t0 = world.time, time.perf_counter()
    report = world.follow(traj)
    wall = time.perf_counter() - t0
    return {
        "sim_seconds": world.time - t_sim,
        "wall_seconds": wall,
        "real_time_factor": (world.time - t_sim) / wall,
        "max_position_error_mm": 1e3 * report.max_position_error,
        "max_orientation_error_deg": float(np.degrees(report.max_orientation_error)),
    }


def capture_ms(repeats: int = 20) -> dict[str, float]:
    """Milliseconds per exact render (RGB + depth, 640 x 480) and per full noisy capture with its cloud."""
    world = World(camera=True)
    cam = world.camera
    cam.render()
    t0 = time.perf_counter()
    for _ in range(repeats):
        cam.render()
    render = (time.perf_counter() - t0) / repeats
    t0 = time.perf_counter()
    for _ in range(repeats):
        world.capture()
    capture = (time.perf_counter() - t0) / repeats
    world.close()
    return {"render_rgb_depth_ms": 1e3 * render, "capture_with_noise_and_cloud_ms": 1e3 * capture}


if __name__ == "__main__":
    for name, value in {**arm_tracking_rtf(), **capture_ms()}.items():
        print(f"{name:36s} {value:10.3f}")
