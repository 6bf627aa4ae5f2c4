"""The simulator behind the teaching front ends: the one module of :mod:`keylfd.teach` that imports
:mod:`keylfd.sim` or MuJoCo.

The session itself sees only :mod:`keylfd.robot`'s Robot and Camera protocols; the front ends stand
in for the teacher's hands and eyes with what is here: making the simulated World of a skill
(:class:`SimulatedWorld`, :func:`make_world`), putting it back before a retry
(:func:`reset_world_for_retry`), turning close_box's lid (:func:`set_lid`), what the teacher can
move by hand in a goal-only demonstration, and the scene's geometry for the web page's mirror.

Movable things are found in the compiled MuJoCo model, not hard-coded per scene:

* a **free body**: a body with a free joint and at least one geom that collides with ordinary
  objects (``contype & 1``), so the close_box box and the touch blocks qualify and pour's beans
  (``CONTACT_LOOSE`` only) do not;
* a **hinge or slide joint** with a limited range that does not belong to the arm (its body's
  root differs from the hand's), e.g. close_box's lid hinge.

Setting one writes ``qpos``, zeroes its velocity and runs ``mj_forward``; while "held" the web UI
writes it again before every control tick (:class:`Held`), as a hand would hold it against gravity.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import mujoco
import numpy as np

from keylfd.execution import poses
from keylfd.errors import CommandError, DataError, InvalidChoiceError
from keylfd.sim import layout
from keylfd.sim.scenes import SCENES, make_scene
from keylfd.sim.world import World

#: Where perception looks for the object at a demonstration's start: the scenes' table spot (robot frame).
TABLE_SPOT = np.array([*layout.OBJECT_CENTRE_XY, layout.TABLE_TOP_Z])
#: The angles ``lid DEG`` accepts, degrees (0 = closed).
LID_RANGE_DEG = (-5.0, 120.0)


def check_skills(skills: Any, what: str = "skill of the web teaching UI") -> None:
    """Raise :class:`~keylfd.errors.InvalidChoiceError` for a skill that is no simulated scene."""
    for s in skills:
        if s not in SCENES:
            raise InvalidChoiceError(what, s, list(SCENES))


def make_world(skill: str, pose: int, seed: int) -> World:
    """The web UI's World: the skill's scene at object pose ``pose``, objects at rest on the table."""
    world = World(make_scene(skill, pose), seed=seed)
    world.advance(0.3)  # let the objects come to rest on the table before the first look
    return world


def hand_closed(world: World) -> bool:
    """Whether the gripper is closed (or closed on something)."""
    return world.hand_opening() < world.arm.hand_open  # both fingers together open less than one open finger


def reset_world_for_retry(world: World) -> str:
    """Reset a World to its episode's start, keeping the hand as the teacher left it."""
    closed = hand_closed(world)
    world.reset()
    world.advance(0.3)  # the objects come to rest before the next look
    if closed:
        world.close_hand()
    return "scene reset"


def set_lid(world: World, angle_deg: float) -> str:
    """The teacher turns close_box's lid by hand to ``angle_deg`` (0 = closed); returns what was done."""
    if world.scene.name != "close_box":
        raise CommandError(f"lid: the {world.scene.name} scene has no lid")
    if not LID_RANGE_DEG[0] <= angle_deg <= LID_RANGE_DEG[1]:
        raise DataError(f"lid: angle {angle_deg:g} deg outside {LID_RANGE_DEG[0]:g}..{LID_RANGE_DEG[1]:g}")
    world.scene.set_lid_angle_deg(world, angle_deg)
    return f"lid turned to {angle_deg:g} deg"


class SimulatedWorld:
    """The simulator the terminal front end teaches on; ``world`` is replaced by ``reset`` (a new object
    pose).

    Parameters
    ----------
    skill : str
        Scene name ("touch", "close_box", "pour").
    seed : int
        World and scene seed.
    pose : int
        Object pose 1..3.
    """

    def __init__(self, skill: str, seed: int = 0, pose: int = 1):
        self.skill, self.seed, self.pose = skill, seed, pose
        self.world = World(make_scene(skill, pose, seed), seed)

    def reset(self, pose: int | None = None) -> None:
        pose = self.pose if pose is None else pose
        if pose != self.pose:
            self.world.close()
            self.world = World(make_scene(self.skill, pose, self.seed), self.seed)
            self.pose = pose
        else:
            self.world.reset(self.seed)

    def reset_for_retry(self) -> str:
        """Put the scene back as the teacher would before "try it" retries (hand kept open or closed)."""
        return reset_world_for_retry(self.world)

    def __getattr__(self, name: str) -> Any:
        # Robot and Camera methods go to the current World.
        return getattr(self.__dict__["world"], name)


