"""SE(3) helpers on top of :class:`scipy.spatial.transform.Rotation`.

Conventions used everywhere in keylfd
--------------------------------------
* A **pose** is an array of shape (7,): ``x, y, z, qw, qx, qy, qz`` — position
  in metres followed by a unit quaternion, **scalar first** (w, x, y, z).
  Arrays of poses have shape (n, 7).
* ``compose(a, b)`` is the pose of frame *b* given in frame *a*'s parent:
  ``T(compose(a, b)) = T(a) @ T(b)``.
* An action keyframe is the end-effector pose in the object frame; with the
  object pose ``o`` (object in robot frame) the robot-frame pose is
  ``object_to_robot(o, p) = compose(o, p)``.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from keylfd.errors import DataError

if TYPE_CHECKING:  # scipy is imported where a rotation is made: learning and scoring never need it
    from scipy.spatial.transform import Rotation

#: Largest accepted deviation of a stored quaternion's norm from 1.
UNIT_TOLERANCE = 1e-3

IDENTITY = np.array([0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0])


def _as_poses(pose: np.ndarray, name: str) -> np.ndarray:
    p = np.asarray(pose, dtype=np.float64)
    if p.shape[-1:] != (7,):
        raise DataError(f"{name}: expected shape (7,) or (n, 7) (x, y, z, qw, qx, qy, qz), got {p.shape}")
    if not np.isfinite(p).all():
        raise DataError(f"{name}: contains NaN or infinite values")
    return p


def check_pose(pose: np.ndarray, name: str = "pose", tol: float = UNIT_TOLERANCE) -> np.ndarray:
    """Validate a pose (or array of poses) and return it with exactly unit quaternions.

    Raises :class:`~keylfd.errors.DataError` for a wrong shape, non-finite
    values, or a quaternion whose norm is further than ``tol`` from 1.
    """
    p = _as_poses(pose, name).copy()
    norms = np.linalg.norm(p[..., 3:], axis=-1)
    bad = np.abs(norms - 1.0) > tol
    if np.any(bad):
        idx = np.argwhere(np.atleast_1d(bad))[0]
        where = "" if p.ndim == 1 else f" (row {int(idx[0])})"
        norm = float(np.atleast_1d(norms)[tuple(idx)])
        raise DataError(f"{name}{where}: quaternion norm {norm:.6g} is not 1 (tolerance {tol})")
    # Rescale only what is off by more than rounding, so stored poses round-trip bit for bit.
    off = np.abs(norms - 1.0) > 4 * np.finfo(float).eps
    p[..., 3:] /= np.where(off, norms, 1.0)[..., None]
    return p


def normalize_quaternions(q: np.ndarray, name: str = "quaternion") -> np.ndarray:
    """Scale quaternions, shape (4,) or (n, 4), to unit norm; a zero quaternion is an error."""
    q = np.asarray(q, dtype=np.float64)
    n = np.linalg.norm(q, axis=-1, keepdims=True)
    if not np.isfinite(q).all() or np.any(n < 1e-12):
        raise DataError(f"{name}: cannot normalise a zero or non-finite quaternion")
    return q / n


def align_quaternion_signs(q: np.ndarray) -> np.ndarray:
    """Flip signs along a sequence, shape (n, 4), so consecutive quaternions have a non-negative dot product.

    q and -q are the same rotation; continuous signs keep interpolation and
    averaging on the short arc.  The first quaternion is made ``qw >= 0``.
    """
    q = np.array(q, dtype=np.float64, copy=True)
    if q.ndim != 2 or q.shape[1] != 4:
        raise DataError(f"align_quaternion_signs: expected shape (n, 4), got {q.shape}")
    if len(q) and q[0, 0] < 0:
        q[0] = -q[0]
    for i in range(1, len(q)):
        if np.dot(q[i - 1], q[i]) < 0:
            q[i] = -q[i]
    return q


def align_to_reference(q: np.ndarray, reference: np.ndarray) -> np.ndarray:
    """Flip each quaternion of ``q`` (shape (n, 4)) onto the hemisphere of ``reference`` (shape (4,))."""
    q = np.array(q, dtype=np.float64, copy=True)
    flip = q @ np.asarray(reference, dtype=np.float64) < 0
    q[flip] = -q[flip]
    return q


def rotation(pose: np.ndarray) -> Rotation:
    """The orientation part of pose(s) as a scipy Rotation."""
    from scipy.spatial.transform import Rotation

    p = np.asarray(pose, dtype=np.float64)
    return Rotation.from_quat(p[..., 3:], scalar_first=True)


def pose_from_parts(position: np.ndarray, rot: Rotation) -> np.ndarray:
    """Pose(s) from position(s), shape (3,) or (n, 3), and a scipy Rotation."""
    q = rot.as_quat(scalar_first=True)
    return np.concatenate([np.asarray(position, dtype=np.float64), q], axis=-1)


def matrix_from_pose(pose: np.ndarray) -> np.ndarray:
    """4x4 homogeneous transform(s) from pose(s); shape (4, 4) or (n, 4, 4)."""
    p = check_pose(pose)
    m = np.zeros(p.shape[:-1] + (4, 4))
    m[..., :3, :3] = rotation(p).as_matrix()
    m[..., :3, 3] = p[..., :3]
    m[..., 3, 3] = 1.0
    return m


def pose_from_matrix(matrix: np.ndarray) -> np.ndarray:
    """Pose(s), shape (7,) or (n, 7), from 4x4 homogeneous transform(s); ``qw >= 0``."""
    m = np.asarray(matrix, dtype=np.float64)
    if m.shape[-2:] != (4, 4) or not np.isfinite(m).all():
        raise DataError(f"pose_from_matrix: expected finite (4, 4) matrices, got {m.shape}")
    from scipy.spatial.transform import Rotation

    q = Rotation.from_matrix(m[..., :3, :3]).as_quat(scalar_first=True, canonical=True)
    return np.concatenate([m[..., :3, 3], q], axis=-1)


def compose(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Pose of ``b`` expressed in ``a``'s parent frame: T(a) @ T(b). Broadcasts over leading axes."""
    a = check_pose(a, "compose: a")
    b = check_pose(b, "compose: b")
    ra, rb = rotation(a), rotation(b)
    return pose_from_parts(a[..., :3] + ra.apply(b[..., :3]), ra * rb)


