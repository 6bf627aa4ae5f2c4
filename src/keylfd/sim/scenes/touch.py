"""``touch`` (the practice skill): touch two blocks in a given order.

Two 4 cm cubes (free joints, 0.1 kg each) stand ``SPACING`` apart: the first
(red) at -SPACING/2 along the placement's x, the second (blue) at +SPACING/2.
The World calls :meth:`TouchScene.after_step`, which records, from MuJoCo's
contact list, the order in which any geom of the hand (hand body and its
fingers, and whatever is attached to them) first touches each block.

Object of attention: the pair of blocks.  Object frame: centre of the upright
bounding box of both blocks, z up, x from the first block to the second (the
longer footprint side).

Success: the hand touched the first block, then the second, and the second
not before the first.
"""

from __future__ import annotations

import mujoco
import numpy as np

from keylfd.sim.handle import Physics
from keylfd.sim.layout import TABLE_TOP_Z
from keylfd.sim.scene import Outcome, box_geom_corners, subtree_geoms, upright_box_pose, yaw_quat
from keylfd.sim.scenes.placements import PlacedScene, TablePlacement

BLOCK = 0.04
SPACING = 0.20
BLOCK_MASS = 0.1
COLOURS = ((0.85, 0.15, 0.15, 1.0), (0.15, 0.3, 0.85, 1.0))


class TouchScene(PlacedScene):
    """The practice skill's scene.

    Parameters
    ----------
    pose : int
        1 side by side (along y), 2 one behind the other (along x), 3 diagonal.
    seed : int or None
        If given, the pose jitter comes from this seed instead of the World's generator.
    jitter : bool
        False places the blocks exactly at the nominal pose.
    """

    name = "touch"

    def __init__(self, pose: int = 1, seed: int | None = None, jitter: bool = True):
        super().__init__(pose, seed, jitter)
        self.hand_name_: str | None = None
        self.touched_: list[int] = []
        self._model_id: int | None = None

    def block_positions(self, placement_: TablePlacement | None = None) -> np.ndarray:
        """Nominal block centres, shape (2, 3), robot frame, of a placement (default: the built one)."""
        p = placement_ or self.placement_ or self.nominal
        d = np.array([np.cos(p.yaw), np.sin(p.yaw), 0.0]) * SPACING / 2
        c = np.array([p.xy[0], p.xy[1], TABLE_TOP_Z + BLOCK / 2])
        return np.stack([c - d, c + d])

    def build(self, spec: mujoco.MjSpec, hand: mujoco.MjsBody, rng: np.random.Generator) -> None:
        self._place(rng)
        self.hand_name_ = hand.name
        for i, (centre, rgba) in enumerate(zip(self.block_positions(), COLOURS)):
            spec.add_material(name=f"touch_block{i}", rgba=list(rgba))
            quat = list(yaw_quat(self.placement_.yaw))
            body = spec.worldbody.add_body(name=f"block{i}", pos=list(centre), quat=quat)
            body.add_freejoint(name=f"block{i}_free")
            body.add_geom(
                name=f"block{i}",
                type=mujoco.mjtGeom.mjGEOM_BOX,
                size=[BLOCK / 2] * 3,
                mass=BLOCK_MASS,
                material=f"touch_block{i}",
                friction=[0.8, 0.005, 0.0001],
            )

    def _resolve(self, model: mujoco.MjModel) -> None:
        if self._model_id == id(model):
            return
        obj = mujoco.mjtObj
        self._blocks = np.array([mujoco.mj_name2id(model, obj.mjOBJ_GEOM, f"block{i}") for i in range(2)])
        self._free = [mujoco.mj_name2id(model, obj.mjOBJ_JOINT, f"block{i}_free") for i in range(2)]
        hand = mujoco.mj_name2id(model, obj.mjOBJ_BODY, self.hand_name_ or "hand")
        is_hand = np.zeros(model.ngeom, dtype=bool)
        is_hand[subtree_geoms(model, hand)] = True
        self._is_hand = is_hand
        self._model_id = id(model)

    def reset(self, world: Physics) -> None:
        model, data = world.model, world.data
        self._resolve(model)
        q = yaw_quat((self.placement_ or self.nominal).yaw)
        for j, centre in zip(self._free, self.block_positions()):
            a, d = model.jnt_qposadr[j], model.jnt_dofadr[j]
            data.qpos[a : a + 3] = centre
            data.qpos[a + 3 : a + 7] = q
            data.qvel[d : d + 6] = 0.0
        self.touched_ = []

    def after_step(self, world: Physics) -> None:
        self._resolve(world.model)
        data = world.data
        n = data.ncon
        if n == 0:
            return
        g1 = data.contact.geom1[:n]
        g2 = data.contact.geom2[:n]
        for i, block in enumerate(self._blocks):
            if i in self.touched_:
                continue
            hit = ((g1 == block) & self._is_hand[g2]) | ((g2 == block) & self._is_hand[g1])
            if hit.any():
                self.touched_.append(i)

    def object_pose(self, world: Physics) -> np.ndarray:
        self._resolve(world.model)
        m, d = world.model, world.data
        centres = d.geom_xpos[self._blocks]
        pose, _ = upright_box_pose(box_geom_corners(m, d, self._blocks), centres[1] - centres[0])
        return pose

    def outcome(self, world: Physics) -> Outcome:
        order = list(self.touched_)
        q = {"touched_first": float(0 in order), "touched_second": float(1 in order),
             "touched_in_order": float(order[:2] == [0, 1])}
        if order[:2] == [0, 1]:
            return Outcome(True, q, "touched the red block, then the blue one")
        if not order:
            return Outcome(False, q, "touched neither block")
        if order[0] == 1:
            return Outcome(False, q, "touched the blue block before the red one")
        return Outcome(False, q, "touched the red block but not the blue one")

    def home_pose(self) -> np.ndarray | None:
        return None