# -- what the teacher moves by hand -------------------------------------------------------------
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


def free_bodies(world: World) -> list[FreeBody]:
    """The World's free bodies that collide with ordinary objects, in joint order."""
    model, out = world.model, []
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


def scene_hinges(world: World) -> list[Hinge]:
    """The World's limited hinge and slide joints that are not the arm's, in joint order."""
    model = world.model
    arm_root = int(model.body_rootid[world.arm.hand_body])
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


def body_pose(world: World, body: FreeBody) -> np.ndarray:
    """Current pose, shape (7,), of the free body's frame (robot frame)."""
    q = world.data.qpos
    return np.concatenate([q[body.qpos : body.qpos + 3], q[body.qpos + 3 : body.qpos + 7]])


def hinge_value(world: World, hinge: Hinge) -> float:
    """Current value of the joint (radians or metres), clipped to its range."""
    return float(np.clip(world.data.qpos[hinge.qpos], hinge.low, hinge.high))


def set_body_pose(world: World, body: FreeBody, pose: np.ndarray) -> None:
    """Put the free body at ``pose`` (7,) at rest and update the kinematics."""
    p = poses.check_pose(pose, f"pose of {body.name}")
    world.data.qpos[body.qpos : body.qpos + 7] = p
    world.data.qvel[body.dof : body.dof + 6] = 0.0
    mujoco.mj_forward(world.model, world.data)


def set_hinge(world: World, hinge: Hinge, value: float) -> None:
    """Put the joint at ``value`` (radians or metres, clipped to its range) at rest."""
    v = float(value)
    if not np.isfinite(v):
        raise DataError(f"{hinge.name}: expected a finite joint value, got {value!r}")
    world.data.qpos[hinge.qpos] = min(max(v, hinge.low), hinge.high)
    world.data.qvel[hinge.dof] = 0.0
    mujoco.mj_forward(world.model, world.data)


class Held:
    """What the teacher holds by hand: name -> (FreeBody, pose (7,)) or (Hinge, value), re-applied every
    tick."""

    def __init__(self) -> None:
        self.things: dict[str, tuple[Any, Any]] = {}

    def __contains__(self, name: str) -> bool:
        return name in self.things

    def move_object(self, world: World, name: str, pose: np.ndarray, hold: bool) -> None:
        """Put the World's free body ``name`` at ``pose`` (7,); keep holding it there if ``hold``."""
        bodies = {b.name: b for b in free_bodies(world)}
        if name not in bodies:
            raise InvalidChoiceError("object", name, list(bodies))
        p = poses.check_pose(pose, f"pose of {name}")
        set_body_pose(world, bodies[name], p)
        self._keep(name, (bodies[name], p), hold)

    def set_joint(self, world: World, name: str, value: float, hold: bool) -> None:
        """Put the World's scene joint ``name`` at ``value`` (radians / metres); keep it there if ``hold``."""
        hinges = {h.name: h for h in scene_hinges(world)}
        if name not in hinges:
            raise InvalidChoiceError("joint", name, list(hinges))
        set_hinge(world, hinges[name], value)
        self._keep(name, (hinges[name], float(value)), hold)

    def _keep(self, name: str, what: tuple[Any, Any], hold: bool) -> None:
        if hold:
            self.things[name] = what
        else:
            self.things.pop(name, None)

    def release(self) -> None:
        self.things = {}

    def apply(self, world: World) -> None:
        """Put every held thing back where the teacher holds it."""
        for thing, value in self.things.values():
            if isinstance(thing, FreeBody):
                set_body_pose(world, thing, value)
            else:
                set_hinge(world, thing, value)