def invert(pose: np.ndarray) -> np.ndarray:
    """Inverse transform(s): compose(p, invert(p)) is the identity."""
    p = check_pose(pose, "invert")
    r_inv = rotation(p).inv()
    return pose_from_parts(-r_inv.apply(p[..., :3]), r_inv)


def object_to_robot(object_pose: np.ndarray, pose_in_object: np.ndarray) -> np.ndarray:
    """Pose(s) given in the object frame, expressed in the robot frame; object_pose shape (7,)."""
    return compose(object_pose, pose_in_object)


def robot_to_object(object_pose: np.ndarray, pose_in_robot: np.ndarray) -> np.ndarray:
    """Pose(s) given in the robot frame, expressed in the object frame; object_pose shape (7,)."""
    return compose(invert(object_pose), pose_in_robot)


def project_to_se3(x: np.ndarray, name: str = "pose") -> np.ndarray:
    """Project 7-D vector(s) (e.g. an HMM emission mean) onto SE(3) by normalising the quaternion.

    The result has ``qw >= 0``; a (near) zero quaternion part cannot be projected
    and raises :class:`~keylfd.errors.DataError`.
    """
    p = _as_poses(x, name).copy()
    q = normalize_quaternions(p[..., 3:], name)
    q = np.where(q[..., :1] < 0, -q, q)
    p[..., 3:] = q
    return p


def pose_error(a: np.ndarray, b: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Position distance (m) and rotation angle (rad) between poses a and b (broadcasting)."""
    a = check_pose(a, "pose_error: a")
    b = check_pose(b, "pose_error: b")
    dpos = np.linalg.norm(a[..., :3] - b[..., :3], axis=-1)
    dang = (rotation(a).inv() * rotation(b)).magnitude()
    return dpos, dang


def common_hemisphere(q: np.ndarray) -> np.ndarray:
    """Flip quaternions, shape (n, 4), onto one hemisphere: that of their principal direction.

    The principal eigenvector of sum q q^T (the quaternion average of Markley
    et al. 2007) is sign-free, so the result does not depend on the signs the
    inputs came with; a Euclidean model of 7-D poses (the action HMM) needs this.
    """
    q = normalize_quaternions(q)
    if q.ndim != 2:
        raise DataError(f"common_hemisphere: expected shape (n, 4), got {q.shape}")
    _, vecs = np.linalg.eigh(q.T @ q)
    ref = vecs[:, -1]
    if ref[0] < 0:
        ref = -ref
    return align_to_reference(q, ref)


#: A half turn about the tool z-axis, (w, x, y, z).
HALF_TURN_Z = np.array([0.0, 0.0, 0.0, 1.0])


def half_turn_canonical(q: np.ndarray, reference: np.ndarray | None = None, n_iter: int = 20) -> np.ndarray:
    """Orientations of a hand symmetric under a half turn about its tool z-axis, on one of their two yaws.

    ``q`` (n, 4) and ``q * Rz(180 deg)`` are the same pose of such a hand (a closed two-finger
    gripper); each row becomes whichever of the two is nearer ``reference`` (4,).  Without a
    reference: the first row's, then the quaternion average of the chosen rows (Markley et al.
    2007), until the choice no longer changes (at most ``n_iter`` rounds).  Returns shape (n, 4),
    unit quaternions, w first; a row already nearer the reference is returned unchanged.
    """
    from scipy.spatial.transform import Rotation  # as everywhere here: scipy where a rotation is made

    q = normalize_quaternions(q)
    if q.ndim != 2 or q.shape[1] != 4:
        raise DataError(f"half_turn_canonical: expected shape (n, 4), got {q.shape}")
    turned = (Rotation.from_quat(q, scalar_first=True)
              * Rotation.from_quat(HALF_TURN_Z, scalar_first=True)).as_quat(scalar_first=True)
    if reference is not None:
        ref = normalize_quaternions(np.asarray(reference, dtype=np.float64))
        return np.where((np.abs(turned @ ref) > np.abs(q @ ref) + 1e-12)[:, None], turned, q)
    ref, choice = q[0], None
    for _ in range(n_iter):
        new = np.abs(turned @ ref) > np.abs(q @ ref) + 1e-12
        if choice is not None and np.array_equal(new, choice):
            break
        choice = new
        chosen = np.where(choice[:, None], turned, q)
        ref = np.linalg.eigh(chosen.T @ chosen)[1][:, -1]
    return np.where(new[:, None], turned, q)
