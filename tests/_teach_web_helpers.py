"""Helpers shared by the web teaching UI tests: waiting, and reading the World between refresh ticks."""

from __future__ import annotations

import time

import numpy as np

#: Seconds any wait of the web tests allows: a loaded machine may be many times slower than an idle one,
#: so only a hang should reach it (the suite-wide pytest-timeout, pyproject.toml, is the last resort).
WAIT = 300.0


def wait(predicate, what: str, timeout: float = WAIT):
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
