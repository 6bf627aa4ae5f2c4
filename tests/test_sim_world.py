"""The simulated World: holding, tracking, reachability, compliance, gripper, divergence, determinism."""

from __future__ import annotations

import os
from types import SimpleNamespace

os.environ.setdefault("MUJOCO_GL", "egl")  # headless rendering; must precede the first mujoco import

import numpy as np  # noqa: E402
import pytest  # noqa: E402

pytest.importorskip("mujoco", reason="the sim extra (mujoco, mink) is not installed")

import mujoco  # noqa: E402

from keylfd.errors import CommandError, DataError, SimulationError  # noqa: E402
from keylfd.execution.limits import ARM_LIMITS, MotionLimitError, MotionLimits  # noqa: E402
from keylfd.execution.poses import pose_error  # noqa: E402
from keylfd.robot import STOP, Camera, Robot, StopExecution  # noqa: E402
from keylfd.sim import layout  # noqa: E402
from keylfd.sim.world import World  # noqa: E402


@pytest.fixture()
def world():
    return World(camera=False)


def _traj(world, positions, times, keyframes, frame="robot"):
    quat = np.repeat(world.ee_pose()[None, 3:], len(times), axis=0)
    return SimpleNamespace(
        times=np.asarray(times, float), positions=np.asarray(positions, float), quaternions=quat,
        keyframe_index=np.asarray(keyframes), frame=frame,
    )


def _circle(world, duration=2.0, radius=0.08):
    t = np.linspace(0, duration, 41)
    ph = 2 * np.pi * t / duration
    pos = np.stack([0.5 + radius * np.cos(ph), radius * np.sin(ph), np.full_like(t, 0.2)], axis=1)
    return _traj(world, pos, t, [0, 10, 20, 30, 40])


def test_world_implements_robot_and_camera(world):
    assert isinstance(world, Robot) and isinstance(world, Camera)


def test_arm_holds_its_pose_against_gravity(world):
    assert world.model.opt.gravity[2] == pytest.approx(-9.81)
    p0 = world.ee_pose()
    world.step(1000)  # 2 s
    assert world.time == pytest.approx(2.0)
    assert np.linalg.norm(world.ee_pose()[:3] - p0[:3]) < 1e-3


def test_tracks_a_trajectory_within_a_few_mm(world):
    traj = _circle(world)
    seen = []
    rep = world.follow(traj, on_keyframe=lambda k, robot: (k, robot.ee_pose()))
    assert rep.executed and rep.reachable and not rep.stopped_early
    assert rep.max_position_error < 5e-3 and rep.max_orientation_error < np.radians(2)
    assert [k for k, _ in rep.observations] == [0, 1, 2, 3, 4]
    for k, pose in rep.observations:
        seen.append(np.linalg.norm(pose[:3] - traj.positions[traj.keyframe_index[k]]))
    assert max(seen) < 5e-3
    # The final pose is held precisely.
    assert np.linalg.norm(world.ee_pose()[:3] - traj.positions[-1]) < 2e-3


def test_unreachable_trajectory_is_reported_and_not_executed(world):
    t = np.linspace(0, 2, 21)
    x = np.linspace(0.5, 1.4, 21)  # leaves the ~0.85 m workspace half-way
    traj = _traj(world, np.stack([x, 0 * t, 0.2 + 0 * t], 1), t, [0, 20])
    before = world.ee_pose()
    # The arm's workspace limit refuses it whole before IK, naming the first sample beyond the reach ...
    with pytest.raises(MotionLimitError, match="sample 10 .*outside the workspace") as err:
        world.follow(traj)
    assert err.value.sample == 10 and world.time == 0.0
    # ... and with the workspace widened, IK reports every unreachable sample.
    world.motion_limits = MotionLimits(reach=2.0)
    rep = world.follow(traj)
    assert not rep.reachable and not rep.executed
    bad = np.array(rep.unreachable)
    assert bad.size > 0 and bad[-1] == 20
    # Every reported index is far out, every unreported one is within reach of the shoulder.
    shoulder = np.array([0.0, 0.0, 0.333])
    dist = np.linalg.norm(traj.positions - shoulder, axis=1)
    assert np.all(dist[bad] > 0.8) and np.all(dist[np.setdiff1d(np.arange(21), bad)] < 0.95)
    assert world.time == 0.0 and np.allclose(world.ee_pose(), before)
    rep = world.follow(traj, execute_unreachable=True)
    assert rep.executed and not rep.reachable and world.time > 2.0


