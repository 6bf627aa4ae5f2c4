"""The simulated workplace: floor, table, arm, overhead camera and one task scene.

:class:`World` implements :class:`keylfd.robot.Robot` and
:class:`keylfd.robot.Camera`.  Poses are in the robot frame, which is MuJoCo's
world frame (the arm's base at the origin, z up).  See ``README_DEV.md`` for the
contract with the scenes.
"""

from __future__ import annotations

import mujoco
import numpy as np

from keylfd.errors import CommandError, DataError, SimulationError
from keylfd.limits import ARM_LIMITS, check_motion
from keylfd.poses import check_pose
from keylfd.robot import Capture, KeyframeCallback, TrackingReport, TrajectoryLike
from keylfd.sim import layout
from keylfd.sim.arm import ArmBinding, ArmSpec
from keylfd.sim.control import COMPLIANT_GAIN, ArmController, Plan, straight_line
from keylfd.sim.ik import Kinematics
from keylfd.sim.scene import EmptyScene, Outcome, Scene
from keylfd.sim.workplace import CAMERA_NAME, add_workplace

#: Largest |qvel| entry (rad/s or m/s) not treated as an explosion.
MAX_QVEL = 1e3
_BAD_WARNINGS = (mujoco.mjtWarning.mjWARN_BADQACC, mujoco.mjtWarning.mjWARN_BADQVEL, mujoco.mjtWarning.mjWARN_BADQPOS)
#: Teacher's hand speed when guiding the compliant arm.
GUIDE_SPEED = 0.25
#: How ``follow`` brings the arm to a trajectory's first pose: peak speeds and IK sampling period.
APPROACH_SPEED, APPROACH_ANGULAR_SPEED, APPROACH_DT = 0.2, 1.0, 0.01


