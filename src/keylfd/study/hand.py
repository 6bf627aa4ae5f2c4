"""The teacher's body in the simulated world: a hand (palm and forearm), an upper body and their own cup.

:class:`WithTeacherHand` wraps a task scene and adds mocap bodies the protocol
moves: the palm sits on the arm while the teacher guides it and at the lid's
edge or around the cup in goal-only demonstrations, its forearm reaching out of
the camera's view, so perception rejects it as an intruder but it occludes what
lies below; the upper-body slab is for leaning right over the object; the cup
is the teacher's own for goal-only pours.  None of them collides with the arm.
"""

from __future__ import annotations

import mujoco
import numpy as np

from keylfd import poses
from keylfd.sim.scene import CONTACT_DEFAULT, CONTACT_LOOSE
from keylfd.sim.scenes import pour
from keylfd.study.collect.teachers import PARKED

#: Body of the teacher's hand in the simulated world.
HAND_BODY = "teacher_hand"
LEAN_BODY = "teacher_lean"
CUP_BODY = "teacher_cup"
CUP_COLOUR = (0.9, 0.45, 0.1, 1.0)
#: The robot's cup in its tool frame (the ee site is 0.1034 m out along the hand's z, same axes).
CUP_IN_TOOL = np.concatenate([pour.CUP_IN_HAND - [0.0, 0.0, 0.1034], pour.CUP_QUAT_IN_HAND])
SKIN = (0.86, 0.68, 0.55, 1.0)
SLEEVE = (0.25, 0.25, 0.3, 1.0)


