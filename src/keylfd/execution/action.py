"""Skill execution from the action model: Algorithm 1 of the paper (Sec. 4.6).

``state_path`` finds, for every prior state p and terminal state z, the most
likely state path p -> z by Dijkstra on -log T, and keeps the one maximising
log pi_p + sum log T + log zeta_z.  ``trajectory`` turns the emission means
along it into an end-effector trajectory in the robot frame.

Cycle rule (the skills are assumed not cyclic): a path may visit a state only
once, except that when its start and end state coincide (p == z, e.g. the
teacher started and ended at nearly the same pose) the path leaves p, goes
round the most likely cycle back to p and stops there: the cycle is cut after
its first pass.  In a model with two or more states a path has at least two
keyframes; a one-state model plans its single state.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Protocol

import numpy as np

from keylfd.execution import poses
from keylfd.errors import DataError, NotFittedError
from keylfd.execution.trajectory import Trajectory, spline
from keylfd.hmm.protocols import MarkovChain

__all__ = ["StatePath", "Trajectory", "nearest_prior_state", "sampled_trajectory", "spline", "state_path",
           "state_paths", "trajectory"]

#: Metres of position error that weigh as much as one radian of orientation error
#: when choosing the prior state nearest a start pose.
ROTATION_WEIGHT = 0.1


class ActionModel(MarkovChain, Protocol):
    """What planning needs of an action model (a fitted :class:`keylfd.hmm.GaussianHMM` is one)."""

    @property
    def means_(self) -> np.ndarray: ...
    @property
    def n_states(self) -> int: ...
    def sample(self, random_state: int | np.random.Generator | None = None, max_len: int = 100,
               path: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]: ...


@dataclass(frozen=True)
class StatePath:
    """A state path of the action model with its log-probability log pi + sum log T + log zeta."""

    states: tuple[int, ...]
    log_prob: float

    def __len__(self) -> int:
        return len(self.states)


def _parameters(model: ActionModel) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    try:
        pi, t = np.asarray(model.startprob_, float), np.asarray(model.transmat_, float)
    except AttributeError:
        raise NotFittedError("action model: not fitted (no startprob_/transmat_)") from None
    zeta = getattr(model, "endprob_", None)
    zeta = np.ones_like(pi) if zeta is None else np.asarray(zeta, float)
    with np.errstate(divide="ignore"):
        return np.log(pi), np.log(t), np.log(zeta)


def nearest_prior_state(model: ActionModel, start_pose: np.ndarray, min_prob: float = 0.0) -> int:
    """The state with pi > min_prob whose (projected) mean pose is nearest ``start_pose`` (shape (7,)).

    Distance = position distance + ROTATION_WEIGHT * rotation angle.
    """
    start = poses.check_pose(start_pose, "start_pose")
    candidates = np.flatnonzero(np.asarray(model.startprob_) > min_prob)
    if candidates.size == 0:
        raise DataError(f"nearest_prior_state: no state has a prior probability above {min_prob}")
    means = poses.project_to_se3(np.asarray(model.means_)[candidates], "action model means")
    dpos, dang = poses.pose_error(means, start)
    return int(candidates[np.argmin(dpos + ROTATION_WEIGHT * dang)])


def state_paths(model: ActionModel, start_state: int | None = None, min_prob: float = 0.0) -> list[StatePath]:
    """Every candidate path of Alg. 1 (one per prior/terminal pair that connects), best first.

    Parameters
    ----------
    model : fitted HMM with ``startprob_`` (N,), ``transmat_`` (N, N), ``endprob_`` (N,) or None
    start_state : int, optional
        Only paths starting in this state (see :func:`nearest_prior_state`).
    min_prob : float
        A state counts as a prior (terminal) state if pi (zeta) exceeds this; the
        paper's rule pi != 0 is ``min_prob=0``.
    """
    log_pi, log_t, log_zeta = _parameters(model)
    n = log_pi.size
    starts = np.flatnonzero(log_pi > np.log(min_prob) if min_prob > 0 else np.isfinite(log_pi))
    if start_state is not None:
        if not 0 <= start_state < n:
            raise DataError(f"start_state: expected a state in 0..{n - 1}, got {start_state}")
        starts = np.array([start_state]) if np.isfinite(log_pi[start_state]) else np.array([], dtype=int)
    ends = np.flatnonzero(log_zeta > np.log(min_prob) if min_prob > 0 else np.isfinite(log_zeta))
    if n == 1:
        return [StatePath((0,), float(log_pi[0] + log_zeta[0]))] if starts.size and ends.size else []
    weights = -log_t
    np.fill_diagonal(weights, np.inf)  # a self-transition never shortens a path
    from scipy.sparse.csgraph import csgraph_from_dense, dijkstra  # here: learning needs no scipy

    graph = csgraph_from_dense(weights, null_value=np.inf)
    dist, pred = dijkstra(graph, directed=True, indices=starts, return_predecessors=True)
    found: list[StatePath] = []
    for row, p in enumerate(starts):
        for z in ends:
            if z != p:
                if not np.isfinite(dist[row, z]):
                    continue
                states, log_path = _walk_back(pred[row], int(p), int(z)), -dist[row, z]
            else:
                # p == z: the most likely single cycle p -> ... -> u -> p.
                back = dist[row] - log_t[:, p]
                back[p] = np.inf
                u = int(np.argmin(back))
                if not np.isfinite(back[u]):
                    continue
                states, log_path = _walk_back(pred[row], int(p), u) + (int(p),), -back[u]
            found.append(StatePath(states, float(log_pi[p] + log_path + log_zeta[z])))
    found.sort(key=lambda s: -s.log_prob)
    return found


def _walk_back(pred: np.ndarray, start: int, end: int) -> tuple[int, ...]:
    path = [int(end)]
    while path[-1] != start:
        path.append(int(pred[path[-1]]))
    return tuple(reversed(path))


def state_path(model: ActionModel, start_pose: np.ndarray | None = None, min_prob: float = 0.0) -> StatePath:
    """The most likely state path of Alg. 1 (lines 1-12).

    With ``start_pose`` (shape (7,), object frame) only paths from the prior
    state nearest it are considered.
    """
    start = None if start_pose is None else nearest_prior_state(model, start_pose, min_prob)
    paths = state_paths(model, start, min_prob)
    if not paths:
        raise DataError("state_path: no prior state connects to a terminal state in the action model")
    return paths[0]


def trajectory(model: ActionModel, path: StatePath | Sequence[int], object_pose: np.ndarray | None = None,
               v_avg: float = 0.1, dt: float = 0.01, angular_speed: float = 0.5) -> Trajectory:
    """Alg. 1 lines 13-17: the emission means along ``path``, on SE(3), splined.

    Parameters
    ----------
    model : fitted action HMM over 7-D poses (object frame)
    path : StatePath or sequence of state indices
    object_pose : array, shape (7,), optional
        Object pose in the robot frame; the result is then in the robot frame,
        otherwise in the object frame.
    v_avg, dt, angular_speed : see :func:`keylfd.execution.trajectory.spline`
    """
    states = _checked_states(model, path)
    means = np.asarray(model.means_, dtype=np.float64)[states]
    return trajectory_through(means, object_pose, v_avg, dt, angular_speed)


def sampled_trajectory(model: ActionModel, path: StatePath | Sequence[int],
                       object_pose: np.ndarray | None = None, v_avg: float = 0.1, dt: float = 0.01,
                       angular_speed: float = 0.5,
                       random_state: int | np.random.Generator | None = None) -> Trajectory:
    """Like :func:`trajectory`, with keyframes drawn from the states' emission Gaussians.

    The keyframes are draws instead of the states' means: a different plan of
    the same skill, for retrying after a monitored failure and for exploring
    executions in self-improvement.  ``model`` needs a
    ``sample(random_state, path=...)`` method (as :class:`keylfd.hmm.GaussianHMM`).
    """
    states = _checked_states(model, path)
    drawn, _ = model.sample(random_state=random_state, path=np.asarray(states, dtype=np.intp))
    return trajectory_through(drawn, object_pose, v_avg, dt, angular_speed)


def _checked_states(model: ActionModel, path: StatePath | Sequence[int]) -> list[int]:
    states = list(path.states if isinstance(path, StatePath) else path)
    means = np.asarray(model.means_)
    if means.ndim != 2 or means.shape[1] != 7:
        raise DataError(f"trajectory: the action model must be over 7-D poses, "
                        f"its means have shape {means.shape}")
    if not states or min(states) < 0 or max(states) >= len(means):
        raise DataError(f"trajectory: path {states} has states outside 0..{len(means) - 1}")
    return states


def keyframe_poses(points: np.ndarray) -> np.ndarray:
    """Keyframe poses from 7-D emission vectors.

    The rotation part is projected onto SO(3), with consistent quaternion signs.
    Returns an array, shape (K, 7): x, y, z, qw, qx, qy, qz, in the frame of ``points`` (the object frame).
    """
    keyframes = poses.project_to_se3(points, "action model keyframes")
    keyframes[:, 3:] = poses.align_quaternion_signs(keyframes[:, 3:])
    return keyframes


def trajectory_through(points: np.ndarray, object_pose: np.ndarray | None = None, v_avg: float = 0.1,
                       dt: float = 0.01, angular_speed: float = 0.5) -> Trajectory:
    """The spline through keyframes ``points`` (K, 7) given in the object frame.

    The result is in the robot frame with ``object_pose``, otherwise in the object frame.
    """
    keyframes = keyframe_poses(points)
    frame = "object"
    if object_pose is not None:
        keyframes = poses.object_to_robot(poses.check_pose(object_pose, "object_pose"), keyframes)
        frame = "robot"
    return spline(keyframes, v_avg=v_avg, dt=dt, angular_speed=angular_speed, frame=frame)
