"""Helpers shared by the web teaching UI tests: waiting, and reading the World between refresh ticks."""

from __future__ import annotations

import time

import numpy as np


def wait(predicate, what: str, timeout: float = 60.0):
    t0 = time.monotonic()
    while time.monotonic() - t0 < timeout:
        value = predicate()
        if value:
            return value
        time.sleep(0.05)
    raise AssertionError(f"timed out waiting for {what}")


def ee(app) -> np.ndarray:
    with app.lock:
        return app.world.ee_pose()


def box(app) -> np.ndarray:
    with app.lock:
        return app.world.scene.box_pose(app.world)


def lid(app) -> float:
    with app.lock:
        return app.world.scene.lid_angle_deg(app.world)
