"""``pour``: pour beans from a cup held by the hand into a square bowl.

The cup (square, 0.10 tall, 0.09 x 0.09 m across) is rigidly attached to the
hand body, held by its rim between the open fingers, and is part of the end
effector, as the paper treats it.  It hangs along the tool z-axis below the
fingers with its opening towards the hand: the rim's centre at hand z =
``CUP_RIM_IN_HAND`` (between the finger pads, 1.3 cm above the tool point),
the bottom 10 cm further out.  So in the arm's ready pose (fingers down) the
cup stands upright (:func:`upright_hand`), and pitching the hand back by more
than ~100 deg pours (:func:`pour_orientation`).  Cup coordinates: x from the
bottom to the opening (= -tool z), y = hand y.

The beans (``n_beans`` free spheres, radius ``BEAN_RADIUS``) collide only with
the cup, the bowl, each other and a bean-only copy of the table top
(``CONTACT_LOOSE``), never with the arm links.  They start on a grid inside the
cup, a millimetre apart (deterministic, so they settle within a few steps).

Object of attention: the bowl (outer 0.22 x 0.22 x 0.07 m, static on the
table).  Object frame: centre of the bowl's bounding box (half its height above
the table), z up, x along the bowl's own x (square footprint).

Success: at least ``SUCCESS_FRACTION`` of the beans have their centres inside
the bowl's interior volume (in the bowl frame).
"""

from __future__ import annotations

import mujoco
import numpy as np
from scipy.spatial.transform import Rotation

from keylfd.sim.handle import Physics
from keylfd.sim.layout import TABLE_CENTRE_XY, TABLE_HALF_XY, TABLE_TOP_Z
from keylfd.sim.scene import CONTACT_DEFAULT, CONTACT_LOOSE, Outcome, yaw_quat
from keylfd.sim.scenes.placements import PlacedScene

BOWL_SIZE = np.array([0.22, 0.22, 0.07])
BOWL_WALL = 0.006
CUP_SIZE = np.array([0.10, 0.09, 0.09])  # along the cup axis, then across
CUP_WALL = 0.005
#: Hand-frame z of the cup's rim (the fingers' pads span z = 0.069..0.112; the tool point is at 0.1034).
CUP_RIM_IN_HAND = 0.09


def upright_hand(yaw: float = 0.0) -> Rotation:
    """Tool orientation that holds the cup upright, turned by ``yaw`` (rad) about +z.

    Fingers down (tool z = -z), tool x = +x, tool y = -y at yaw 0: the arm's ready orientation.
    """
    return Rotation.from_euler("z", yaw) * Rotation.from_matrix(np.diag([1.0, -1.0, -1.0]))


def pour_orientation(tilt_deg: float, yaw: float = 0.0) -> Rotation:
    """Tool orientation with the cup tipped by ``tilt_deg`` from upright (about the tool y-axis).

    The hand pitches backwards (fingertips towards the robot, tool z towards -x
    and up at yaw 0): the folded elbow leaves the wrist (joint 6) most room that
    way.  The cup's opening turns forward and down (towards +x).
    """
    return upright_hand(yaw) * Rotation.from_euler("y", -np.radians(tilt_deg))


def _cup_in_hand() -> tuple[np.ndarray, np.ndarray]:
    up = upright_hand().inv().apply([0.0, 0.0, 1.0])  # world up, in hand coordinates
    rim = np.array([0.0, 0.0, CUP_RIM_IN_HAND])
    centre = rim - up * CUP_SIZE[0] / 2
    # Cup x-axis along `up`, cup y-axis = hand y.
    x, y = up, np.array([0.0, 1.0, 0.0])
    quat = Rotation.from_matrix(np.column_stack([x, y, np.cross(x, y)])).as_quat(scalar_first=True)
    return centre, quat