def test_keyframe_callback_can_stop_execution(world):
    traj = _circle(world)
    rep = world.follow(traj, on_keyframe=lambda k, robot: STOP if k == 2 else k)
    assert rep.stopped_early and rep.observations == (0, 1, STOP)
    stop_time = world.time

    def raising(k, robot):
        raise StopExecution

    world.reset()
    rep = world.follow(traj, on_keyframe=raising)
    assert rep.stopped_early and world.time < stop_time


def test_follow_rejects_object_frame_and_bad_shapes(world):
    traj = _circle(world)
    with pytest.raises(DataError, match="frame"):
        world.follow(SimpleNamespace(**{**vars(traj), "frame": "object"}))
    with pytest.raises(DataError, match="increasing"):
        world.follow(SimpleNamespace(**{**vars(traj), "times": traj.times[::-1]}))


def test_compliant_arm_is_guided_and_yields(world):
    home = world.ee_pose()
    goal = home.copy()
    goal[:3] += [0.15, -0.1, -0.2]
    with pytest.raises(CommandError):
        world.guide(goal)
    world.set_compliant(True)
    with pytest.raises(CommandError):
        world.move_to(goal)
    rep = world.guide(goal)
    assert rep.reachable
    dp, da = pose_error(world.ee_pose(), goal)
    assert dp < 5e-3 and da < np.radians(2)
    # A guided arm is soft: the same push on the hand moves it much further than the held arm.
    deflection = {}
    for compliant in (True, False):
        world.set_compliant(compliant)
        p0 = world.ee_pose()
        world.data.xfrc_applied[world.arm.hand_body, :3] = [0, 0, -20.0]
        world.step(250)
        world.data.xfrc_applied[:] = 0
        deflection[compliant] = np.linalg.norm(world.ee_pose()[:3] - p0[:3])
        world.set_compliant(compliant)  # re-hold where the push left it
    assert deflection[True] > 10 * deflection[False]
    # Released from compliance, the arm holds where the teacher left it.
    world.set_compliant(False)
    p1 = world.ee_pose()
    world.step(500)
    assert np.linalg.norm(world.ee_pose()[:3] - p1[:3]) < 1e-3


def test_gripper_opens_and_closes(world):
    assert world.hand_opening() == pytest.approx(0.08, abs=1e-3)
    world.close_hand()
    assert world.hand_opening() < 2e-3
    world.open_hand()
    assert world.hand_opening() == pytest.approx(0.08, abs=2e-3)


def test_divergence_raises_simulation_error_naming_the_step(world, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)  # MuJoCo writes its warning to ./MUJOCO_LOG.TXT
    world.step(10)
    world.data.qvel[0] = np.nan
    with pytest.raises(SimulationError, match=r"step 11 \(t = "):
        world.step(5)


