"""What a teacher can move by hand in a goal-only demonstration: free objects and hinged parts.

In a goal-only demonstration the teacher moves the object of attention while
the arm stays still.  The scene's movable things are found in the compiled
MuJoCo model, not hard-coded per scene:

* a **free body**: a body with a free joint and at least one geom that collides
  with ordinary objects (``contype & 1``), so the close_box box and the touch
  blocks qualify and pour's beans (``CONTACT_LOOSE`` only) do not;
* a **hinge or slide joint** with a limited range that does not belong to the
  arm (its body's root differs from the hand's), e.g. close_box's lid hinge.

Setting one writes ``qpos``, zeroes its velocity and runs ``mj_forward``; while
"held" the web UI writes it again before every control tick, as a hand would
hold it against gravity.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import mujoco
import numpy as np

from keylfd import poses
from keylfd.errors import DataError, InvalidChoiceError


@dataclass(frozen=True)
class FreeBody:
    """A free-floating body: ``name``, ``body`` id, ``qpos`` and ``dof`` addresses of its free joint."""

    name: str
    body: int
    qpos: int
    dof: int


@dataclass(frozen=True)
class Hinge:
    """A limited hinge (angles in radians) or slide (metres) joint of the scene, not of the arm."""

    name: str
    joint: int
    qpos: int
    dof: int
    low: float
    high: float
    angular: bool


def free_bodies(model: mujoco.MjModel) -> list[FreeBody]:
    out = []
    for j in range(model.njnt):
        if int(model.jnt_type[j]) != mujoco.mjtJoint.mjJNT_FREE:
            continue
        b = int(model.jnt_bodyid[j])
        geoms = np.flatnonzero(model.geom_bodyid == b)
        if not np.any(model.geom_contype[geoms] & 1):
            continue
        name = mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_BODY, b) or f"body {b}"
        out.append(FreeBody(name, b, int(model.jnt_qposadr[j]), int(model.jnt_dofadr[j])))
    return out


def scene_hinges(model: mujoco.MjModel, hand_body: int) -> list[Hinge]:
    arm_root = int(model.body_rootid[hand_body])
    out = []
    for j in range(model.njnt):
        t = int(model.jnt_type[j])
        if t not in (mujoco.mjtJoint.mjJNT_HINGE, mujoco.mjtJoint.mjJNT_SLIDE) or not model.jnt_limited[j]:
            continue
        if int(model.body_rootid[model.jnt_bodyid[j]]) == arm_root:
            continue
        name = mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_JOINT, j) or f"joint {j}"
        lo, hi = (float(v) for v in model.jnt_range[j])
        out.append(Hinge(name, j, int(model.jnt_qposadr[j]), int(model.jnt_dofadr[j]), lo, hi,
                         t == mujoco.mjtJoint.mjJNT_HINGE))
    return out


def body_pose(data: mujoco.MjData, body: FreeBody) -> np.ndarray:
    """Current pose, shape (7,), of the free body's frame (robot frame)."""
    return np.concatenate([data.qpos[body.qpos : body.qpos + 3], data.qpos[body.qpos + 3 : body.qpos + 7]])


def set_body_pose(model: mujoco.MjModel, data: mujoco.MjData, body: FreeBody, pose: np.ndarray) -> None:
    """Put the free body at ``pose`` (7,) at rest and update the kinematics."""
    p = poses.check_pose(pose, f"pose of {body.name}")
    data.qpos[body.qpos : body.qpos + 7] = p
    data.qvel[body.dof : body.dof + 6] = 0.0
    mujoco.mj_forward(model, data)


def set_hinge(model: mujoco.MjModel, data: mujoco.MjData, hinge: Hinge, value: float) -> None:
    """Put the joint at ``value`` (radians or metres, clipped to its range) at rest."""
    v = float(value)
    if not np.isfinite(v):
        raise DataError(f"{hinge.name}: expected a finite joint value, got {value!r}")
    data.qpos[hinge.qpos] = min(max(v, hinge.low), hinge.high)
    data.qvel[hinge.dof] = 0.0
    mujoco.mj_forward(model, data)


class Held:
    """What the teacher holds by hand: name -> (FreeBody, pose (7,)) or (Hinge, value), re-applied every tick."""

    def __init__(self) -> None:
        self.things: dict[str, tuple[Any, Any]] = {}

    def __contains__(self, name: str) -> bool:
        return name in self.things

    def move_object(self, world: Any, name: str, pose: np.ndarray, hold: bool) -> None:
        """Put the World's free body ``name`` at ``pose`` (7,); keep holding it there if ``hold``."""
        bodies = {b.name: b for b in free_bodies(world.model)}
        if name not in bodies:
            raise InvalidChoiceError("object", name, list(bodies))
        p = poses.check_pose(pose, f"pose of {name}")
        set_body_pose(world.model, world.data, bodies[name], p)
        self._keep(name, (bodies[name], p), hold)

    def set_joint(self, world: Any, name: str, value: float, hold: bool) -> None:
        """Put the World's scene joint ``name`` at ``value`` (radians / metres); keep it there if ``hold``."""
        hinges = {h.name: h for h in scene_hinges(world.model, world.arm.hand_body)}
        if name not in hinges:
            raise InvalidChoiceError("joint", name, list(hinges))
        set_hinge(world.model, world.data, hinges[name], value)
        self._keep(name, (hinges[name], float(value)), hold)

    def _keep(self, name: str, what: tuple[Any, Any], hold: bool) -> None:
        if hold:
            self.things[name] = what
        else:
            self.things.pop(name, None)

    def release(self) -> None:
        self.things = {}

    def apply(self, model: mujoco.MjModel, data: mujoco.MjData) -> None:
        """Put every held thing back where the teacher holds it."""
        for thing, value in self.things.values():
            if isinstance(thing, FreeBody):
                set_body_pose(model, data, thing, value)
            else:
                set_hinge(model, data, thing, value)
