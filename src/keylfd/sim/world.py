"""The simulated workplace: floor, table, arm, overhead camera and one task scene.

:class:`World` implements :class:`keylfd.robot.Robot` and
:class:`keylfd.robot.Camera`.  Poses are in the robot frame, which is MuJoCo's
world frame (the arm's base at the origin, z up).

The World owns the MuJoCo model and state and steps them.  Its motions are plans
(:class:`~keylfd.sim.plans.Plan`) solved by IK (:mod:`keylfd.sim.ik`) and tracked by
:mod:`keylfd.sim.control`; :mod:`keylfd.sim.camera` renders.  Those parts see the World
only through a :class:`~keylfd.sim.handle.WorldHandle`, the scenes through
:class:`~keylfd.sim.handle.Physics`, so none of them imports this module.  See
``README_DEV.md`` for the contract with the scenes.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import mujoco
import numpy as np

from keylfd.errors import CommandError, DataError, SimulationError
from keylfd.execution.limits import ARM_LIMITS, check_motion
from keylfd.execution.poses import check_pose
from keylfd.robot import Capture, KeyframeCallback, TrackingReport, TrajectoryLike
from keylfd.sim import layout
from keylfd.sim.arm import ArmBinding, ArmSpec
from keylfd.sim.control import COMPLIANT_GAIN, ArmController
from keylfd.sim.handle import WorldHandle
from keylfd.sim.ik import Kinematics
from keylfd.sim.plans import Plan, approach_plan, plan_from_trajectory, pose_distance, straight_line
from keylfd.sim.scene import EmptyScene, Outcome, Scene
from keylfd.sim.workplace import CAMERA_NAME, add_workplace

if TYPE_CHECKING:  # rendering is optional: the camera module is imported on first use
    from keylfd.sim.camera import OverheadCamera

#: Largest |qvel| entry (rad/s or m/s) not treated as an explosion.
MAX_QVEL = 1e3
_BAD_WARNINGS = (
    mujoco.mjtWarning.mjWARN_BADQACC,
    mujoco.mjtWarning.mjWARN_BADQVEL,
    mujoco.mjtWarning.mjWARN_BADQPOS,
)
#: Teacher's hand speed when guiding the compliant arm.
GUIDE_SPEED = 0.25


class World:
    """One simulated episode: physics, arm control, camera.

    Its parts get a :class:`~keylfd.sim.handle.WorldHandle` (:attr:`handle`), made anew with
    every model the World compiles; its scene gets the World itself, as a
    :class:`~keylfd.sim.handle.Physics` (``model``, ``data``).

    ``follow`` refuses a trajectory beyond :attr:`motion_limits` (the arm's,
    :data:`keylfd.execution.limits.ARM_LIMITS`) before moving, as a real arm's driver does.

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
            raise DataError(
                f"World: timestep must be > 0 and control_substeps >= 1, got {timestep}, {control_substeps}"
            )
        self.scene: Scene = EmptyScene() if scene is None else scene
        self.arm_spec = ArmSpec.default() if arm is None else arm
        self.has_camera = camera
        self.timestep = float(timestep)
        self.control_substeps = int(control_substeps)
        self.kinematics = Kinematics(self.arm_spec)
        self._camera: OverheadCamera | None = None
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
        hand_id = mujoco.mj_name2id(self.model, mujoco.mjtObj.mjOBJ_BODY, self.arm_spec.hand_body)
        root = self.model.body_rootid[hand_id]
        self.robot_geoms = np.flatnonzero(self.model.body_rootid[self.model.geom_bodyid] == root)
        self.arm = ArmBinding.bind(self.model, self.arm_spec)
        self._rng_after_build = rng.bit_generator.state
        self.rng = rng
        self.handle = WorldHandle(
            self.model, self.data, self.arm, seed, self.robot_geoms, self.control_dt, self._tick
        )
        self.controller = ArmController(self.handle, self.kinematics)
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
            home = check_pose(home, f"scene {self.scene.name}: home_pose")
            res = self.kinematics.solve(home, q, restarts=32, prefer_margin=True)
            if not res.reachable:
                raise SimulationError(
                    f"scene {self.scene.name!r}: home_pose is not reachable "
                    f"(off by {res.position_error:.4f} m)"
                )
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
            self._camera.unlock_exposure()  # a new scene: the camera meters it at its first frame

    def _set_fingers(self, value: float) -> None:
        """Put the fingers at the gripper set-point ``value`` directly (joint or fixed-tendon actuators)."""
        m, d = self.model, self.data
        d.ctrl[self.arm.fingers] = value
        for joint, divisor in self.arm.finger_joints(m):
            if divisor > 0:
                d.qpos[m.jnt_qposadr[joint]] = value / divisor

    # -- stepping ----------------------------------------------------------------------------

    @property
    def time(self) -> float:
        """Simulated seconds since the reset."""
        return float(self.data.time)

    @property
    def control_dt(self) -> float:
        """Seconds of one control tick (``control_substeps`` physics steps)."""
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
        """Hold the servo set-points for ``seconds`` in control ticks.

        ``after_step`` runs once per tick: faster than ``step``.
        """
        ticks = int(round(float(seconds) / self.control_dt))
        for _ in range(ticks):
            self._tick()

    def _tick(self) -> None:
        """One control tick: ``control_substeps`` physics steps, then ``scene.after_step`` once.

        A scene that asks for it (``after_every_physics_step``) sees every physics step.
        """
        k = self.control_substeps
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
            f"scene {self.scene.name!r}: physics diverged at step {self.n_steps} "
            f"(t = {t_before:.3f} s): {', '.join(bad)}"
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
        adr = [int(self.model.jnt_qposadr[j]) for j, _ in self.arm.finger_joints(self.model)]
        return float(self.data.qpos[adr].sum()) if adr else 0.0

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

        Raises :class:`keylfd.execution.limits.MotionLimitError` (naming the first offending sample) and
        does not move if the trajectory exceeds :attr:`motion_limits`.
        """
        if self.controller.compliant:
            raise CommandError("follow: the arm is compliant (being taught); call set_compliant(False) first")
        plan = plan_from_trajectory(trajectory)
        check_motion(trajectory, self.motion_limits, where="follow")
        # The approach and the trajectory are solved as one chain of warm-started IK
        # solutions, so the arm reaches the first pose in the configuration the rest
        # of the trajectory continues from (no jump between two IK branches).
        approach = approach_plan(self.ee_pose(), plan.poses[0])
        n_app = 0 if approach is None else len(approach.poses)
        chain = plan.poses if approach is None else np.concatenate([approach.poses, plan.poses])
        qs, bad = self.kinematics.solve_chain(chain, self.controller.q_cmd)
        bad_traj = tuple(i - n_app for i in bad if i >= n_app)
        if bad and not execute_unreachable:
            return TrackingReport(0.0, 0.0, False, bad_traj or (0,), executed=False)
        if approach is not None:
            self.controller.run(Plan(approach.times, approach.poses, approach.keyframe_index, qs[:n_app]))
        plan = Plan(plan.times, plan.poses, plan.keyframe_index, qs[n_app:])
        reached = None if on_keyframe is None else (lambda k: on_keyframe(k, self))
        return self.controller.run(plan, reached, reachable=not bad, unreachable=bad_traj)

    def move_to(self, pose: np.ndarray, speed: float = 0.2, angular_speed: float = 1.0) -> TrackingReport:
        """Straight-line move of the end effector to ``pose`` (7,), peak speed ``speed`` m/s."""
        if self.controller.compliant:
            raise CommandError(
                "move_to: the arm is compliant (being taught); call set_compliant(False) first"
            )
        if speed <= 0 or angular_speed <= 0:
            raise DataError(f"move_to: speed and angular_speed must be > 0, got {speed}, {angular_speed}")
        goal = check_pose(pose, "move_to: pose")
        plan = straight_line(self.ee_pose(), goal, speed, angular_speed)
        qs, bad = self.kinematics.solve_chain(plan.poses, self.controller.q_cmd)
        if bad:
            return TrackingReport(0.0, 0.0, False, tuple(bad), executed=False)
        return self.controller.run(Plan(plan.times, plan.poses, plan.keyframe_index, qs))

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
        dp, da = pose_distance(self.ee_pose(), goal)
        ok = bool(dp <= 5e-3 and da <= np.radians(2.0))
        missed = () if ok else (len(plan.times) - 1,)
        return TrackingReport(
            rep.max_position_error, rep.max_orientation_error, ok, missed, duration=rep.duration
        )

    def open_hand(self) -> None:
        """Open the gripper and wait until the fingers stop."""
        self.controller.actuate_hand(self.arm.hand_open)

    def close_hand(self) -> None:
        """Close the gripper and wait until the fingers stop (closed or gripping)."""
        self.controller.actuate_hand(self.arm.hand_closed)

    # -- Camera protocol ---------------------------------------------------------------------

    @property
    def camera(self) -> OverheadCamera:
        """The overhead RGB-D camera, its renderer made on first use."""
        if not self.has_camera:
            raise SimulationError("this World was built with camera=False")
        if self._camera is None:
            from keylfd.sim.camera import OverheadCamera

            self._camera = OverheadCamera(self.handle, CAMERA_NAME)
        return self._camera

    def capture(self) -> Capture:
        """One noisy RGB-D frame of the overhead camera (see :mod:`keylfd.sim.camera`)."""
        return self.camera.capture()

    def close(self) -> None:
        """Free the renderer (if any)."""
        if self._camera is not None:
            self._camera.close()
            self._camera = None

