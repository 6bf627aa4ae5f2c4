"""Inverse kinematics of the arm with mink (QP-based differential IK, solver daqp).

:class:`Kinematics` works on its own copy of the arm model (the arm MJCF alone,
without scene objects or the finger coupling), so that solving never touches
the simulation state.  Two uses:

* :meth:`Kinematics.solve` iterates differential IK to convergence — the
  reachability check of every trajectory pose;
* :meth:`Kinematics.velocity` is one differential-IK step with joint velocity
  limits — the tracking controller, run at the control rate.

Configurations ``q`` here are arm-joint vectors, shape (n,), in the order of
``ArmSpec.joint_names``.
"""

from __future__ import annotations

from dataclasses import dataclass

import mink
import mujoco
import numpy as np

from keylfd.execution.poses import check_pose
from keylfd.sim.arm import ArmBinding, ArmSpec

#: A pose counts as reachable when IK gets within these distances of it.
REACH_POSITION_TOL = 2e-3
REACH_ANGLE_TOL = np.radians(1.0)
_SOLVER = "daqp"


@dataclass(frozen=True)
class IKResult:
    """Outcome of :func:`solve`.

    Attributes
    ----------
    q : array, shape (n,)
        Best arm configuration found (within joint limits).
    position_error : float
        Remaining distance to the target position, metres.
    orientation_error : float
        Remaining rotation angle to the target orientation, radians.
    reachable : bool
        ``position_error <= 2 mm`` and ``orientation_error <= 1 deg``.
    iterations : int
    """

    q: np.ndarray
    position_error: float
    orientation_error: float
    reachable: bool
    iterations: int


