"""What the World's parts see of it: its MuJoCo model and state, not the whole World.

The scenes, the overhead camera and the arm controller read and write the World's
physics; none of them imports :mod:`keylfd.sim.world` (the World imports them):

* :class:`Physics`, a structural protocol (``model``, ``data``), is what a scene's
  ``reset``, ``after_step``, ``object_pose`` and ``outcome`` (and the teacher's hand) get.
  A :class:`~keylfd.sim.world.World` satisfies it, so callers keep writing
  ``world.scene.outcome(world)``.
* :class:`WorldHandle`, a frozen record the World makes for every model it compiles, is
  what the camera (:mod:`keylfd.sim.camera`) and the controller (:mod:`keylfd.sim.control`)
  are built on: the model and state, the arm's ids, the seed, the robot's own geoms and one
  control tick of the World's stepping.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Protocol

import mujoco
import numpy as np

from keylfd.sim.arm import ArmBinding


class Physics(Protocol):
    """A compiled MuJoCo model and its state (a World, or its :class:`WorldHandle`)."""

    @property
    def model(self) -> mujoco.MjModel: ...

    @property
    def data(self) -> mujoco.MjData: ...


@dataclass(frozen=True, eq=False)
class WorldHandle:
    """One compiled model of a World, as its camera and arm controller use it.

    A World that rebuilds its model (``reset`` with a new seed) makes a new handle, and new
    parts on it.

    Attributes
    ----------
    model : mujoco.MjModel
    data : mujoco.MjData
    arm : ArmBinding
        Where the arm's joints, actuators, fingers and end-effector site are in ``model``.
    seed : int
        The World's seed (the camera's noise stream starts from it).
    robot_geoms : array of int, shape (g,)
        Geoms of the robot's links and of what is rigidly part of its hand (a real robot's
        self-filter knows them from its kinematic model and tool definition).
    control_dt : float
        Seconds of one control tick.
    tick : callable
        ``tick()`` advances the physics by one control tick (and calls the scene's ``after_step``).
    """

    model: mujoco.MjModel
    data: mujoco.MjData
    arm: ArmBinding
    seed: int
    robot_geoms: np.ndarray
    control_dt: float
    tick: Callable[[], None]

    @property
    def time(self) -> float:
        """Simulated seconds since the last reset."""
        return float(self.data.time)