class World:
    """One simulated episode: physics, arm control, camera.

    ``follow`` refuses a trajectory beyond :attr:`motion_limits` (the arm's,
    :data:`keylfd.limits.ARM_LIMITS`) before moving, as a real arm's driver does.

    Parameters
    ----------
    scene : Scene or None
        What stands on the table; None for :class:`~keylfd.sim.scene.EmptyScene`.
    seed : int
        Seeds the scene's pose jitter and the camera noise.
    arm : ArmSpec or None
        The arm model; None for keylfd's own (``assets/arm.xml``).
    camera : bool
        Add the overhead RGB-D camera (rendering needs ``MUJOCO_GL=egl`` headless).
    timestep : float
        Physics step, seconds.
    control_substeps : int
        Physics steps per control tick (IK update and ``scene.after_step``).
    """

    #: Velocity, acceleration and workspace limits every trajectory given to ``follow`` is checked against.
    motion_limits = ARM_LIMITS

    def __init__(
        self,
        scene: Scene | None = None,
        seed: int = 0,
        arm: ArmSpec | None = None,
        camera: bool = True,
        timestep: float = 0.002,
        control_substeps: int = 5,
    ):
        if timestep <= 0 or control_substeps < 1:
            raise DataError(f"World: timestep must be > 0 and control_substeps >= 1, got {timestep}, {control_substeps}")
        self.scene: Scene = EmptyScene() if scene is None else scene
        self.arm_spec = ArmSpec.default() if arm is None else arm
        self.has_camera = camera
        self.timestep = float(timestep)
        self.control_substeps = int(control_substeps)
        self.kinematics = Kinematics(self.arm_spec)
        self._camera = None
        self._build(int(seed))
        self.reset()

    # -- construction ------------------------------------------------------------------------

    def _build(self, seed: int) -> None:
        self.seed = seed
        spec = mujoco.MjSpec.from_file(str(self.arm_spec.xml_path))
        spec.option.timestep = self.timestep
        spec.visual.quality.offsamples = 0
        spec.visual.global_.offwidth = max(spec.visual.global_.offwidth, layout.IMAGE_WIDTH)
        spec.visual.global_.offheight = max(spec.visual.global_.offheight, layout.IMAGE_HEIGHT)
        add_workplace(spec, self.has_camera)
        hand = spec.body(self.arm_spec.hand_body)
        if hand is None:
            raise SimulationError(f"arm: no hand body named {self.arm_spec.hand_body!r}")
        rng = np.random.default_rng(seed)
        self.scene.build(spec, hand, rng)
        try:
            self.model = spec.compile()
        except ValueError as err:
            raise SimulationError(f"scene {self.scene.name!r}: the model does not compile: {err}") from err
        self.data = mujoco.MjData(self.model)
        # Geoms of the robot's links and of what is rigidly part of its hand (the pour cup): what a real
        # robot's self-filter knows from its kinematic model and tool definition.
        root = self.model.body_rootid[mujoco.mj_name2id(self.model, mujoco.mjtObj.mjOBJ_BODY, self.arm_spec.hand_body)]
        self.robot_geoms = np.flatnonzero(self.model.body_rootid[self.model.geom_bodyid] == root)
        self.arm = ArmBinding.bind(self.model, self.arm_spec)
        self._rng_after_build = rng.bit_generator.state
        self.rng = rng
        self.controller = ArmController(self)
        self._per_step = bool(getattr(self.scene, "after_every_physics_step", False))
        if self._camera is not None:
            self._camera.close()
            self._camera = None

    def reset(self, seed: int | None = None) -> None:
        """Start the episode again: same seed, same state; a new seed rebuilds the scene's jitter."""
        if seed is not None and int(seed) != self.seed:
            self._build(int(seed))
        self.rng = np.random.default_rng()
        self.rng.bit_generator.state = self._rng_after_build
        m, d = self.model, self.data
        mujoco.mj_resetData(m, d)
        self.controller.set_gain_scale(1.0)
        self.controller.compliant = False
        q = self.arm.home(m)
        home = self.scene.home_pose()
        if home is not None:
            res = self.kinematics.solve(check_pose(home, f"scene {self.scene.name}: home_pose"), q, restarts=32, prefer_margin=True)
            if not res.reachable:
                raise SimulationError(f"scene {self.scene.name!r}: home_pose is not reachable (off by {res.position_error:.4f} m)")
            q = res.q
        d.qpos[self.arm.qpos_adr] = q
        self._set_fingers(self.arm.hand_open)
        self.controller.hold(q)
        self.scene.reset(self)
        mujoco.mj_forward(m, d)
        self.n_steps = 0
        self._warnings = [int(d.warning[w].number) for w in _BAD_WARNINGS]
        if self._camera is not None:
            self._camera.reseed(self.seed)

    def _set_fingers(self, value: float) -> None:
        """Put the fingers at the gripper set-point ``value`` directly (joint or fixed-tendon actuators)."""
        m, d = self.model, self.data
        for a in self.arm.fingers:
            d.ctrl[a] = value
            trn, tid = int(m.actuator_trntype[a]), int(m.actuator_trnid[a, 0])
            if trn == int(mujoco.mjtTrn.mjTRN_JOINT):
                d.qpos[m.jnt_qposadr[tid]] = value
            elif trn == int(mujoco.mjtTrn.mjTRN_TENDON):
                adr, num = m.tendon_adr[tid], m.tendon_num[tid]
                coef = m.wrap_prm[adr : adr + num].sum()
                for w in range(adr, adr + num):
                    if int(m.wrap_type[w]) == int(mujoco.mjtWrap.mjWRAP_JOINT) and coef > 0:
                        d.qpos[m.jnt_qposadr[m.wrap_objid[w]]] = value / coef

    # -- stepping ----------------------------------------------------------------------------

    @property
    def time(self) -> float:
        """Simulated seconds since the reset."""
        return float(self.data.time)

    @property
    def control_dt(self) -> float:
        return self.timestep * self.control_substeps

    def step(self, n: int = 1) -> None:
        """Advance ``n`` physics steps holding the current servo set-points (``after_step`` after each)."""
        for _ in range(int(n)):
            t0 = self.data.time
            mujoco.mj_step(self.model, self.data)
            self.n_steps += 1
            self._check(t0)
            self.scene.after_step(self)

    def advance(self, seconds: float) -> None:
        """Hold the servo set-points for ``seconds`` in control ticks (``after_step`` once per tick; faster than ``step``)."""
        ticks = int(round(float(seconds) / self.control_dt))
        for _ in range(ticks):
            self._advance(self.control_substeps)

    def _advance(self, k: int) -> None:
        """One control tick: ``k`` physics steps, then ``scene.after_step`` once (or after each, if the scene asks)."""
        if self._per_step:
            self.step(k)
            return
        t0 = self.data.time
        mujoco.mj_step(self.model, self.data, nstep=k)
        self.n_steps += k
        self._check(t0)
        self.scene.after_step(self)

    def _check(self, t_before: float) -> None:
        """Raise SimulationError if the last mj_step call (started at ``t_before``) diverged."""
        d = self.data
        counts = [int(d.warning[w].number) for w in _BAD_WARNINGS]
        bad = [w.name for w, c, c0 in zip(_BAD_WARNINGS, counts, self._warnings) if c > c0]
        if not bad:
            qv = d.qvel
            peak = float(np.max(np.abs(qv))) if qv.size else 0.0
            if np.isfinite(peak) and peak <= MAX_QVEL:
                return
            bad = [f"|qvel| = {peak:.3g}"]
        self._warnings = counts
        # MuJoCo resets the state after a bad qacc/qvel/qpos, so report the time the steps started at.
        raise SimulationError(
            f"scene {self.scene.name!r}: physics diverged at step {self.n_steps} (t = {t_before:.3f} s): {', '.join(bad)}"
        )

    # -- scene -------------------------------------------------------------------------------

    def outcome(self) -> Outcome:
        """The scene's physics success predicate now."""
        return self.scene.outcome(self)

    def object_pose(self) -> np.ndarray:
        """True pose, shape (7,), of the scene's object of attention (robot frame)."""
        return self.scene.object_pose(self)

    # -- Robot protocol --------------------------------------------------------------------------

    def ee_pose(self) -> np.ndarray:
        """End-effector (site ``ee``) pose, shape (7,): x, y, z, qw, qx, qy, qz, robot frame."""
        mujoco.mj_kinematics(self.model, self.data)
        quat = np.empty(4)
        mujoco.mju_mat2Quat(quat, self.data.site_xmat[self.arm.ee_site])
        return np.concatenate([self.data.site_xpos[self.arm.ee_site].copy(), quat])

    def joint_positions(self) -> np.ndarray:
        """Measured arm joint angles, shape (n,)."""
        return self.controller.measured_q()

    def hand_opening(self) -> float:
        """Distance between the fingers in metres (sum of the finger joint positions)."""
        from keylfd.sim.control import _finger_dofs

        dofs = _finger_dofs(self)
        return float(self.data.qpos[self.model.dof_jntid[dofs]].sum()) if len(dofs) else 0.0

    def follow(
        self,
        trajectory: TrajectoryLike,
        on_keyframe: KeyframeCallback | None = None,
        execute_unreachable: bool = False,
    ) -> TrackingReport:
        """Execute a robot-frame trajectory.

        Every pose is first solved by IK (warm-started from the previous
        solution); unreachable sample indices are reported and the motion is
        not executed (``executed=False``) unless ``execute_unreachable``.  If the
        arm is not at the first pose it first moves there in a straight line.
        ``on_keyframe(k, world)`` is called when the reference passes keyframe k
        (0-based index into ``trajectory.keyframe_index``).

        Raises :class:`keylfd.limits.MotionLimitError` (naming the first offending sample) and
        does not move if the trajectory exceeds :attr:`motion_limits`.
        """
        if self.controller.compliant:
            raise CommandError("follow: the arm is compliant (being taught); call set_compliant(False) first")
        plan = _plan_from_trajectory(trajectory)
        check_motion(trajectory, self.motion_limits, where="follow")
        # The approach and the trajectory are solved as one chain of warm-started IK
        # solutions, so the arm reaches the first pose in the configuration the rest
        # of the trajectory continues from (no jump between two IK branches).
        approach = self._approach_plan(plan.poses[0])
        n_app = 0 if approach is None else len(approach.poses)
        chain = plan.poses if approach is None else np.concatenate([approach.poses, plan.poses])
        qs, bad = self._solve_all(chain)
        bad_traj = tuple(i - n_app for i in bad if i >= n_app)
        if bad and not execute_unreachable:
            return TrackingReport(0.0, 0.0, False, bad_traj or (0,), executed=False)
        if approach is not None:
            self.controller.run(Plan(approach.times, approach.poses, approach.keyframe_index, qs[:n_app]))
        plan = Plan(plan.times, plan.poses, plan.keyframe_index, qs[n_app:])
        return self.controller.run(plan, on_keyframe, reachable=not bad, unreachable=bad_traj)

    def move_to(self, pose: np.ndarray, speed: float = 0.2, angular_speed: float = 1.0) -> TrackingReport:
        """Straight-line move of the end effector to ``pose`` (7,), peak speed ``speed`` m/s."""
        if self.controller.compliant:
            raise CommandError("move_to: the arm is compliant (being taught); call set_compliant(False) first")
        if speed <= 0 or angular_speed <= 0:
            raise DataError(f"move_to: speed and angular_speed must be > 0, got {speed}, {angular_speed}")
        goal = check_pose(pose, "move_to: pose")
        plan = straight_line(self.ee_pose(), goal, speed, angular_speed)
        qs, bad = self._solve_all(plan.poses)
        if bad:
            return TrackingReport(0.0, 0.0, False, tuple(bad), executed=False)
        return self.controller.run(Plan(plan.times, plan.poses, plan.keyframe_index, qs))

    def _approach_plan(self, first: np.ndarray) -> Plan | None:
        """A straight move from the current pose to ``first``, sampled densely enough for warm-started IK."""
        cur = self.ee_pose()
        dp, da = _pose_dist(cur, first)
        if dp < 2e-3 and da < np.radians(1.0):
            return None
        return straight_line(cur, first, APPROACH_SPEED, APPROACH_ANGULAR_SPEED, dt=APPROACH_DT)

    def _solve_all(self, poses: np.ndarray) -> tuple[np.ndarray, list[int]]:
        q = self.controller.q_cmd.copy()
        qs = np.empty((len(poses), self.arm.n))
        bad: list[int] = []
        for i, p in enumerate(poses):
            res = self.kinematics.solve(p, q)
            qs[i] = q = res.q
            if not res.reachable:
                bad.append(i)
        return qs, bad

    def set_compliant(self, compliant: bool) -> None:
        """Release the arm for teaching (soft servos, follows :meth:`guide`) or hold where it is now."""
        c = bool(compliant)
        self.controller.set_gain_scale(COMPLIANT_GAIN if c else 1.0)
        self.controller.hold(self.controller.measured_q())
        self.controller.compliant = c

    def guide(self, pose: np.ndarray, speed: float = GUIDE_SPEED) -> TrackingReport:
        """The teacher moves the compliant arm's end effector to ``pose`` (7,) at about ``speed`` m/s.

        The soft servos track the teacher's hand by IK; where the arm cannot go
        it stops as close as it gets (``reachable=False``).
        """
        if not self.controller.compliant:
            raise CommandError("guide: the arm is held stiff; call set_compliant(True) to guide it by hand")
        goal = check_pose(pose, "guide: pose")
        self.controller.hold(self.controller.measured_q())
        plan = straight_line(self.ee_pose(), goal, speed, 1.5)
        rep = self.controller.run(plan)
        dp, da = _pose_dist(self.ee_pose(), goal)
        ok = bool(dp <= 5e-3 and da <= np.radians(2.0))
        return TrackingReport(
            rep.max_position_error, rep.max_orientation_error, ok, () if ok else (len(plan.times) - 1,), duration=rep.duration
        )

    def open_hand(self) -> None:
        """Open the gripper and wait until the fingers stop."""
        self.controller.actuate_hand(self.arm.hand_open)

    def close_hand(self) -> None:
        """Close the gripper and wait until the fingers stop (closed or gripping)."""
        self.controller.actuate_hand(self.arm.hand_closed)

    # -- Camera protocol ---------------------------------------------------------------------

    @property
    def camera(self):  # noqa: ANN201 - OverheadCamera, imported lazily (rendering is optional)
        if not self.has_camera:
            raise SimulationError("this World was built with camera=False")
        if self._camera is None:
            from keylfd.sim.camera import OverheadCamera

            self._camera = OverheadCamera(self, CAMERA_NAME)
        return self._camera

    def capture(self) -> Capture:
        """One noisy RGB-D frame of the overhead camera (see :mod:`keylfd.sim.camera`)."""
        return self.camera.capture()

    def close(self) -> None:
        """Free the renderer (if any)."""
        if self._camera is not None:
            self._camera.close()
            self._camera = None