CUP_IN_HAND, CUP_QUAT_IN_HAND = _cup_in_hand()
BEAN_RADIUS = 0.007
BEAN_MASS = 0.0015
N_BEANS = 48
SUCCESS_FRACTION = 0.9
#: Spacing of the beans of a bowl that starts filled (``filled=True``), m.
BOWL_BEAN_STEP = 0.022
POUR_IMPRATIO = 1.0

COLOURS = {
    "bowl": (0.92, 0.93, 0.95, 1.0),
    "cup": (0.2, 0.65, 0.35, 1.0),
    "bean": (0.35, 0.18, 0.06, 1.0),
}
_LOOSE_AND_SOLID = CONTACT_DEFAULT | CONTACT_LOOSE


class PourScene(PlacedScene):
    """The pouring skill's scene.

    Parameters
    ----------
    pose : int
        1 straight, 2 rotated (30 deg), 3 moved; see :mod:`keylfd.sim.scenes.placements`.
    seed : int or None
        If given, the pose jitter comes from this seed instead of the World's generator.
    jitter : bool
        False places the bowl exactly at the nominal pose.
    n_beans : int
        Number of beans in the cup (at most 64; 48 fill it to about half its height).
    filled : bool
        True starts with the beans already in the bowl (one layer on its bottom,
        :meth:`bowl_grid`) and the cup empty: the skill's goal already holds (the
        pre-condition check's "nothing to do" scene).
    """

    name = "pour"

    def __init__(self, pose: int = 1, seed: int | None = None, jitter: bool = True, n_beans: int = N_BEANS,
                 filled: bool = False):
        if not 1 <= int(n_beans) <= 64:
            from keylfd.errors import DataError

            raise DataError(f"pour: n_beans must be in 1..64, got {n_beans}")
        super().__init__(pose, seed, jitter)
        self.n_beans = int(n_beans)
        self.filled = bool(filled)
        self._model_id: int | None = None

    # -- construction ---------------------------------------------------------------
    def build(self, spec: mujoco.MjSpec, hand: mujoco.MjsBody, rng: np.random.Generator) -> None:
        self._place(rng)
        # Nothing is gripped in this scene (the cup is part of the hand), so friction needs no
        # extra stiffness: impratio 1 instead of the arm's 10 makes the ~100 bean contacts
        # converge in a few Newton iterations (2-3x faster steps).
        spec.option.impratio = POUR_IMPRATIO
        for part, rgba in COLOURS.items():
            spec.add_material(name=f"pour_{part}", rgba=list(rgba))
        p = self.placement_
        bowl = spec.worldbody.add_body(
            name="bowl", pos=[p.xy[0], p.xy[1], TABLE_TOP_Z], quat=list(yaw_quat(p.yaw))
        )
        self._walls(bowl, "bowl", BOWL_SIZE, BOWL_WALL, axis=2, centre=np.array([0, 0, BOWL_SIZE[2] / 2]))
        # Bean-only table top: the World's table keeps the default contact bit only.
        spec.worldbody.add_geom(
            name="pour_bean_floor",
            type=mujoco.mjtGeom.mjGEOM_BOX,
            size=[TABLE_HALF_XY[0], TABLE_HALF_XY[1], 0.01],
            pos=[TABLE_CENTRE_XY[0], TABLE_CENTRE_XY[1], TABLE_TOP_Z - 0.01],
            contype=CONTACT_LOOSE,
            conaffinity=CONTACT_LOOSE,
            rgba=[0, 0, 0, 0],
            group=3,
        )
        cup = hand.add_body(name="cup", pos=list(CUP_IN_HAND), quat=list(CUP_QUAT_IN_HAND))
        self._walls(cup, "cup", CUP_SIZE, CUP_WALL, axis=0, centre=np.zeros(3))
        for i in range(self.n_beans):
            bean = spec.worldbody.add_body(name=f"bean{i}")
            bean.add_freejoint(name=f"bean{i}_free")
            bean.add_geom(
                name=f"bean{i}",
                type=mujoco.mjtGeom.mjGEOM_SPHERE,
                size=[BEAN_RADIUS, 0, 0],
                mass=BEAN_MASS,
                material="pour_bean",
                contype=CONTACT_LOOSE,
                conaffinity=CONTACT_LOOSE,
                condim=3,
                friction=[0.4, 0.005, 0.0001],
                solref=[0.004, 1.0],
            )

    @staticmethod
    def _walls(
        body: mujoco.MjsBody, name: str, size: np.ndarray, wall: float, axis: int, centre: np.ndarray
    ) -> None:
        """An open container: a bottom at -size[axis]/2 along ``axis`` and four side walls."""
        half = size / 2
        others = [a for a in range(3) if a != axis]
        parts = []
        bottom_pos = centre.copy()
        bottom_pos[axis] -= half[axis] - wall / 2
        bottom_size = half.copy()
        bottom_size[axis] = wall / 2
        parts.append(("bottom", bottom_pos, bottom_size))
        for k, a in enumerate(others):
            b = others[1 - k]
            for sign in (-1, 1):
                pos = centre.copy()
                pos[a] += sign * (half[a] - wall / 2)
                sz = half.copy()
                sz[a] = wall / 2
                if k == 1:  # the second pair fits between the first
                    sz[b] = half[b] - wall
                parts.append((f"{'xyz'[a]}{'-' if sign < 0 else '+'}", pos, sz))
        for label, pos, sz in parts:
            body.add_geom(
                name=f"{name}_{label}",
                type=mujoco.mjtGeom.mjGEOM_BOX,
                pos=list(pos),
                size=list(sz),
                material=f"pour_{name}",
                contype=_LOOSE_AND_SOLID,
                conaffinity=_LOOSE_AND_SOLID,
                mass=0.02 if name == "cup" else 0.1,
                friction=[0.5, 0.005, 0.0001],
            )

    # -- state -----------------------------------------------------------------------
    def _resolve(self, model: mujoco.MjModel) -> None:
        if self._model_id == id(model):
            return
        obj = mujoco.mjtObj
        self._bowl = mujoco.mj_name2id(model, obj.mjOBJ_BODY, "bowl")
        self._cup = mujoco.mj_name2id(model, obj.mjOBJ_BODY, "cup")
        joints = [mujoco.mj_name2id(model, obj.mjOBJ_JOINT, f"bean{i}_free") for i in range(self.n_beans)]
        self._bean_qpos = model.jnt_qposadr[joints]
        self._bean_dof = model.jnt_dofadr[joints]
        self._model_id = id(model)

    def bean_grid(self) -> np.ndarray:
        """Starting bean centres, shape (n_beans, 3), cup coordinates: layers of 4 x 4 from the bottom up."""
        step = 2 * BEAN_RADIUS + 0.001
        inner = CUP_SIZE[1] - 2 * CUP_WALL
        per_row = int((inner - step / 2) // step)  # room for the half-step layer shift
        offsets = (np.arange(per_row) - (per_row - 1) / 2) * step
        out = []
        layer = 0
        while len(out) < self.n_beans:
            # Alternate layers shift by half a step so the grid packs a little (and is not a column stack).
            shift = 0.25 * step * (1 if layer % 2 else -1)
            along = -CUP_SIZE[0] / 2 + CUP_WALL + BEAN_RADIUS + 0.0005 + layer * step
            for a in offsets:
                for b in offsets:
                    if len(out) < self.n_beans:
                        out.append([along, a + shift, b + shift])
            layer += 1
        return np.array(out)

    def bowl_grid(self) -> np.ndarray:
        """Bean centres of a filled bowl in bowl coordinates, shape (n_beans, 3): a layer on its bottom.

        Bowl coordinates: origin at the centre of the bowl's bottom face on the table, z up.  At most
        8 x 8 beans, 2.2 cm apart (0.8 cm gaps): every centre lies well inside the interior.
        """
        per_row = int(np.ceil(np.sqrt(self.n_beans)))
        offsets = (np.arange(per_row) - (per_row - 1) / 2) * BOWL_BEAN_STEP
        z = BOWL_WALL + BEAN_RADIUS + 0.0005
        return np.array([[a, b, z] for a in offsets for b in offsets][: self.n_beans])

    def reset(self, world: Physics) -> None:
        model, data = world.model, world.data
        self._resolve(model)
        mujoco.mj_kinematics(model, data)
        holder, grid = (self._bowl, self.bowl_grid()) if self.filled else (self._cup, self.bean_grid())
        rot = data.xmat[holder].reshape(3, 3)
        centres = grid @ rot.T + data.xpos[holder]
        for i, c in enumerate(centres):
            a = self._bean_qpos[i]
            data.qpos[a : a + 3] = c
            data.qpos[a + 3 : a + 7] = [1.0, 0.0, 0.0, 0.0]
            d = self._bean_dof[i]
            data.qvel[d : d + 6] = 0.0

    def after_step(self, world: Physics) -> None:
        del world

    def bean_positions(self, world: Physics) -> np.ndarray:
        """Bean centres, shape (n_beans, 3), robot frame."""
        self._resolve(world.model)
        q = world.data.qpos
        return np.stack([q[a : a + 3] for a in self._bean_qpos])

    def _in_box(
        self, world: Physics, body: int, size: np.ndarray, wall: float, axis: int, centre: np.ndarray
    ) -> np.ndarray:
        d = world.data
        local = (self.bean_positions(world) - d.xpos[body]) @ d.xmat[body].reshape(3, 3) - centre
        half = size / 2 - wall
        inside = np.ones(len(local), dtype=bool)
        for a in range(3):
            if a == axis:
                inside &= (local[:, a] > -size[a] / 2 + wall) & (local[:, a] < size[a] / 2)
            else:
                inside &= np.abs(local[:, a]) < half[a]
        return inside

    def beans_in_bowl(self, world: Physics) -> np.ndarray:
        """Mask, shape (n_beans,): bean centre inside the bowl's interior volume."""
        self._resolve(world.model)
        return self._in_box(world, self._bowl, BOWL_SIZE, BOWL_WALL, 2, np.array([0, 0, BOWL_SIZE[2] / 2]))

    def beans_in_cup(self, world: Physics) -> np.ndarray:
        """Mask, shape (n_beans,): bean centre inside the cup's interior volume."""
        self._resolve(world.model)
        return self._in_box(world, self._cup, CUP_SIZE, CUP_WALL, 0, np.zeros(3))

    def object_pose(self, world: Physics) -> np.ndarray:
        self._resolve(world.model)
        d = world.data
        centre = d.xpos[self._bowl] + d.xmat[self._bowl].reshape(3, 3) @ np.array([0, 0, BOWL_SIZE[2] / 2])
        x = d.xmat[self._bowl].reshape(3, 3)[:, 0]
        return np.concatenate([centre, yaw_quat(float(np.arctan2(x[1], x[0])))])

    def object_size(self, world: Physics) -> np.ndarray:
        """Full side lengths, shape (3,), of the bowl's upright bounding box."""
        del world
        return BOWL_SIZE.copy()

    def outcome(self, world: Physics) -> Outcome:
        in_bowl = int(self.beans_in_bowl(world).sum())
        in_cup = int(self.beans_in_cup(world).sum())
        n = self.n_beans
        spilled = n - in_bowl - in_cup
        frac = in_bowl / n
        q = {"beans_in_bowl": float(in_bowl), "beans_in_cup": float(in_cup), "beans_spilled": float(spilled),
             "beans_total": float(n), "fraction_in_bowl": frac}
        if frac >= SUCCESS_FRACTION:
            return Outcome(True, q, f"{in_bowl} of {n} beans in the bowl")
        return Outcome(False, q, f"only {in_bowl} of {n} beans in the bowl (needs {SUCCESS_FRACTION:.0%}); "
                                 f"{in_cup} still in the cup, {spilled} spilled")

    def home_pose(self) -> np.ndarray | None:
        """None: the arm's ready pose (fingers down) holds the cup upright."""
        return None
