"""``close_box``: an open box whose lid must be pushed shut.

The box (outer 0.25 x 0.25 x 0.15 m, 6 mm walls, ~0.45 kg) stands free on the
table (free joint: it can slide and tip).  Its lid (~0.13 kg) hangs on a hinge
along the top of the back wall and rests open at ``REST_ANGLE_DEG`` (past
vertical, leaning back) against the hinge's stop; pushed forward past vertical
it falls shut under gravity, pushed less it falls back open.

Box coordinates: origin at the centre of the box's bottom, x from the hinge
(back, x = -0.125) to the front, z up.  Hinge angle 0 = closed.

Object of attention: the box with its lid where the lid lies over the box's
footprint (hinge angle below 90 deg).  A lid standing open behind the box is
not part of it: seen from above it is a separate, differently coloured patch
beside the box, and perception (:mod:`keylfd.perception.segment`) merges a
differently coloured part only when it lies over the object's footprint.
Object frame: the upright bounding box of those parts -- while the lid is open
the box body (0.25 x 0.25 x 0.15 m, frame origin 7.5 cm above the table), once
it is over the box body + lid (up to 0.158 m high) -- z up, x along the box's x
(square footprint: the scene's own x, from the hinge to the front).

Success: hinge angle < ``CLOSED_DEG``, box tilt < ``MAX_TILT_DEG`` and box moved
less than ``MAX_SHIFT`` on the table.  ``box_max_tilt_deg`` (largest tilt during
the episode) is reported too: a box that was knocked and fell back shows there.
"""

from __future__ import annotations

import mujoco
import numpy as np

from keylfd.sim.handle import Physics
from keylfd.sim.layout import TABLE_TOP_Z
from keylfd.sim.scene import Outcome, body_pose, box_geom_corners, tilt_deg, upright_box_pose, yaw_quat
from keylfd.sim.scenes.placements import PlacedScene

SIZE = np.array([0.25, 0.25, 0.15])  # outer x (depth), y (width), z (height)
WALL = 0.006
LID_THICKNESS = 0.008
REST_ANGLE_DEG = 110.0
BODY_DENSITY = 350.0  # kg/m^3 (stiff cardboard / light wood): ~0.45 kg
LID_DENSITY = 250.0
#: Box-on-table friction (the box's geoms have priority).  High enough (rubber feet, a rough
#: table) that a push near the rim (above SIZE[0] / 2 / 0.9 = 0.14 m) tips the box rather than
#: only sliding it: caught fingers both shove and tilt it, as in the paper's Fig. 7.
FRICTION = (0.9, 0.005, 0.0001)
HINGE_DAMPING = 0.004  # N m s / rad: a lid swings freely but not forever
CLOSED_DEG = 5.0
MAX_TILT_DEG = 5.0
MAX_SHIFT = 0.03

COLOURS = {
    "body": (0.55, 0.33, 0.17, 1.0),
    "lid_outside": (0.15, 0.35, 0.85, 1.0),
    "lid_inside": (0.95, 0.85, 0.15, 1.0),
}


#: The lid counts as part of the object of attention below this hinge angle (it is then over the box).
LID_OVER_BOX_DEG = 90.0


def object_offset(angle_deg: float = REST_ANGLE_DEG) -> np.ndarray:
    """Object-frame origin in box coordinates, shape (3,), with the lid at ``angle_deg``.

    Analytic counterpart of :meth:`CloseBoxScene.object_pose` for an untilted box.
    """
    if angle_deg >= LID_OVER_BOX_DEG:
        return np.array([0.0, 0.0, SIZE[2] / 2])
    a = np.radians(angle_deg)
    hx, hz = -SIZE[0] / 2, SIZE[2]
    along = np.array([np.cos(a), np.sin(a)])  # lid direction from the hinge in (x, z)
    normal = np.array([-np.sin(a), np.cos(a)])  # lid's outward (closed: up) normal
    hinge = np.array([hx, hz])
    lid = [hinge + s * SIZE[0] * along + t * LID_THICKNESS * normal for s in (0, 1) for t in (0, 1)]
    xs = [SIZE[0] / 2, -SIZE[0] / 2] + [p[0] for p in lid]
    zs = [0.0, SIZE[2]] + [p[1] for p in lid]
    return np.array([(min(xs) + max(xs)) / 2, 0.0, (min(zs) + max(zs)) / 2])


