import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from keylfd.execution import poses
from keylfd.errors import DataError


def random_poses(n, seed=0):
    rng = np.random.default_rng(seed)
    q = Rotation.random(n, random_state=seed).as_quat(scalar_first=True)
    return np.hstack([rng.normal(size=(n, 3)), q])


def test_compose_matches_matrix_product():
    a, b = random_poses(2)
    expected = poses.matrix_from_pose(a) @ poses.matrix_from_pose(b)
    np.testing.assert_allclose(poses.matrix_from_pose(poses.compose(a, b)), expected, atol=1e-12)


def test_invert_gives_identity_and_broadcasts():
    p = random_poses(5, seed=1)
    ident = poses.compose(p, poses.invert(p))
    np.testing.assert_allclose(ident[:, :3], 0, atol=1e-12)
    np.testing.assert_allclose(np.abs(ident[:, 3]), 1, atol=1e-12)


def test_object_robot_round_trip():
    obj, ee = random_poses(2, seed=2)
    in_robot = poses.object_to_robot(obj, ee)
    back = poses.robot_to_object(obj, in_robot)
    d, a = poses.pose_error(back, ee)
    assert d < 1e-12 and a < 1e-7


def test_matrix_round_trip_canonical_sign():
    p = random_poses(4, seed=3)
    back = poses.pose_from_matrix(poses.matrix_from_pose(p))
    assert np.all(back[:, 3] >= 0)
    d, a = poses.pose_error(back, p)
    assert np.all(d < 1e-12) and np.all(a < 1e-7)


def test_project_to_se3_normalises_and_rejects_zero():
    x = np.array([1, 2, 3, -2.0, 0, 0, 0])
    np.testing.assert_allclose(poses.project_to_se3(x), [1, 2, 3, 1, 0, 0, 0])
    with pytest.raises(DataError, match="zero"):
        poses.project_to_se3(np.array([0, 0, 0, 0, 0, 0, 0.0]))


def test_check_pose_rejects_bad_input():
    with pytest.raises(DataError, match="shape"):
        poses.check_pose(np.zeros(6))
    with pytest.raises(DataError, match="NaN"):
        poses.check_pose(np.array([np.nan, 0, 0, 1, 0, 0, 0]))
    with pytest.raises(DataError, match="norm"):
        poses.check_pose(np.array([0, 0, 0, 1.1, 0, 0, 0]))
    # Within tolerance: accepted and normalised exactly.
    p = poses.check_pose(np.array([0, 0, 0, 1.0005, 0, 0, 0]))
    assert p[3] == 1.0


def test_sign_alignment():
    q = Rotation.from_rotvec(np.outer(np.linspace(0, 3, 10), [0, 0, 1])).as_quat(scalar_first=True)
    q[1::2] *= -1
    aligned = poses.align_quaternion_signs(q)
    assert np.all(np.sum(aligned[1:] * aligned[:-1], axis=1) > 0)
    # Same rotations as before.
    assert np.allclose(Rotation.from_quat(aligned, scalar_first=True).as_matrix(),
                       Rotation.from_quat(q, scalar_first=True).as_matrix())


def test_common_hemisphere_is_sign_independent():
    q = Rotation.random(20, random_state=4).as_quat(scalar_first=True) * 0.1
    q = poses.normalize_quaternions(q + np.array([0.0, 1.0, 0.0, 0.0]))
    flips = np.where(np.random.default_rng(0).random(20) < 0.5, -1.0, 1.0)[:, None]
    a = poses.common_hemisphere(q)
    b = poses.common_hemisphere(q * flips)
    np.testing.assert_allclose(a, b)
    assert np.all(a @ a.mean(axis=0) > 0)


def test_half_turn_canonical_puts_both_yaws_of_a_symmetric_hand_on_one():
    # runs the rotation code itself: poses imports scipy only where a rotation is made
    q = np.array([[1.0, 0.0, 0.0, 0.0], [0.0, 0.0, 0.0, 1.0], [np.cos(0.1), 0.0, 0.0, np.sin(0.1)]])
    out = poses.half_turn_canonical(q)
    assert out.shape == (3, 4)
    np.testing.assert_allclose(np.abs(out[:2] @ out[0]), 1.0, atol=1e-12)  # q and q * Rz(180 deg): one pose
    np.testing.assert_allclose(np.abs(out[2] @ out[0]), np.cos(0.1), atol=1e-12)