class Kinematics:
    """Forward / inverse kinematics of an :class:`ArmSpec` on a private copy of its model.

    Parameters
    ----------
    arm : ArmSpec
    posture_cost : float
        Weight of staying near the reference configuration (resolves the
        redundant 7th degree of freedom); small against the pose task.
    """

    def __init__(self, arm: ArmSpec, posture_cost: float = 1e-2):
        spec = mujoco.MjSpec.from_file(str(arm.xml_path))
        for eq in list(spec.equalities):  # the finger coupling only slows mink's updates down
            spec.delete(eq)
        self.model = spec.compile()
        self.arm = ArmBinding.bind(self.model, arm)
        self.config = mink.Configuration(self.model)
        self._q_full = self.model.qpos0.copy()
        site = arm.ee_site
        self.frame_task = mink.FrameTask(
            site, "site", position_cost=1.0, orientation_cost=0.5, lm_damping=1e-6
        )
        cost = np.zeros(self.model.nv)
        cost[self.arm.dof_adr] = posture_cost
        self.posture_task = mink.PostureTask(self.model, cost=cost)
        # Fixed restart configurations (inside the limits) for poses that a warm start misses.
        span = self.arm.upper - self.arm.lower
        self._restarts = np.random.default_rng(20240611).uniform(
            self.arm.lower + 0.1 * span, self.arm.upper - 0.1 * span, size=(32, self.arm.n)
        )
        vmax = arm.velocity_limits or (2.0,) * self.arm.n
        self._limits_solve = [mink.ConfigurationLimit(self.model)]
        self._limits_track = [
            mink.ConfigurationLimit(self.model),
            mink.VelocityLimit(self.model, dict(zip(arm.joint_names, vmax))),
        ]

    # -- forward kinematics --------------------------------------------------------

    def _set(self, q: np.ndarray) -> None:
        self._q_full[self.arm.qpos_adr] = q
        self.config.update(self._q_full)

    def forward(self, q: np.ndarray) -> np.ndarray:
        """End-effector pose, shape (7,), of arm configuration ``q`` (robot frame)."""
        self._set(np.asarray(q, dtype=float))
        return self._ee()

    def _ee(self) -> np.ndarray:
        d = self.config.data
        quat = np.empty(4)
        mujoco.mju_mat2Quat(quat, d.site_xmat[self.arm.ee_site])
        return np.concatenate([d.site_xpos[self.arm.ee_site], quat])

    def _errors(self, target: np.ndarray) -> tuple[float, float]:
        d = self.config.data
        dp = float(np.linalg.norm(d.site_xpos[self.arm.ee_site] - target[:3]))
        r = d.site_xmat[self.arm.ee_site].reshape(3, 3)
        rt = _quat_to_mat(target[3:])
        c = (np.trace(r.T @ rt) - 1.0) / 2.0
        return dp, float(np.arccos(np.clip(c, -1.0, 1.0)))

    # -- inverse kinematics ------------------------------------------------------------

    def _set_targets(self, target: np.ndarray, q_posture: np.ndarray) -> None:
        self.frame_task.set_target(mink.SE3(np.concatenate([target[3:], target[:3]])))
        full = self._q_full.copy()
        full[self.arm.qpos_adr] = q_posture
        self.posture_task.set_target(full)

    def solve(
        self,
        target: np.ndarray,
        q_init: np.ndarray,
        max_iterations: int = 150,
        position_tol: float = REACH_POSITION_TOL,
        angle_tol: float = REACH_ANGLE_TOL,
        restarts: int = 0,
        prefer_margin: bool = False,
    ) -> IKResult:
        """Iterate differential IK from ``q_init`` towards ``target`` (7,) until converged.

        Damped minimum-norm steps from ``q_init`` (so consecutive trajectory
        poses keep the same arm shape).  Stops when the error is 20x below the reachability
        tolerance or stops improving; unreachable targets return the closest
        configuration found with ``reachable=False``.  If the warm start fails,
        up to ``restarts`` fixed seed configurations are tried as well (local
        minima at joint limits); ``iterations`` then counts all attempts.
        With ``prefer_margin`` all restarts are tried and, among the reachable
        solutions, the one farthest from its joint limits (relative to each
        range) is returned: a start configuration with room to move.
        """
        target = check_pose(target, "ik target")
        res = self._solve_from(target, q_init, max_iterations, position_tol, angle_tol)
        total = res.iterations
        for seed in self._restarts[: max(0, int(restarts))]:
            if res.reachable and not prefer_margin:
                break
            alt = self._solve_from(target, seed, max_iterations, position_tol, angle_tol)
            total += alt.iterations
            if res.reachable and alt.reachable:
                better = self.limit_margin(alt.q) > self.limit_margin(res.q)
            else:
                better = alt.reachable or _score(alt) < _score(res)
            if better:
                res = alt
        return IKResult(res.q, res.position_error, res.orientation_error, res.reachable, total)

    def limit_margin(self, q: np.ndarray) -> float:
        """Smallest distance of ``q`` (n,) to a joint limit, as a fraction of that joint's range (0..0.5)."""
        span = self.arm.upper - self.arm.lower
        return float(np.min(np.minimum(q - self.arm.lower, self.arm.upper - q) / span))

    def solve_chain(self, poses: np.ndarray, q_init: np.ndarray) -> tuple[np.ndarray, list[int]]:
        """Solve ``poses`` (S, 7) in order, each from the previous solution (the first from ``q_init``).

        No restarts: a pose reachable only with a very different arm shape counts as unreachable,
        because a tracking controller could not get there continuously.

        Returns
        -------
        q : array, shape (S, n)
            The solutions (the closest configuration found where a pose is unreachable).
        unreachable : list of int
            Indices of the poses not reached within the tolerances.
        """
        q = np.asarray(q_init, dtype=float).copy()
        qs = np.empty((len(poses), self.arm.n))
        bad: list[int] = []
        for i, p in enumerate(poses):
            res = self.solve(p, q)
            qs[i] = q = res.q
            if not res.reachable:
                bad.append(i)
        return qs, bad

    def _solve_from(
        self,
        target: np.ndarray,
        q_init: np.ndarray,
        max_iterations: int,
        position_tol: float,
        angle_tol: float,
    ) -> IKResult:
        q = np.clip(np.asarray(q_init, dtype=float), self.arm.lower, self.arm.upper)
        self._set(q)
        self._set_targets(target, q)
        best = (np.inf, np.inf, q.copy())
        stall = 0
        it = 0
        for it in range(1, max_iterations + 1):
            dp, da = self._errors(target)
            score = dp + 0.1 * da
            if score < best[0] + 0.1 * best[1] - 1e-7:
                best, stall = (dp, da, q.copy()), 0
            else:
                stall += 1
            if (dp < position_tol / 20 and da < angle_tol / 20) or stall >= 8:
                break
            # Minimum-norm damped steps from the warm start keep the arm shape; a posture pull would bias
            # the pose.
            v = mink.solve_ik(
                self.config, [self.frame_task], 1.0, _SOLVER, damping=1e-3, limits=self._limits_solve
            )
            self.config.integrate_inplace(v, 1.0)
            q = self.config.data.qpos[self.arm.qpos_adr].copy()
        else:
            dp, da = self._errors(target)
            if dp + 0.1 * da < best[0] + 0.1 * best[1]:
                best = (dp, da, q.copy())
        dp, da, q = best
        return IKResult(q, dp, da, bool(dp <= position_tol and da <= angle_tol), it)

    def velocity(self, q: np.ndarray, target: np.ndarray, q_posture: np.ndarray, dt: float) -> np.ndarray:
        """One tracking step: arm joint velocity, shape (n,), that moves ``q`` towards ``target`` in ``dt``.

        Respects joint position and velocity limits; ``target`` is trusted (validated by the caller).
        """
        self._set(q)
        self._set_targets(target, q_posture)
        tasks = [self.frame_task, self.posture_task]
        v = mink.solve_ik(self.config, tasks, dt, _SOLVER, damping=1e-4, limits=self._limits_track)
        return v[self.arm.dof_adr]


def solve(kinematics: Kinematics, target: np.ndarray, q_init: np.ndarray) -> IKResult:
    """Joint configuration reaching ``target`` (7,) from ``q_init``, with its residual.

    See :meth:`Kinematics.solve`.
    """
    return kinematics.solve(target, q_init)


def _score(res: IKResult) -> float:
    """How far an unreachable solution misses (metres, plus 0.1 m per radian): restarts keep the smallest."""
    return res.position_error + 0.1 * res.orientation_error


def _quat_to_mat(q: np.ndarray) -> np.ndarray:
    m = np.empty(9)
    mujoco.mju_quat2Mat(m, np.asarray(q, dtype=float))
    return m.reshape(3, 3)
