"""Which MJCF arm the World uses, and where its joints and actuators live in a compiled model.

keylfd ships its own 7-DOF arm (``assets/arm.xml``, Panda kinematics built from
primitive geoms).  A user's own arm is described by an :class:`ArmSpec`: the
MJCF file, the names of its arm joints (each driven by an affine position
actuator: ``general`` with ``biastype="affine"`` or ``position``), the
end-effector site, the hand body where tools attach, and the gripper
actuator(s).
"""

from __future__ import annotations

from dataclasses import dataclass
from importlib import resources
from pathlib import Path

import mujoco
import numpy as np

from keylfd.errors import SimulationError

#: Franka's "ready" configuration: hand pointing down above the table's near edge.
PANDA_READY = (0.0, -np.pi / 4, 0.0, -3 * np.pi / 4, 0.0, np.pi / 2, np.pi / 4)
#: Joint velocity limits in rad/s from Franka's published limits.
PANDA_VELOCITY_LIMITS = (2.175, 2.175, 2.175, 2.175, 2.61, 2.61, 2.61)
#: Joint types an arm joint may have (one position actuator each).
_MOVABLE = (int(mujoco.mjtJoint.mjJNT_HINGE), int(mujoco.mjtJoint.mjJNT_SLIDE))


def default_arm_xml() -> Path:
    """Path of keylfd's own arm model."""
    return Path(str(resources.files("keylfd.sim") / "assets" / "arm.xml"))


@dataclass(frozen=True)
class ArmSpec:
    """An MJCF arm for the World.

    Parameters
    ----------
    xml_path : str or Path
        MJCF file; the World is built on top of it (its worldbody gets the table,
        camera and scene), so it should contain the arm only.  The arm's base is
        the robot frame origin.
    joint_names : tuple of str
        The arm joints (not the fingers), base to tip.
    ee_site : str
        End-effector site; z-axis out of the hand.
    hand_body : str
        Body tools are attached to (e.g. the cup of the pour scene).
    finger_actuators : tuple of str
        Gripper actuator(s); all get the same control value.
    hand_open, hand_closed : float or None
        Gripper control values for open / closed; default: the actuator's
        ctrlrange upper / lower bound.
    home_qpos : tuple of float or None
        Arm joint start configuration; default: the model's keyframe ``"home"``
        if it has one, else ``qpos0`` clipped to the joint limits.
    velocity_limits : tuple of float or None
        Joint speed limits (rad/s) for the IK; default 2 rad/s each.
    """

    xml_path: str | Path
    joint_names: tuple[str, ...]
    ee_site: str
    hand_body: str
    finger_actuators: tuple[str, ...] = ()
    hand_open: float | None = None
    hand_closed: float | None = None
    home_qpos: tuple[float, ...] | None = None
    velocity_limits: tuple[float, ...] | None = None

    @classmethod
    def default(cls) -> ArmSpec:
        """keylfd's own Panda-like arm."""
        return cls(
            xml_path=default_arm_xml(),
            joint_names=tuple(f"joint{i}" for i in range(1, 8)),
            ee_site="ee",
            hand_body="hand",
            finger_actuators=("hand",),
            hand_open=0.04,
            hand_closed=0.0,
            home_qpos=PANDA_READY,
            velocity_limits=PANDA_VELOCITY_LIMITS,
        )