class CloseBoxScene(PlacedScene):
    """The box-closing skill's scene.

    Parameters
    ----------
    pose : int
        1 horizontal (hinge on the robot's side), 2 vertical (turned 90 deg),
        3 rotated (45 deg); see :mod:`keylfd.sim.scenes.placements`.
    seed : int or None
        If given, the pose jitter comes from this seed instead of the World's generator.
    jitter : bool
        False places the box exactly at the nominal pose.
    closed : bool
        True starts with the lid already shut (hinge angle 0, resting on the walls): the
        skill's goal already holds (the pre-condition check's "nothing to do" scene).
    """

    name = "close_box"

    def __init__(self, pose: int = 1, seed: int | None = None, jitter: bool = True, closed: bool = False):
        super().__init__(pose, seed, jitter)
        self.closed = bool(closed)
        self._ids: dict[str, int] = {}
        self._start_xy: np.ndarray | None = None
        self.max_tilt_deg_ = 0.0

    # -- construction ---------------------------------------------------------------
    def build(self, spec: mujoco.MjSpec, hand: mujoco.MjsBody, rng: np.random.Generator) -> None:
        del hand
        self._place(rng)
        for part, rgba in COLOURS.items():
            spec.add_material(name=f"box_{part}", rgba=list(rgba))
        p = self.placement_
        box = spec.worldbody.add_body(
            name="box", pos=[p.xy[0], p.xy[1], TABLE_TOP_Z], quat=list(yaw_quat(p.yaw))
        )
        box.add_freejoint(name="box_free")
        hx, hy, hz = SIZE / 2
        w = WALL / 2
        walls = {
            "bottom": ([0, 0, w], [hx, hy, w]),
            "back": ([-hx + w, 0, hz], [w, hy, hz]),
            "front": ([hx - w, 0, hz], [w, hy, hz]),
            "left": ([0, hy - w, hz], [hx - WALL, w, hz]),
            "right": ([0, -hy + w, hz], [hx - WALL, w, hz]),
        }
        for wall, (pos, size) in walls.items():
            self._geom(box, f"box_{wall}", pos, size, "box_body", BODY_DENSITY)
        lid = box.add_body(name="box_lid", pos=[-hx, 0, SIZE[2]])
        # Axis -y: a positive angle lifts the front edge (x -> (cos a, 0, sin a)).
        lid.add_joint(
            name="box_hinge",
            type=mujoco.mjtJoint.mjJNT_HINGE,
            axis=[0, -1, 0],
            # MjSpec ranges are in the compiler's angle unit (degrees unless the spec says otherwise).
            range=[0.0, REST_ANGLE_DEG if spec.compiler.degree else np.radians(REST_ANGLE_DEG)],
            limited=mujoco.mjtLimited.mjLIMITED_TRUE,
            damping=HINGE_DAMPING,
            armature=1e-4,
        )
        t = LID_THICKNESS / 4
        self._geom(lid, "box_lid_inside", [hx, 0, t], [hx, hy, t], "box_lid_inside", LID_DENSITY)
        self._geom(lid, "box_lid_outside", [hx, 0, 3 * t], [hx, hy, t], "box_lid_outside", LID_DENSITY)

    @staticmethod
    def _geom(body: mujoco.MjsBody, name: str, pos, size, material: str, density: float) -> None:
        body.add_geom(
            name=name,
            type=mujoco.mjtGeom.mjGEOM_BOX,
            pos=list(pos),
            size=list(size),
            material=material,
            density=density,
            friction=list(FRICTION),
            priority=1,  # the box's own friction, not the table's, rules its contacts
            solref=[0.005, 1.0],
        )

    # -- state -----------------------------------------------------------------------
    def _resolve(self, model: mujoco.MjModel) -> None:
        if self._ids.get("model") == id(model):
            return
        name = mujoco.mjtObj
        self._ids = {
            "model": id(model),
            "box": mujoco.mj_name2id(model, name.mjOBJ_BODY, "box"),
            "hinge": mujoco.mj_name2id(model, name.mjOBJ_JOINT, "box_hinge"),
            "free": mujoco.mj_name2id(model, name.mjOBJ_JOINT, "box_free"),
        }
        parts = ("bottom", "back", "front", "left", "right", "lid_inside", "lid_outside")
        self._geoms = np.array([mujoco.mj_name2id(model, name.mjOBJ_GEOM, f"box_{g}") for g in parts])

    def reset(self, world: Physics) -> None:
        model, data = world.model, world.data
        self._resolve(model)
        p = self.placement_ if self.placement_ is not None else self.nominal
        adr = model.jnt_qposadr[self._ids["free"]]
        data.qpos[adr : adr + 3] = [p.xy[0], p.xy[1], TABLE_TOP_Z]
        data.qpos[adr + 3 : adr + 7] = yaw_quat(p.yaw)
        data.qpos[model.jnt_qposadr[self._ids["hinge"]]] = 0.0 if self.closed else np.radians(REST_ANGLE_DEG)
        dadr = model.jnt_dofadr[self._ids["free"]]
        data.qvel[dadr : dadr + 6] = 0.0
        data.qvel[model.jnt_dofadr[self._ids["hinge"]]] = 0.0
        self._start_xy = np.array(p.xy, dtype=float)
        self.max_tilt_deg_ = 0.0

    def after_step(self, world: Physics) -> None:
        # The largest tilt during the episode: a box that was knocked over and fell back shows here.
        self.max_tilt_deg_ = max(self.max_tilt_deg_, tilt_deg(self.box_pose(world)[3:]))

    def lid_angle_deg(self, world: Physics) -> float:
        """Hinge angle in degrees, 0 = closed."""
        self._resolve(world.model)
        return float(np.degrees(world.data.qpos[world.model.jnt_qposadr[self._ids["hinge"]]]))

    def set_lid_angle_deg(self, world: Physics, angle_deg: float, forward: bool = True) -> None:
        """Turn the lid kinematically to ``angle_deg`` (0 = closed) and stop it there.

        ``forward=False`` leaves ``mj_forward`` to the caller (a caller that steps next needs none).
        """
        self._resolve(world.model)
        world.data.qpos[world.model.jnt_qposadr[self._ids["hinge"]]] = np.radians(angle_deg)
        world.data.qvel[world.model.jnt_dofadr[self._ids["hinge"]]] = 0.0
        if forward:
            mujoco.mj_forward(world.model, world.data)

    def box_pose(self, world: Physics) -> np.ndarray:
        """Pose of the box body (box coordinates), shape (7,), robot frame."""
        self._resolve(world.model)
        return body_pose(world.model, world.data, self._ids["box"])

    def _upright_box(self, world: Physics) -> tuple[np.ndarray, np.ndarray]:
        self._resolve(world.model)
        m, d = world.model, world.data
        geoms = self._geoms if self.lid_angle_deg(world) < LID_OVER_BOX_DEG else self._geoms[:5]
        x_axis = d.xmat[self._ids["box"]].reshape(3, 3)[:, 0]
        return upright_box_pose(box_geom_corners(m, d, geoms), x_axis)

    def object_pose(self, world: Physics) -> np.ndarray:
        return self._upright_box(world)[0]

    def object_size(self, world: Physics) -> np.ndarray:
        """Full side lengths, shape (3,), of the object's upright bounding box: what perception should see."""
        return self._upright_box(world)[1]

    def outcome(self, world: Physics) -> Outcome:
        lid = self.lid_angle_deg(world)
        pose = self.box_pose(world)
        tilt = tilt_deg(pose[3:])
        start = self._start_xy if self._start_xy is not None else np.array(self.nominal.xy)
        shift = float(np.linalg.norm(pose[:2] - start))
        q = {
            "lid_angle_deg": lid,
            "box_tilt_deg": tilt,
            "box_shift_m": shift,
            "box_max_tilt_deg": self.max_tilt_deg_,
        }
        failed = []
        if lid >= CLOSED_DEG:
            failed.append(f"lid open at {lid:.1f} deg (needs < {CLOSED_DEG:g})")
        if tilt >= MAX_TILT_DEG:
            failed.append(f"box tilted {tilt:.1f} deg (max {MAX_TILT_DEG:g})")
        if shift >= MAX_SHIFT:
            failed.append(f"box moved {100 * shift:.1f} cm (max {100 * MAX_SHIFT:g})")
        if failed:
            return Outcome(False, q, "; ".join(failed))
        return Outcome(True, q, f"lid closed ({lid:.1f} deg), box upright and in place")

    def home_pose(self) -> np.ndarray | None:
        return None
