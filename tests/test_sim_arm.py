"""Arm model, kinematics and IK against Franka's published DH parameters."""

from __future__ import annotations

import os

os.environ.setdefault("MUJOCO_GL", "egl")  # headless rendering; must precede the first mujoco import
import numpy as np  # noqa: E402
import pytest  # noqa: E402

pytest.importorskip("mujoco", reason="the sim extra (mujoco, mink) is not installed")

from scipy.spatial.transform import Rotation  # noqa: E402

from keylfd.errors import SimulationError  # noqa: E402
from keylfd.execution.poses import pose_error  # noqa: E402
from keylfd.sim.arm import PANDA_READY, ArmSpec, default_arm_xml  # noqa: E402
from keylfd.sim.ik import Kinematics  # noqa: E402
from keylfd.sim.world import World  # noqa: E402

# Franka's modified (Craig) DH table: a_{i-1}, d_i, alpha_{i-1} per joint, then the flange.
DH = [
    (0.0, 0.333, 0.0),
    (0.0, 0.0, -np.pi / 2),
    (0.0, 0.316, np.pi / 2),
    (0.0825, 0.0, np.pi / 2),
    (-0.0825, 0.384, -np.pi / 2),
    (0.0, 0.0, np.pi / 2),
    (0.088, 0.0, np.pi / 2),
]
FLANGE_D = 0.107
TCP_OFFSET = 0.1034  # hand mounted at -45 deg about the flange z axis


def _mdh(a, d, alpha, theta):
    ca, sa, ct, st = np.cos(alpha), np.sin(alpha), np.cos(theta), np.sin(theta)
    return np.array(
        [[ct, -st, 0, a], [st * ca, ct * ca, -sa, -d * sa], [st * sa, ct * sa, ca, d * ca], [0, 0, 0, 1.0]]
    )


def dh_tcp(q):
    """TCP transform (4, 4) of the Panda from the DH table (independent of the MJCF)."""
    t = np.eye(4)
    for (a, d, alpha), th in zip(DH, q):
        t = t @ _mdh(a, d, alpha, th)
    t = t @ _mdh(0, FLANGE_D, 0, 0)
    hand = np.eye(4)
    hand[:3, :3] = Rotation.from_euler("z", -np.pi / 4).as_matrix()
    hand[2, 3] = TCP_OFFSET
    return t @ hand


def _pose(t):
    return np.concatenate([t[:3, 3], Rotation.from_matrix(t[:3, :3]).as_quat(scalar_first=True)])


@pytest.fixture(scope="module")
def kin():
    return Kinematics(ArmSpec.default())


def test_forward_kinematics_matches_dh_table(kin):
    rng = np.random.default_rng(1)
    lo, hi = kin.arm.lower, kin.arm.upper
    for q in [np.zeros(7), np.array(PANDA_READY), *rng.uniform(lo, hi, size=(20, 7))]:
        dp, da = pose_error(kin.forward(q), _pose(dh_tcp(q)))
        assert dp < 1e-6 and da < 1e-6
    # Zero configuration: flange 0.926 m above the base, offset 0.088 m forward, tool pointing down.
    np.testing.assert_allclose(kin.forward(np.zeros(7))[:3], [0.088, 0.0, 0.926 - TCP_OFFSET], atol=1e-6)


def test_joint_limits_are_franka_published():
    lo = np.array([-2.8973, -1.7628, -2.8973, -3.0718, -2.8973, -0.0175, -2.8973])
    hi = np.array([2.8973, 1.7628, 2.8973, -0.0698, 2.8973, 3.7525, 2.8973])
    kin = Kinematics(ArmSpec.default())
    np.testing.assert_allclose(kin.arm.lower, lo)
    np.testing.assert_allclose(kin.arm.upper, hi)
    m = kin.model
    fingers = [m.joint(n) for n in ("finger_joint1", "finger_joint2")]
    for f in fingers:
        np.testing.assert_allclose(f.range, [0.0, 0.04])


def test_ik_reaches_reachable_targets(kin):
    rng = np.random.default_rng(2)
    q0 = np.array(PANDA_READY)
    for _ in range(10):
        # Targets produced by FK of random configurations are reachable by construction.
        q_true = np.clip(q0 + rng.normal(0, 0.4, 7), kin.arm.lower, kin.arm.upper)
        target = _pose(dh_tcp(q_true))
        res = kin.solve(target, q0)
        dp, da = pose_error(_pose(dh_tcp(res.q)), target)
        assert res.reachable, (res.position_error, res.orientation_error)
        assert dp < 2e-3 and da < np.radians(1.0)
        assert np.all(res.q >= kin.arm.lower - 1e-9) and np.all(res.q <= kin.arm.upper + 1e-9)


def test_ik_reports_unreachable_targets(kin):
    q0 = np.array(PANDA_READY)
    down = kin.forward(q0)[3:]
    # The Panda reaches 0.855 m: a point 1.3 m away cannot be reached.
    res = kin.solve(np.array([1.3, 0.0, 0.3, *down]), q0)
    assert not res.reachable and res.position_error > 0.3
    # Below the base, pointing up into the pedestal's axis: out of the workspace as well.
    res = kin.solve(np.array([0.0, 0.0, -0.5, *down]), q0)
    assert not res.reachable


def test_user_arm_through_armspec():
    """The user-arm path: our own MJCF loaded through a plain ArmSpec (no keylfd defaults)."""
    spec = ArmSpec(
        xml_path=default_arm_xml(),
        joint_names=tuple(f"joint{i}" for i in range(1, 8)),
        ee_site="ee",
        hand_body="hand",
        finger_actuators=("hand",),
    )
    world = World(arm=spec, camera=False)
    # Home comes from the MJCF keyframe "home"; the gripper range from the actuator's ctrlrange.
    np.testing.assert_allclose(world.joint_positions(), PANDA_READY, atol=1e-4)
    assert world.arm.hand_open == pytest.approx(0.04) and world.arm.hand_closed == pytest.approx(0.0)
    goal = world.ee_pose()
    goal[:3] += [0.1, 0.1, -0.1]
    rep = world.move_to(goal)
    assert rep.executed and rep.reachable
    dp, da = pose_error(world.ee_pose(), goal)
    assert dp < 3e-3 and da < np.radians(1.0)


def test_armspec_errors_name_the_missing_part():
    bad = ArmSpec(xml_path=default_arm_xml(), joint_names=("joint1", "elbow"), ee_site="ee", hand_body="hand")
    with pytest.raises(SimulationError, match="elbow"):
        Kinematics(bad)
    with pytest.raises(SimulationError, match="tcp"):
        spec = ArmSpec(xml_path=default_arm_xml(), joint_names=("joint1",), ee_site="tcp", hand_body="hand")
        Kinematics(spec)


def test_ik_restarts_find_poses_a_warm_start_misses(kin):
    # A wrist-flipped configuration: hand pointing forward, low and close to the base.
    q_true = np.array([0.29, -1.09, -1.11, -3.0, 2.55, 2.64, -2.79])
    target = _pose(dh_tcp(q_true))
    res = kin.solve(target, np.array(PANDA_READY), restarts=32)
    assert res.reachable
    dp, da = pose_error(_pose(dh_tcp(res.q)), target)
    assert dp < 2e-3 and da < np.radians(1.0)