class WithTeacherHand:
    """A scene with the teacher's hand added: a mocap palm slab and a forearm leaving the view.

    Everything else is the wrapped scene's (attributes are forwarded).  The hand
    has no collisions: goal-only demonstrations move the object kinematically
    and the hand only shows (and occludes) where it is.

    Parameters
    ----------
    scene : keylfd.sim.scene.Scene
    hand_size : (float, float)
        Half-lengths of the palm.
    """

    def __init__(self, scene, hand_size: tuple[float, float] = (0.08, 0.045)):
        self._scene = scene
        self.name = scene.name
        self.hand_size = tuple(float(v) for v in hand_size)
        self._mocap: tuple[int, int] = (0, 0)
        self._model_id: int | None = None
        if getattr(scene, "after_every_physics_step", False):
            self.after_every_physics_step = True

    def __getattr__(self, item):
        return getattr(self._scene, item)

    def build(self, spec: mujoco.MjSpec, hand: mujoco.MjsBody, rng: np.random.Generator) -> None:
        self._scene.build(spec, hand, rng)
        body = spec.worldbody.add_body(name=HAND_BODY, mocap=True, pos=list(PARKED))
        lx, wy = self.hand_size
        none = {"contype": 0, "conaffinity": 0}
        body.add_geom(name="teacher_palm", type=mujoco.mjtGeom.mjGEOM_BOX, size=[lx, wy, 0.015],
                      rgba=list(SKIN), **none)
        # Forearm: from the palm's +x end up and out, far enough to cross the image border.
        body.add_geom(name="teacher_forearm", type=mujoco.mjtGeom.mjGEOM_BOX, pos=[lx + 0.35, 0, 0.16],
                      size=[0.38, 0.045, 0.035], euler=[0, -0.42 if not spec.compiler.degree else -24.0, 0],
                      rgba=list(SLEEVE), **none)
        if self._scene.name == "pour":
            self._add_cup(spec)
        # Leaning over the table: shoulder and upper body, from over the object out of the view.
        lean = spec.worldbody.add_body(name=LEAN_BODY, mocap=True, pos=list(PARKED))
        lean.add_geom(name="teacher_upper_body", type=mujoco.mjtGeom.mjGEOM_BOX, pos=[0.35, 0, 0],
                      size=[0.5, 0.25, 0.04], rgba=list(SLEEVE), **none)

    @staticmethod
    def _add_cup(spec: mujoco.MjSpec) -> None:
        """The teacher's own cup (pour, goal-only): the robot's cup's shape, a mocap body, in cup coordinates."""
        cup = spec.worldbody.add_body(name=CUP_BODY, mocap=True, pos=list(PARKED + [0.3, 0.0, 0.0]))
        half, w = pour.CUP_SIZE / 2, pour.CUP_WALL / 2
        walls = [([-half[0] + w, 0, 0], [w, half[1], half[2]]),
                 ([0, half[1] - w, 0], [half[0], w, half[2]]), ([0, -half[1] + w, 0], [half[0], w, half[2]]),
                 ([0, 0, half[2] - w], [half[0], half[1] - 2 * w, w]),
                 ([0, 0, -half[2] + w], [half[0], half[1] - 2 * w, w])]
        bits = CONTACT_DEFAULT | CONTACT_LOOSE
        for k, (pos, size) in enumerate(walls):
            cup.add_geom(name=f"teacher_cup{k}", type=mujoco.mjtGeom.mjGEOM_BOX, pos=pos, size=size,
                         rgba=list(CUP_COLOUR), contype=bits, conaffinity=bits, friction=[0.5, 0.005, 0.0001])

    def place_cup(self, world, tool_pose: np.ndarray) -> None:
        """Put the teacher's cup where the robot's cup would be with its tool at ``tool_pose`` (7,)."""
        cup = poses.compose(tool_pose, CUP_IN_TOOL)
        m = int(world.model.body_mocapid[mujoco.mj_name2id(world.model, mujoco.mjtObj.mjOBJ_BODY, CUP_BODY)])
        world.data.mocap_pos[m] = cup[:3]
        world.data.mocap_quat[m] = cup[3:]

    def take_beans(self, world, tool_pose: np.ndarray) -> None:
        """The teacher fills their cup: the cup at ``tool_pose``'s place, the beans (all of them) moved into it."""
        self.place_cup(world, tool_pose)
        mujoco.mj_kinematics(world.model, world.data)
        cup = poses.compose(tool_pose, CUP_IN_TOOL)
        centres = poses.object_to_robot(cup, np.hstack([self._scene.bean_grid(),
                                                        np.tile([1.0, 0, 0, 0], (self._scene.n_beans, 1))]))
        for i, c in enumerate(centres):
            j = mujoco.mj_name2id(world.model, mujoco.mjtObj.mjOBJ_JOINT, f"bean{i}_free")
            a, d = world.model.jnt_qposadr[j], world.model.jnt_dofadr[j]
            world.data.qpos[a:a + 7] = [*c[:3], 1.0, 0.0, 0.0, 0.0]
            world.data.qvel[d:d + 6] = 0.0
        mujoco.mj_forward(world.model, world.data)

    def reset(self, world) -> None:
        self._scene.reset(world)
        self.place_hand(world, PARKED, 0.0)
        self.place_body(world, PARKED)

    def after_step(self, world) -> None:
        self._scene.after_step(world)

    def object_pose(self, world) -> np.ndarray:
        return self._scene.object_pose(world)

    def outcome(self, world):
        return self._scene.outcome(world)

    def home_pose(self):
        return self._scene.home_pose()

    def _mocap_ids(self, world) -> tuple[int, int]:
        if self._model_id != id(world.model):
            ids = [mujoco.mj_name2id(world.model, mujoco.mjtObj.mjOBJ_BODY, b) for b in (HAND_BODY, LEAN_BODY)]
            self._mocap = tuple(int(world.model.body_mocapid[b]) for b in ids)
            self._model_id = id(world.model)
        return self._mocap

    def place_hand(self, world, position: np.ndarray, yaw: float) -> None:
        """Put the palm's centre at ``position`` (3,), robot frame, the forearm pointing along ``yaw`` (rad)."""
        m = self._mocap_ids(world)[0]
        world.data.mocap_pos[m] = np.asarray(position, dtype=float)
        world.data.mocap_quat[m] = [np.cos(yaw / 2), 0.0, 0.0, np.sin(yaw / 2)]
        mujoco.mj_kinematics(world.model, world.data)

    def place_body(self, world, position: np.ndarray) -> None:
        """Put the leaning upper body over ``position`` (3,): from 15 cm before it out along +x (across the table)."""
        m = self._mocap_ids(world)[1]
        world.data.mocap_pos[m] = np.asarray(position, dtype=float)
        world.data.mocap_quat[m] = [1.0, 0.0, 0.0, 0.0]
        mujoco.mj_kinematics(world.model, world.data)