def test_exploding_velocity_is_caught(world, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    world.data.qvel[world.arm.dof_adr[0]] = 5e3
    with pytest.raises(SimulationError, match="qvel"):
        world.step(1)


def test_same_seed_same_state():
    a, b = World(seed=4, camera=False), World(seed=4, camera=False)
    for w in (a, b):
        w.follow(_circle(w, duration=2.0))  # 1 s would start at 0.5 m/s: 20 m/s^2 from rest, refused
        w.close_hand()
    np.testing.assert_array_equal(a.data.qpos, b.data.qpos)
    np.testing.assert_array_equal(a.data.qvel, b.data.qvel)
    a.reset()
    fresh = World(seed=4, camera=False)
    np.testing.assert_array_equal(a.data.qpos, fresh.data.qpos)
    assert a.time == 0.0 and a.rng.random() == fresh.rng.random()
    # A new seed rebuilds the episode as a fresh World with that seed would be.
    a.reset(seed=9)
    other = World(seed=9, camera=False)
    assert a.seed == 9 and a.rng.random() == other.rng.random()
    np.testing.assert_array_equal(a.data.qpos, other.data.qpos)


def test_table_and_robot_frame_layout(world):
    m, d = world.model, world.data
    top = m.geom("table_top")
    assert d.geom_xpos[top.id][2] + top.size[2] == pytest.approx(layout.TABLE_TOP_Z)
    np.testing.assert_allclose(d.geom_xpos[top.id][:2], layout.TABLE_CENTRE_XY)
    # The arm's base is the robot frame's origin.
    np.testing.assert_allclose(d.xpos[m.body("link0").id], 0.0, atol=1e-12)
    assert mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_SITE, "ee") == world.arm.ee_site


class _FreeBox:
    """A 5 x 5 x 6 cm, 200 g box free on the table (for grasp and push physics)."""

    name = "test_free_box"

    def build(self, spec, hand, rng):
        body = spec.worldbody.add_body(name="box", pos=[0.55, 0.0, layout.TABLE_TOP_Z + 0.03])
        body.add_freejoint()
        body.add_geom(type=mujoco.mjtGeom.mjGEOM_BOX, size=[0.025, 0.025, 0.03], mass=0.2)

    def reset(self, world):
        pass

    def after_step(self, world):
        pass

    def object_pose(self, world):
        b = world.model.body("box").id
        return np.concatenate([world.data.xpos[b], world.data.xquat[b]])

    def outcome(self, world):
        raise NotImplementedError

    def home_pose(self):
        return None


def test_fingers_grasp_and_lift_a_box():
    world = World(_FreeBox(), camera=False)
    down = world.ee_pose()[3:]
    world.move_to(np.array([0.55, 0.0, 0.15, *down]))
    world.move_to(np.array([0.55, 0.0, 0.035, *down]))
    world.close_hand()
    assert world.hand_opening() == pytest.approx(0.05, abs=3e-3)  # stopped by the 5 cm box
    world.move_to(np.array([0.55, 0.0, 0.25, *down]))
    z_lifted = world.object_pose()[2]
    assert z_lifted > 0.2
    world.step(500)
    assert abs(world.object_pose()[2] - z_lifted) < 1e-3  # held for 1 s without slipping out
    world.open_hand()
    world.step(500)
    assert world.object_pose()[2] < 0.05  # released, it falls back to the table


def test_closed_hand_pushes_a_box_along_the_table():
    world = World(_FreeBox(), camera=False)
    down = world.ee_pose()[3:]
    world.close_hand()
    world.move_to(np.array([0.45, 0.0, 0.15, *down]))
    world.move_to(np.array([0.45, 0.0, 0.03, *down]))
    assert world.object_pose()[0] == pytest.approx(0.55, abs=1e-3)  # not touched yet
    world.move_to(np.array([0.65, 0.0, 0.03, *down]), speed=0.1)
    # The fingers' far faces (1.05 cm thick) end at x = 0.66; the box's near face rests against them.
    assert world.object_pose()[0] == pytest.approx(0.66 + 0.025, abs=5e-3)
    assert world.object_pose()[2] == pytest.approx(0.03, abs=2e-3)