def _pose_dist(a: np.ndarray, b: np.ndarray) -> tuple[float, float]:
    return float(np.linalg.norm(a[:3] - b[:3])), float(2 * np.arccos(min(1.0, abs(float(np.dot(a[3:], b[3:]))))))


def _plan_from_trajectory(traj: TrajectoryLike) -> Plan:
    frame = getattr(traj, "frame", None)
    if frame != "robot":
        raise DataError(f"follow: trajectory frame must be 'robot' (convert object-frame keyframes first), got {frame!r}")
    times = np.asarray(traj.times, dtype=float)
    pos = np.asarray(traj.positions, dtype=float)
    quat = np.asarray(traj.quaternions, dtype=float)
    kf = np.asarray(traj.keyframe_index)
    s = len(times)
    if times.ndim != 1 or s == 0 or pos.shape != (s, 3) or quat.shape != (s, 4):
        raise DataError(f"follow: expected times (S,), positions (S, 3), quaternions (S, 4); got {times.shape}, {pos.shape}, {quat.shape}")
    if not np.all(np.isfinite(times)) or np.any(np.diff(times) <= 0):
        raise DataError("follow: trajectory times must be finite and strictly increasing")
    if kf.ndim != 1 or (kf.size and (not np.issubdtype(kf.dtype, np.integer) or kf.min() < 0 or kf.max() >= s or np.any(np.diff(kf) < 0))):
        raise DataError(f"follow: keyframe_index must be increasing sample indices in 0..{s - 1}")
    poses = check_pose(np.concatenate([pos, quat], axis=1), "follow: trajectory")
    for i in range(1, s):
        if np.dot(poses[i - 1, 3:], poses[i, 3:]) < 0:
            poses[i, 3:] = -poses[i, 3:]
    return Plan(times - times[0], poses, kf.astype(int))