@dataclass(frozen=True, eq=False)
class ArmBinding:
    """Indices of an :class:`ArmSpec` in one compiled model.

    Attributes
    ----------
    qpos_adr, dof_adr : array of int, shape (n,)
        Addresses of the arm joints in ``qpos`` / ``qvel``.
    actuators : array of int, shape (n,)
        Position actuator of every arm joint.
    kp, kv : array, shape (n,)
        Their stiffness and damping (``gain = kp``, ``bias = -kp q - kv qdot``).
    fingers : array of int
        Gripper actuators.
    lower, upper : array, shape (n,)
        Joint limits.
    ee_site, hand_body : int
    """

    spec: ArmSpec
    qpos_adr: np.ndarray
    dof_adr: np.ndarray
    actuators: np.ndarray
    kp: np.ndarray
    kv: np.ndarray
    fingers: np.ndarray
    lower: np.ndarray
    upper: np.ndarray
    ee_site: int
    hand_body: int
    hand_open: float
    hand_closed: float

    @classmethod
    def bind(cls, model: mujoco.MjModel, spec: ArmSpec) -> ArmBinding:
        """Look the arm up in ``model``; :class:`SimulationError` names what is missing."""
        where = f"arm {Path(spec.xml_path).name}"
        joints = [_id(model, mujoco.mjtObj.mjOBJ_JOINT, n, where, "joint") for n in spec.joint_names]
        if not joints:
            raise SimulationError(f"{where}: joint_names is empty")
        for j, name in zip(joints, spec.joint_names):
            if int(model.jnt_type[j]) not in _MOVABLE:
                raise SimulationError(f"{where}: joint {name!r} must be a hinge or slide joint")
        acts = []
        for j, name in zip(joints, spec.joint_names):
            found = [
                a
                for a in range(model.nu)
                if int(model.actuator_trntype[a]) == int(mujoco.mjtTrn.mjTRN_JOINT)
                and model.actuator_trnid[a, 0] == j
            ]
            pos = [
                a
                for a in found
                if int(model.actuator_biastype[a]) == int(mujoco.mjtBias.mjBIAS_AFFINE)
                and model.actuator_biasprm[a, 1] < 0
                and abs(model.actuator_gainprm[a, 0] + model.actuator_biasprm[a, 1])
                < 1e-9 * model.actuator_gainprm[a, 0]
            ]
            if len(pos) != 1:
                raise SimulationError(
                    f"{where}: joint {name!r} needs exactly one position actuator, found {len(pos)}"
                )
            acts.append(pos[0])
        acts_a = np.array(acts)
        actuator = mujoco.mjtObj.mjOBJ_ACTUATOR
        fingers = np.array(
            [_id(model, actuator, n, where, "finger actuator") for n in spec.finger_actuators], dtype=int
        )
        lo_c = float(model.actuator_ctrlrange[fingers[0], 0]) if len(fingers) else 0.0
        hi_c = float(model.actuator_ctrlrange[fingers[0], 1]) if len(fingers) else 0.0
        home = spec.home_qpos
        if home is not None and len(home) != len(joints):
            raise SimulationError(f"{where}: home_qpos has {len(home)} values for {len(joints)} joints")
        if spec.velocity_limits is not None and len(spec.velocity_limits) != len(joints):
            raise SimulationError(
                f"{where}: velocity_limits has {len(spec.velocity_limits)} values for {len(joints)} joints"
            )
        return cls(
            spec=spec,
            qpos_adr=model.jnt_qposadr[joints].copy(),
            dof_adr=model.jnt_dofadr[joints].copy(),
            actuators=acts_a,
            kp=model.actuator_gainprm[acts_a, 0].copy(),
            kv=-model.actuator_biasprm[acts_a, 2].copy(),
            fingers=fingers,
            lower=model.jnt_range[joints, 0].copy(),
            upper=model.jnt_range[joints, 1].copy(),
            ee_site=_id(model, mujoco.mjtObj.mjOBJ_SITE, spec.ee_site, where, "ee site"),
            hand_body=_id(model, mujoco.mjtObj.mjOBJ_BODY, spec.hand_body, where, "hand body"),
            hand_open=hi_c if spec.hand_open is None else float(spec.hand_open),
            hand_closed=lo_c if spec.hand_closed is None else float(spec.hand_closed),
        )

    @property
    def n(self) -> int:
        return len(self.qpos_adr)

    def home(self, model: mujoco.MjModel) -> np.ndarray:
        """Arm start configuration, shape (n,)."""
        if self.spec.home_qpos is not None:
            return np.asarray(self.spec.home_qpos, dtype=float)
        key = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_KEY, "home")
        q = model.key_qpos[key][self.qpos_adr] if key >= 0 else model.qpos0[self.qpos_adr]
        return np.clip(q, self.lower, self.upper)

    def finger_joints(self, model: mujoco.MjModel) -> list[tuple[int, float]]:
        """The joints the gripper actuators move, each with its transmission's divisor: ``(joint id, c)``.

        A set-point ``u`` puts each joint at ``u / c``: ``c = 1`` for an actuator on a joint; for one
        on a fixed tendon (``u`` is then the tendon's length), ``c`` is the sum of the tendon's coefficients.
        """
        out: list[tuple[int, float]] = []
        for a in self.fingers:
            trn, tid = int(model.actuator_trntype[a]), int(model.actuator_trnid[a, 0])
            if trn == int(mujoco.mjtTrn.mjTRN_JOINT):
                out.append((tid, 1.0))
            elif trn == int(mujoco.mjtTrn.mjTRN_TENDON):
                adr, num = model.tendon_adr[tid], model.tendon_num[tid]
                coef = float(model.wrap_prm[adr : adr + num].sum())
                for w in range(adr, adr + num):
                    if int(model.wrap_type[w]) == int(mujoco.mjtWrap.mjWRAP_JOINT):
                        out.append((int(model.wrap_objid[w]), coef))
        return out

    def finger_dofs(self, model: mujoco.MjModel) -> np.ndarray:
        """Dof addresses, shape (f,), of the joints the gripper actuators move (see :meth:`finger_joints`)."""
        return np.array([int(model.jnt_dofadr[j]) for j, _ in self.finger_joints(model)], dtype=int)


def _id(model: mujoco.MjModel, kind: mujoco.mjtObj, name: str, where: str, what: str) -> int:
    i = mujoco.mj_name2id(model, kind, name)
    if i < 0:
        raise SimulationError(f"{where}: no {what} named {name!r}")
    return int(i)
