"""The contract between the simulated World and the task scenes on its table.

A :class:`Scene` adds the objects of one skill to the World's ``MjSpec``,
puts them in their initial state after every reset, keeps the contact
bookkeeping its success predicate needs, and says from physics alone whether
the skill succeeded (:class:`Outcome`).  The World owns the arm, the table and
the camera; a scene owns everything else.  The World passes itself to a scene's
``reset``, ``after_step``, ``object_pose`` and ``outcome``; a scene uses only its
``model`` and ``data`` (:class:`keylfd.sim.handle.Physics`), so no scene imports the World.

Object frames
-------------
``object_pose`` returns the pose, in the robot frame, of the *object of
attention* in the same convention as perception's upright bounding box: origin
at the centre of the object's upright (z-up) bounding box, so z is half its
height above its lowest point; z up; x along the longer side of the footprint
(for a square footprint, the scene's own x axis of that object).  Action
keyframes are expressed in this frame.  Unlike perception's box yaw, which is
only defined up to a half turn, a scene's x-axis has a definite direction.

Contacts
--------
Arm, table and ordinary objects use MuJoCo's default contact bit
(``CONTACT_DEFAULT``).  Small loose parts (the beans) use ``CONTACT_LOOSE``
only, so they never collide with the arm links; whatever they must rest on or
in (cup, bowl, a bean-only copy of the table top) carries both bits.  The World
calls ``after_step`` once per control tick (5 physics steps); a scene that
needs every physics step sets ``after_every_physics_step = True``.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Protocol, runtime_checkable

import mujoco
import numpy as np
from scipy.spatial.transform import Rotation

from keylfd.sim.handle import Physics
from keylfd.sim.layout import OBJECT_CENTRE_XY, TABLE_TOP_Z

#: Contact bit of the arm, the table and ordinary objects (MuJoCo's default).
CONTACT_DEFAULT = 1
#: Contact bit of small loose things (beans): they touch only geoms that also carry this bit.
CONTACT_LOOSE = 2


@dataclass(frozen=True)
class Outcome:
    """Result of a scene's physics success predicate.

    Parameters
    ----------
    success : bool
        Whether the skill's goal holds in the current physics state.
    quantities : dict of str to float
        The measured quantities the predicate was decided on (SI units, angles in degrees).
    reason : str
        One human-readable line: why it succeeded or which condition failed.
    """

    success: bool
    quantities: dict[str, float] = field(default_factory=dict)
    reason: str = ""

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready form: ``{"success": ..., "reason": ..., **quantities}``."""
        out: dict[str, Any] = {"success": bool(self.success), "reason": self.reason}
        out.update({k: float(v) for k, v in self.quantities.items()})
        return out


@runtime_checkable
class Scene(Protocol):
    """Objects of one skill on the World's table (see the module docstring for frames)."""

    name: str

    def build(self, spec: mujoco.MjSpec, hand: mujoco.MjsBody, rng: np.random.Generator) -> None:
        """Add bodies/geoms/joints to ``spec.worldbody`` (or to ``hand``); ``rng`` jitters the object pose."""

    def reset(self, world: Physics) -> None:
        """Set the scene's state (object joints, loose parts) after ``mj_resetData``."""

    def after_step(self, world: Physics) -> None:
        """Contact bookkeeping, called by the World after its physics steps."""

    def object_pose(self, world: Physics) -> np.ndarray:
        """True pose of the object of attention, shape (7,): x, y, z, qw, qx, qy, qz, robot frame."""

    def outcome(self, world: Physics) -> Outcome:
        """The physics success predicate with its measured quantities."""

    def home_pose(self) -> np.ndarray | None:
        """End-effector start pose, shape (7,), robot frame; None for the World's default."""


class EmptyScene:
    """A bare table: nothing to manipulate, never a success (used by arm and camera tests)."""

    name = "empty"

    def build(self, spec: mujoco.MjSpec, hand: mujoco.MjsBody, rng: np.random.Generator) -> None:
        del spec, hand, rng

    def reset(self, world: Physics) -> None:
        del world

    def after_step(self, world: Physics) -> None:
        del world

    def object_pose(self, world: Physics) -> np.ndarray:
        del world
        return np.array([*OBJECT_CENTRE_XY, TABLE_TOP_Z, 1.0, 0.0, 0.0, 0.0])

    def outcome(self, world: Physics) -> Outcome:
        del world
        return Outcome(False, {}, "the empty scene has no goal")

    def home_pose(self) -> np.ndarray | None:
        return None


# --- helpers shared by the scenes -------------------------------------------------


def yaw_quat(yaw: float) -> np.ndarray:
    """Quaternion, shape (4,) w first, of a rotation by ``yaw`` radians about +z."""
    return np.array([np.cos(yaw / 2), 0.0, 0.0, np.sin(yaw / 2)])


def body_pose(model: mujoco.MjModel, data: mujoco.MjData, body_id: int) -> np.ndarray:
    """World pose of a body, shape (7,): x, y, z, qw, qx, qy, qz."""
    return np.concatenate([data.xpos[body_id], data.xquat[body_id]])


def box_geom_corners(model: mujoco.MjModel, data: mujoco.MjData, geom_ids: np.ndarray) -> np.ndarray:
    """World coordinates, shape (8 * n, 3), of the corners of the box geoms ``geom_ids``."""
    signs = np.array([[sx, sy, sz] for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)], dtype=float)
    out = []
    for g in geom_ids:
        local = signs * model.geom_size[g]
        rot = data.geom_xmat[g].reshape(3, 3)
        out.append(local @ rot.T + data.geom_xpos[g])
    return np.concatenate(out, axis=0)


def upright_box_pose(points: np.ndarray, x_axis_world: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Upright bounding box of ``points`` (n, 3), its x axis along the horizontal part of ``x_axis_world``.

    Returns
    -------
    pose : array, shape (7,)
        Centre of the box and its yaw rotation (z up).
    size : array, shape (3,)
        Full side lengths along the box's x, y, z.
    """
    yaw = float(np.arctan2(x_axis_world[1], x_axis_world[0]))
    rot = Rotation.from_euler("z", yaw)
    local = rot.inv().apply(points)
    lo, hi = local.min(axis=0), local.max(axis=0)
    centre = rot.apply((lo + hi) / 2)
    return np.concatenate([centre, yaw_quat(yaw)]), hi - lo


def tilt_deg(quat: np.ndarray) -> float:
    """Angle in degrees between a body's z axis (quaternion w first) and the world's z axis."""
    z = Rotation.from_quat(quat, scalar_first=True).apply([0.0, 0.0, 1.0])
    return float(np.degrees(np.arccos(np.clip(z[2], -1.0, 1.0))))


def subtree_geoms(model: mujoco.MjModel, root_body: int) -> np.ndarray:
    """Ids of all geoms on ``root_body`` and its descendants."""
    bodies = [b for b in range(model.nbody) if _is_descendant(model, b, root_body)]
    return np.flatnonzero(np.isin(model.geom_bodyid, bodies))


def _is_descendant(model: mujoco.MjModel, body: int, root: int) -> bool:
    while True:
        if body == root:
            return True
        if body == 0:
            return False
        body = int(model.body_parentid[body])