def test_tracks_orientation_changes_and_reports_velocity_limited_lag(world):
    from scipy.spatial.transform import Rotation

    start = world.ee_pose()
    t = np.linspace(0.0, 2.0, 41)
    s = 0.5 - 0.5 * np.cos(np.pi * t / 2.0)
    # Move 15 cm while turning the hand 60 deg about its approach axis.
    turn = Rotation.from_euler("z", np.radians(60) * s[:, None])
    rots = Rotation.from_quat(start[3:], scalar_first=True) * turn
    pos = start[:3] + s[:, None] * np.array([0.15, 0.05, -0.1])
    traj = SimpleNamespace(times=t, positions=pos, quaternions=rots.as_quat(scalar_first=True),
                           keyframe_index=np.array([0, 40]), frame="robot")
    rep = world.follow(traj)
    assert rep.reachable and rep.max_position_error < 5e-3 and rep.max_orientation_error < np.radians(2)
    dp, da = pose_error(world.ee_pose(), np.concatenate([pos[-1], rots[-1].as_quat(scalar_first=True)]))
    assert dp < 2e-3 and da < np.radians(1)
    # The same path in 0.1 s asks for more than the joint speed limits allow: the lag is reported, not hidden.
    back = SimpleNamespace(times=t / 20, positions=pos[::-1], quaternions=traj.quaternions[::-1],
                           keyframe_index=np.array([0, 40]), frame="robot")
    with pytest.raises(MotionLimitError, match="acceleration"):  # refused by the arm's limits before moving
        world.follow(back)
    world.motion_limits = MotionLimits(max_speed=1e3, max_acceleration=1e5, max_angular_speed=1e3,
                                       max_angular_acceleration=1e5)
    rep = world.follow(back)
    assert rep.reachable and rep.max_position_error > 0.02


def test_follow_approaches_a_distant_turned_first_pose_on_one_ik_branch(world):
    # The first pose is 25 cm away and the hand turned by 150 degrees about the vertical:
    # the approach and the trajectory are solved as one chain, so the arm arrives in the
    # configuration the trajectory continues from and tracks it without a jump.
    from scipy.spatial.transform import Rotation

    from keylfd.execution.trajectory import spline

    home = world.ee_pose()
    turn = Rotation.from_euler("z", 150, degrees=True) * Rotation.from_quat(home[3:], scalar_first=True)
    q = turn.as_quat(scalar_first=True)
    kf = np.array([[0.45, 0.15, 0.25, *q], [0.55, 0.05, 0.20, *q]])
    traj = spline(kf, v_avg=0.1, dt=0.01)
    rep = world.follow(traj)
    assert rep.executed and rep.reachable
    assert rep.max_position_error < 5e-3 and rep.max_orientation_error < np.radians(2)
    d, a = pose_error(world.ee_pose(), kf[-1])
    assert d < 3e-3 and a < np.radians(1.5)


def _spiked(world, kind):
    """A smooth 15 cm line (2 s, 201 samples) with a one-sample 15 cm spike or a 20 cm step at sample 120."""
    t = np.linspace(0.0, 2.0, 201)
    s = 0.5 - 0.5 * np.cos(np.pi * t / 2.0)
    pos = np.stack([0.45 + 0.15 * s, 0 * t, 0.25 + 0 * t], 1)
    if kind == "spike":
        pos[120, 2] += 0.15
    elif kind == "step":
        pos[120:, 2] += 0.20
    return _traj(world, pos, t, [0, 200])


@pytest.mark.parametrize("kind", ["spike", "step"])
def test_follow_refuses_a_spike_or_a_step_whole_naming_its_sample(world, kind):
    before = world.ee_pose()
    assert world.motion_limits is ARM_LIMITS
    with pytest.raises(MotionLimitError, match=r"sample 120 \(t = 1.200 s\): speed") as err:
        world.follow(_spiked(world, kind))
    assert err.value.sample == 120 and err.value.time == pytest.approx(1.2)
    assert world.time == 0.0 and np.allclose(world.ee_pose(), before)  # not one step was taken
    rep = world.follow(_spiked(world, "smooth"))  # the same line without the fault passes and is tracked
    assert rep.executed and rep.max_position_error < 5e-3


def test_follow_refuses_a_too_fast_trajectory_before_the_approach(world):
    t = np.linspace(0.0, 0.2, 21)
    pos = np.stack([0.35 + 0.3 * t / 0.2, 0 * t, 0.25 + 0 * t], 1)  # 1.5 m/s
    with pytest.raises(MotionLimitError, match="sample 1 .*speed 1.5 m/s exceeds the arm's limit of 1 m/s"):
        world.follow(_traj(world, pos, t, [0, 20]))
    assert world.time == 0.0
