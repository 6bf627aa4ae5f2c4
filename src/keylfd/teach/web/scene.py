"""The web app's simulated scene: the World it shows, what the teacher holds and where the hand is guided.

:class:`LiveScene` is what the page (:mod:`~keylfd.teach.web.panel`) and the scene mirror
(:mod:`~keylfd.teach.web.mirror`) see of the simulation: the end-effector pose, whether the arm is
released, the movable bodies and hinges and their values, the bodies' poses and geometry.  Everything
MuJoCo goes through :mod:`keylfd.teach.frontends.simulation`.  A LiveScene has no lock of its own: the
app calls it with its lock held (see :mod:`~keylfd.teach.web.app`).
"""

from __future__ import annotations

import time
from typing import Any

import numpy as np

from keylfd.execution import poses
from keylfd.teach.frontends import simulation as sim

#: Seconds of simulated time the world keeps being stepped after the last interaction.
SETTLE_S = 1.5


class LiveScene:
    """The World of the current skill and pose, rebuilt on a new skill or a reset.

    Parameters
    ----------
    skill : str
        Scene name of :mod:`keylfd.sim.scenes`.
    pose : int
        Object pose (1, 2, 3) at start and after a reset without one.
    seed : int
        Seed of the first World's jitter; every reset uses the next seed.
    """

    def __init__(self, skill: str, pose: int = 1, seed: int = 0):
        self.pose, self.seed, self.n_resets = int(pose), int(seed), 0
        self.world = sim.make_world(skill, self.pose, self.seed)
        self.held = sim.Held()
        self._hand_target: np.ndarray | None = None
        self._active_until = 0.0
        self._geometry: sim.SceneGeometry | None = None

    # -- what the page and the mirror read ---------------------------------------------------
    @property
    def name(self) -> str:
        return self.world.scene.name

    @property
    def compliant(self) -> bool:
        """Whether the arm is released (the teacher can guide it)."""
        return bool(self.world.controller.compliant)

    def ee_pose(self) -> np.ndarray:
        return self.world.ee_pose()

    def free_bodies(self) -> list[sim.FreeBody]:
        return sim.free_bodies(self.world)

    def hinges(self) -> list[sim.Hinge]:
        return sim.scene_hinges(self.world)

    def body_pose(self, body: sim.FreeBody) -> np.ndarray:
        return sim.body_pose(self.world, body)

    def hinge_value(self, hinge: sim.Hinge) -> float:
        return sim.hinge_value(self.world, hinge)

    @property
    def key(self) -> int:
        """Changes when the World is rebuilt (the mirror then rebuilds its nodes)."""
        return sim.scene_key(self.world)

    def geometry(self) -> sim.SceneGeometry:
        if self._geometry is None or self._geometry.key != self.key:
            self._geometry = sim.scene_geometry(self.world)
        return self._geometry

    def body_poses(self) -> tuple[np.ndarray, np.ndarray]:
        return sim.body_poses(self.world)

    # -- rebuilding and resetting ----------------------------------------------------------------
    def replace(self, skill: str) -> None:
        """A new World for ``skill`` (the next jitter seed after :meth:`reset`); the arm keeps being
        released or held and the hand open or closed, as the teacher said to the old one."""
        compliant, closed = self.compliant, sim.hand_closed(self.world)
        new = sim.make_world(skill, self.pose, self.seed + self.n_resets)
        if closed:
            new.close_hand()
        new.set_compliant(compliant)
        self.world.close()
        self.world, self.held, self._hand_target = new, sim.Held(), None

    def reset(self, skill: str, pose: int | None = None) -> str:
        """A fresh scene of ``skill`` (next jitter seed, optionally another object pose); says which."""
        if pose is not None:
            self.pose = int(pose)
        self.n_resets += 1
        self.replace(skill)
        return f"scene reset: {self.name}, pose {self.pose}, seed {self.seed + self.n_resets}"

    def retry_reset(self) -> str:
        """Between the tries of "try it": the scene back to its start, nothing held."""
        self.held, self._hand_target = sim.Held(), None
        return sim.reset_world_for_retry(self.world)

    # -- what the teacher does by hand -----------------------------------------------------------
    def wake(self) -> None:
        """Something happened: step the simulation in real time for :data:`SETTLE_S` more seconds."""
        self._active_until = time.monotonic() + SETTLE_S

    def set_hand_target(self, pose: np.ndarray) -> bool:
        """Where the teacher's hand moves the released arm's end effector (7,), applied by :meth:`tick`;
        False (nothing done) while the arm is held."""
        target = poses.check_pose(pose, "hand target")
        if not self.compliant:
            return False
        self._hand_target = target
        self.wake()
        return True

    def move_object(self, name: str, pose: np.ndarray, hold: bool) -> None:
        self.held.move_object(self.world, name, pose, hold)
        self.wake()

    def set_joint(self, name: str, value: float, hold: bool) -> None:
        self.held.set_joint(self.world, name, value, hold)
        self.wake()

    def release(self) -> None:
        self.held.release()
        self.wake()

    def let_go(self) -> None:
        """After a simulation error: nothing held, the simulation at rest."""
        self.held, self._active_until = sim.Held(), 0.0

    def tick(self, period: float) -> str | None:
        """One refresh period: guide the hand towards its target, step while active.

        Returns the page's new notice after a guiding move ("" when it reached, a warning when
        out of reach), None when the hand was not guided.
        """
        w = self.world
        target, self._hand_target = self._hand_target, None
        notice = None
        if target is not None and w.controller.compliant:
            short = not w.guide(target).reachable
            notice = "the hand stopped short of the target (out of reach)" if short else ""
            self.wake()
        if time.monotonic() < self._active_until:
            for _ in range(max(1, int(round(period / w.control_dt)))):
                self.held.apply(w)
                w.advance(w.control_dt)
            self.held.apply(w)
        return notice

    # -- the camera and the simulator's ground truth ---------------------------------------------
    def capture(self) -> Any:
        """A camera frame (:class:`keylfd.robot.Capture`)."""
        return self.world.capture()

    def object_pose(self) -> np.ndarray:
        """The object's true pose (7,), robot frame (the simulator's)."""
        return self.world.object_pose()

    def outcome(self) -> Any:
        """The simulator's ground truth (``Outcome``: ``success``, ``reason``), which the goal model
        estimates."""
        return self.world.outcome()

    def close(self) -> None:
        self.world.close()
