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
from typing import Any

import numpy as np
from scipy.spatial.transform import Rotation, Slerp

from keylfd.robot import STOP, StopExecution, TrackingReport
from keylfd.sim.handle import WorldHandle
from keylfd.sim.ik import Kinematics
from keylfd.sim.plans import Plan

#: Servo gain factor in compliant mode.
COMPLIANT_GAIN = 0.05
#: Seconds the final pose of a motion is held (and tracked) before returning.
SETTLE_TIME = 0.15


class ArmController:
    """Drives the arm servos of one compiled World model.

    Parameters
    ----------
    handle : WorldHandle
        The model and state, the arm's ids and the World's control tick.
    kinematics : Kinematics
        The arm's differential IK (one step per control tick).
    """

    def __init__(self, handle: WorldHandle, kinematics: Kinematics):
        self.handle = handle
        self.kinematics = kinematics
        self.compliant = False
        self.q_cmd = np.zeros(handle.arm.n)
        self._finger_dofs = handle.arm.finger_dofs(handle.model)

    # -- servo set-points ----------------------------------------------------------------

    def hold(self, q: np.ndarray) -> None:
        """Hold arm configuration ``q`` (n,)."""
        arm = self.handle.arm
        self.q_cmd = np.clip(np.asarray(q, dtype=float), arm.lower, arm.upper)
        self.handle.data.ctrl[arm.actuators] = self.q_cmd

    def set_gain_scale(self, scale: float) -> None:
        """Scale both servo gains of every arm joint (1: stiff, :data:`COMPLIANT_GAIN`: compliant)."""
        arm, m = self.handle.arm, self.handle.model
        m.actuator_gainprm[arm.actuators, 0] = arm.kp * scale
        m.actuator_biasprm[arm.actuators, 1] = -arm.kp * scale
        m.actuator_biasprm[arm.actuators, 2] = -arm.kv * scale

    def measured_q(self) -> np.ndarray:
        """Measured arm joint angles, shape (n,)."""
        return self.handle.data.qpos[self.handle.arm.qpos_adr].copy()

    # -- tracking ----------------------------------------------------------------------------

    def run(
        self,
        plan: Plan,
        on_keyframe: Callable[[int], Any] | None = None,
        reachable: bool = True,
        unreachable: tuple[int, ...] = (),
    ) -> TrackingReport:
        """Track ``plan`` and report the largest pose errors against the reference.

        ``on_keyframe(k)`` runs at the first control tick at or after keyframe k's time
        (keyframes at the last sample: after settling); returning :data:`keylfd.robot.STOP`
        or raising :class:`keylfd.robot.StopExecution` stops the motion there.
        """
        h = self.handle
        arm = h.arm
        dt = h.control_dt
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
            len(ticks) - 1 if idx == last else int(np.searchsorted(ticks, t - 1e-9))
            for idx, t in zip(plan.keyframe_index, kf_times)
        ]
        ratio = arm.kv / arm.kp
        data = h.data
        site = arm.ee_site
        observations: list[Any] = []
        next_kf = 0
        max_dp = max_da = 0.0
        stopped = False
        t_start = h.time
        # Keyframes at the very start fire before the arm moves.
        while next_kf < len(kf_tick) and plan.keyframe_index[next_kf] == 0 and len(ticks) > 0:
            stop, obs = self._callback(on_keyframe, next_kf)
            observations.append(obs)
            next_kf += 1
            if stop:
                dur = h.time - t_start
                return self._report(max_dp, max_da, reachable, unreachable, observations, True, dur)
        for k in range(len(ticks)):
            target = np.concatenate([ref_pos[k], ref_quat[k]])
            v = self.kinematics.velocity(self.q_cmd, target, ref_q[k], dt)
            self.q_cmd = np.clip(self.q_cmd + v * dt, arm.lower, arm.upper)
            data.ctrl[arm.actuators] = self.q_cmd + ratio * v
            h.tick()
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
        return self._report(max_dp, max_da, reachable, unreachable, observations, stopped, h.time - t_start)

    @staticmethod
    def _callback(on_keyframe: Callable[[int], Any] | None, k: int) -> tuple[bool, Any]:
        if on_keyframe is None:
            return False, None
        try:
            obs = on_keyframe(k)
        except StopExecution:
            return True, None
        return obs is STOP, obs

    @staticmethod
    def _report(
        dp: float,
        da: float,
        reachable: bool,
        unreachable: tuple[int, ...],
        obs: list[Any],
        stopped: bool,
        dur: float,
    ) -> TrackingReport:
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
        h = self.handle
        if len(h.arm.fingers) == 0:
            return
        h.data.ctrl[h.arm.fingers] = value
        joints = self._finger_dofs
        t0 = h.time
        while h.time - t0 < max_time:
            h.tick()
            if h.time - t0 >= min_time and (len(joints) == 0 or np.abs(h.data.qvel[joints]).max() < 1e-3):
                break

