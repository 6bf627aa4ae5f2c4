"""End-effector tracking controller of the simulated arm.

Control loop (every ``substeps`` physics steps, i.e. 100 Hz at the default
2 ms timestep and 5 substeps):

1. the reference pose at the tick's time is interpolated from the plan
   (positions linearly, orientations by slerp);
2. one differential-IK step (mink, :meth:`Kinematics.velocity`) moves the
   *commanded* configuration ``q_cmd`` towards it within joint position and
   velocity limits; the posture reference is the plan's pre-solved
   configuration, so the executed arm shape is the one checked for reachability;
3. the joint position servos get ``q_cmd + (kv / kp) * v``: with the affine
   servo force ``kp (ctrl - q) - kv qdot`` this equals
   ``kp (q_cmd - q) + kv (v - qdot)``, a PD law with velocity feed-forward, so
   the arm does not lag the reference by ``kv / kp * v``.

Gravity is compensated by MuJoCo (``gravcomp`` on the arm bodies).  Compliant
mode scales both servo gains down by :data:`COMPLIANT_GAIN` (the arm yields to
contacts as a gravity-compensated arm held by a teacher does).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np
from scipy.spatial.transform import Rotation, Slerp

from keylfd.robot import STOP, StopExecution, TrackingReport

if TYPE_CHECKING:
    from keylfd.sim.world import World

#: Servo gain factor in compliant mode.
COMPLIANT_GAIN = 0.05
#: Seconds the final pose of a motion is held (and tracked) before returning.
SETTLE_TIME = 0.15


@dataclass(frozen=True, eq=False)
class Plan:
    """A motion to execute: end-effector poses at times, optionally with pre-solved joints.

    Attributes
    ----------
    times : array, shape (S,)
        Strictly increasing, seconds from the start of the motion (``times[0] == 0``).
    poses : array, shape (S, 7)
        Robot-frame poses, unit quaternions with continuous signs.
    keyframe_index : array of int, shape (K,)
    q : array, shape (S, n) or None
        IK solution of every pose (the posture reference); None: hold the current one.
    """

    times: np.ndarray
    poses: np.ndarray
    keyframe_index: np.ndarray
    q: np.ndarray | None = None


def straight_line(start: np.ndarray, goal: np.ndarray, speed: float, angular_speed: float, dt: float = 0.05) -> Plan:
    """Quintic-timed straight line (slerp in orientation) from ``start`` to ``goal`` (both (7,)).

    The duration makes the peak speed ``speed`` m/s and ``angular_speed`` rad/s.
    """
    dist = float(np.linalg.norm(goal[:3] - start[:3]))
    r0 = Rotation.from_quat(start[3:], scalar_first=True)
    r1 = Rotation.from_quat(goal[3:], scalar_first=True)
    angle = float((r0.inv() * r1).magnitude())
    duration = max(1.875 * dist / speed, 1.875 * angle / angular_speed, 0.1)
    n = max(2, int(np.ceil(duration / dt)) + 1)
    times = np.linspace(0.0, duration, n)
    tau = times / duration
    s = 10 * tau**3 - 15 * tau**4 + 6 * tau**5
    pos = start[:3] + s[:, None] * (goal[:3] - start[:3])
    rots = Slerp([0.0, 1.0], Rotation.concatenate([r0, r1]))(s)
    quats = _continuous(rots.as_quat(scalar_first=True))
    return Plan(times, np.concatenate([pos, quats], axis=1), np.array([0, n - 1]))


def _continuous(q: np.ndarray) -> np.ndarray:
    q = q.copy()
    for i in range(1, len(q)):
        if np.dot(q[i - 1], q[i]) < 0:
            q[i] = -q[i]
    return q


class ArmController:
    """Drives the World's arm servos; one instance per World."""

    def __init__(self, world: World):
        self.world = world
        self.compliant = False
        self.q_cmd = np.zeros(world.arm.n)

    # -- servo set-points ----------------------------------------------------------------

    def hold(self, q: np.ndarray) -> None:
        """Hold arm configuration ``q`` (n,)."""
        self.q_cmd = np.clip(np.asarray(q, dtype=float), self.world.arm.lower, self.world.arm.upper)
        self.world.data.ctrl[self.world.arm.actuators] = self.q_cmd

    def set_gain_scale(self, scale: float) -> None:
        arm, m = self.world.arm, self.world.model
        m.actuator_gainprm[arm.actuators, 0] = arm.kp * scale
        m.actuator_biasprm[arm.actuators, 1] = -arm.kp * scale
        m.actuator_biasprm[arm.actuators, 2] = -arm.kv * scale

    def measured_q(self) -> np.ndarray:
        return self.world.data.qpos[self.world.arm.qpos_adr].copy()

    # -- tracking ----------------------------------------------------------------------------

    def run(
        self,
        plan: Plan,
        on_keyframe: Callable[[int, Any], Any] | None = None,
        reachable: bool = True,
        unreachable: tuple[int, ...] = (),
    ) -> TrackingReport:
        """Track ``plan`` and report the largest pose errors against the reference.

        ``on_keyframe(k, world)`` runs at the first control tick at or after
        keyframe k's time (keyframes at the last sample: after settling).
        """
        w = self.world
        arm = w.arm
        dt = w.control_dt
        duration = float(plan.times[-1])
        n_move = int(np.ceil(duration / dt - 1e-9))
        n_settle = int(np.ceil(SETTLE_TIME / dt))
        ticks = np.minimum(np.arange(1, n_move + n_settle + 1) * dt, duration)
        ref_pos = np.stack([np.interp(ticks, plan.times, plan.poses[:, i]) for i in range(3)], axis=1)
        if len(plan.times) > 1:
            ref_rot = Slerp(plan.times, Rotation.from_quat(plan.poses[:, 3:], scalar_first=True))(ticks)
        else:
            ref_rot = Rotation.from_quat(np.repeat(plan.poses[:1, 3:], len(ticks), 0), scalar_first=True)
        ref_quat = ref_rot.as_quat(scalar_first=True)
        ref_mat = ref_rot.as_matrix()
        if plan.q is not None:
            ref_q = np.stack([np.interp(ticks, plan.times, plan.q[:, j]) for j in range(arm.n)], axis=1)
        else:
            ref_q = np.repeat(self.q_cmd[None], len(ticks), axis=0)
        kf_times = plan.times[plan.keyframe_index]
        last = len(plan.times) - 1
        kf_tick = [
            len(ticks) - 1 if idx == last else int(np.searchsorted(ticks, t - 1e-9)) for idx, t in zip(plan.keyframe_index, kf_times)
        ]
        ratio = arm.kv / arm.kp
        data = w.data
        site = arm.ee_site
        observations: list[Any] = []
        next_kf = 0
        max_dp = max_da = 0.0
        stopped = False
        t_start = w.time
        # Keyframes at the very start fire before the arm moves.
        while next_kf < len(kf_tick) and plan.keyframe_index[next_kf] == 0 and len(ticks) > 0:
            stop, obs = self._callback(on_keyframe, next_kf)
            observations.append(obs)
            next_kf += 1
            if stop:
                return self._report(max_dp, max_da, reachable, unreachable, observations, True, w.time - t_start)
        for k in range(len(ticks)):
            target = np.concatenate([ref_pos[k], ref_quat[k]])
            v = w.kinematics.velocity(self.q_cmd, target, ref_q[k], dt)
            self.q_cmd = np.clip(self.q_cmd + v * dt, arm.lower, arm.upper)
            data.ctrl[arm.actuators] = self.q_cmd + ratio * v
            w._advance(w.control_substeps)
            dp = float(np.linalg.norm(data.site_xpos[site] - ref_pos[k]))
            r = data.site_xmat[site].reshape(3, 3)
            da = float(np.arccos(np.clip((np.trace(r.T @ ref_mat[k]) - 1.0) / 2.0, -1.0, 1.0)))
            max_dp, max_da = max(max_dp, dp), max(max_da, da)
            while next_kf < len(kf_tick) and kf_tick[next_kf] <= k:
                stop, obs = self._callback(on_keyframe, next_kf)
                observations.append(obs)
                next_kf += 1
                if stop:
                    stopped = True
                    break
            if stopped:
                self.hold(self.measured_q())
                break
        data.ctrl[arm.actuators] = self.q_cmd
        return self._report(max_dp, max_da, reachable, unreachable, observations, stopped, w.time - t_start)

    def _callback(self, on_keyframe: Callable[[int, Any], Any] | None, k: int) -> tuple[bool, Any]:
        if on_keyframe is None:
            return False, None
        try:
            obs = on_keyframe(k, self.world)
        except StopExecution:
            return True, None
        return obs is STOP, obs

    @staticmethod
    def _report(dp: float, da: float, reachable: bool, unreachable: tuple[int, ...], obs: list[Any], stopped: bool, dur: float) -> TrackingReport:
        return TrackingReport(
            max_position_error=dp,
            max_orientation_error=da,
            reachable=reachable,
            unreachable=unreachable,
            observations=tuple(obs),
            stopped_early=stopped,
            executed=True,
            duration=dur,
        )

    # -- gripper ------------------------------------------------------------------------------

    def actuate_hand(self, value: float, max_time: float = 1.0, min_time: float = 0.2) -> None:
        """Set the gripper servo to ``value`` and simulate until the fingers stop (or ``max_time``)."""
        w = self.world
        arm = w.arm
        if len(arm.fingers) == 0:
            return
        w.data.ctrl[arm.fingers] = value
        joints = _finger_dofs(w)
        t0 = w.time
        while w.time - t0 < max_time:
            w._advance(w.control_substeps)
            if w.time - t0 >= min_time and (len(joints) == 0 or np.abs(w.data.qvel[joints]).max() < 1e-3):
                break


def _finger_dofs(world: World) -> np.ndarray:
    """Dof addresses of the joints the gripper actuators move (through a joint or a fixed tendon)."""
    import mujoco

    m = world.model
    dofs: list[int] = []
    for a in world.arm.fingers:
        trn, tid = int(m.actuator_trntype[a]), int(m.actuator_trnid[a, 0])
        if trn == int(mujoco.mjtTrn.mjTRN_JOINT):
            dofs.append(int(m.jnt_dofadr[tid]))
        elif trn == int(mujoco.mjtTrn.mjTRN_TENDON):
            adr, num = m.tendon_adr[tid], m.tendon_num[tid]
            for w in range(adr, adr + num):
                if int(m.wrap_type[w]) == int(mujoco.mjtWrap.mjWRAP_JOINT):
                    dofs.append(int(m.jnt_dofadr[m.wrap_objid[w]]))
    return np.array(dofs, dtype=int)