# -- the scene's geometry, for drawing it -----------------------------------------------------------
_KINDS = {mujoco.mjtGeom.mjGEOM_BOX: "box", mujoco.mjtGeom.mjGEOM_SPHERE: "sphere",
          mujoco.mjtGeom.mjGEOM_ELLIPSOID: "ellipsoid", mujoco.mjtGeom.mjGEOM_CAPSULE: "capsule",
          mujoco.mjtGeom.mjGEOM_CYLINDER: "cylinder", mujoco.mjtGeom.mjGEOM_MESH: "mesh",
          mujoco.mjtGeom.mjGEOM_PLANE: "plane"}


@dataclass(frozen=True, eq=False)
class GeomShape:
    """One visible geom of the scene.

    Attributes
    ----------
    geom, body : int
        MuJoCo ids of the geom and of the body it is fixed to.
    kind : str
        "box", "sphere", "ellipsoid", "capsule", "cylinder", "mesh" or "plane".
    size : array, shape (3,)
        MuJoCo's ``geom_size`` (half sizes / radii; a capsule's size[1] is half its cylinder's length).
    rgba : array, shape (4,)
        Colour in 0..1: its material's if it has one (as MuJoCo renders it).
    pos, quat : arrays, shapes (3,), (4,)
        The geom's fixed pose in its body's frame (quaternion w first).  For a plane, ``pos`` is
        (0, 0, its height above its body) and ``quat`` the identity: it is drawn as a grid.
    vertices, faces : arrays, shapes (V, 3), (F, 3), or None
        The triangles of a mesh geom.
    """

    geom: int
    body: int
    kind: str
    size: np.ndarray
    rgba: np.ndarray
    pos: np.ndarray
    quat: np.ndarray
    vertices: np.ndarray | None = None
    faces: np.ndarray | None = None


@dataclass(frozen=True, eq=False)
class SceneGeometry:
    """What is drawn of a World: ``key`` names its compiled model (a rebuilt World has another),
    ``n_bodies`` bodies, the ids of the ``moving`` ones (not welded to the world), the visible ``geoms``."""

    key: int
    n_bodies: int
    moving: np.ndarray
    geoms: tuple[GeomShape, ...]


def scene_key(world: World) -> int:
    """Identifies the World's compiled model (a World rebuilt for another skill or pose has another)."""
    return id(world.model)


def scene_geometry(world: World) -> SceneGeometry:
    """The World's visible geoms (alpha > 0, of a kind in :class:`GeomShape`) and its moving bodies."""
    model, data, shapes = world.model, world.data, []
    for gid in range(model.ngeom):
        mat = int(model.geom_matid[gid])
        rgba = np.asarray(model.mat_rgba[mat] if mat >= 0 else model.geom_rgba[gid], dtype=float)
        kind = _KINDS.get(int(model.geom_type[gid]))
        mesh = int(model.geom_dataid[gid])
        if rgba[3] <= 0.0 or kind is None or (kind == "mesh" and mesh < 0):
            continue
        body = int(model.geom_bodyid[gid])
        pos, quat, vertices, faces = model.geom_pos[gid].copy(), model.geom_quat[gid].copy(), None, None
        if kind == "plane":
            pos = np.array([0.0, 0.0, float(data.geom_xpos[gid][2]) - float(data.xpos[body][2])])
            quat = np.array([1.0, 0.0, 0.0, 0.0])
        elif kind == "mesh":
            v0, nv = model.mesh_vertadr[mesh], model.mesh_vertnum[mesh]
            f0, nf = model.mesh_faceadr[mesh], model.mesh_facenum[mesh]
            vertices, faces = model.mesh_vert[v0 : v0 + nv].copy(), model.mesh_face[f0 : f0 + nf].copy()
        shapes.append(GeomShape(gid, body, kind, model.geom_size[gid].copy(), rgba, pos, quat, vertices,
                                faces))
    # Bodies welded to the world (the table, a static bowl) never move.
    moving = np.array([b for b in range(1, model.nbody) if int(model.body_weldid[b]) != 0], dtype=int)
    return SceneGeometry(scene_key(world), int(model.nbody), moving, tuple(shapes))


def body_poses(world: World) -> tuple[np.ndarray, np.ndarray]:
    """Positions (B, 3) and quaternions (B, 4, w first) of every body of the World, robot frame (copies)."""
    return world.data.xpos.copy(), world.data.xquat.copy()
