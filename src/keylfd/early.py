"""Beyond the paper (its Sec. 4.7 and 7.2): early failure detection and retrying with another plan.

*Early stop.*  During an execution the goal model's running log-likelihood
after keyframe k (forward variables summed, no terminal term) is compared with
a progress-dependent threshold (:class:`keylfd.monitor.ProgressThreshold`).
Those thresholds are learned here from **held-out** running scores of the
demonstrations: an inner K-fold cross-validation (K = min(n, ``max_folds``))
fits the goal model on the other folds exactly as :meth:`keylfd.skill.Skill.learn`
does (BIC selection, same hyperparameters) and scores the held-out
demonstrations keyframe by keyframe.  In-sample scores would be optimistic and
raise false alarms on every new execution.

*Retry.*  :func:`retry_plans` yields different plans of one skill, best first:
the state path of the skill's planner (:mod:`keylfd.planners`, the library's
default unless told), then the other planners' paths where they differ and
keep every state most demonstrations visit, then trajectories whose keyframes
are drawn from the states' emission Gaussians along the first path.  A path
that leaves out a demonstrated step (Alg. 1's shortest chains often do) is
not worth a try of its own: resampling the keyframes of a complete path
varies what most often goes wrong (how far, how low, how much tilt).
"""

from __future__ import annotations

from collections.abc import Iterator, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from keylfd import action, planners
from keylfd.errors import DataError
from keylfd.heldout import bic_fit, heldout_scores
from keylfd.monitor import ProgressThreshold, running_scores
from keylfd.ridge import with_goal_ridge
from keylfd.trajectory import Trajectory


def heldout_running(sequences: Sequence[np.ndarray], restarts: int = 10, random_state: int = 0,
                    max_folds: int = 10, covariance: str = "full", **hmm_kwargs: Any) -> list[np.ndarray]:
    """Held-out running log-likelihoods of each sequence, shape (T_k,) each.

    Parameters
    ----------
    sequences : list of array, shape (T_k, D)
        Goal keyframes of the demonstrations.
    restarts, covariance, **hmm_kwargs
        As for :func:`keylfd.hmm.select_bic` (use the settings of the model being monitored);
        without ``reg_covar`` the goal model's ridge is chosen from ``sequences`` as
        :meth:`keylfd.skill.Skill.learn` chooses it (:func:`keylfd.ridge.with_goal_ridge`).
    random_state : int
        Seeds the fold assignment and the inner fits.
    max_folds : int
        At most this many folds (leave-one-out when there are fewer sequences).

    A sequence whose fold could not be fitted gets ``-inf`` scores (it is unexplained).
    """
    seqs = [np.asarray(s, dtype=np.float64) for s in sequences]
    n = len(seqs)
    if n < 3:
        raise DataError(f"heldout_running: needs at least 3 demonstrations (2 to fit, 1 to hold out), got {n}")
    hmm_kwargs = with_goal_ridge(seqs, hmm_kwargs, covariance)
    runs, _ = heldout_scores(seqs, running_scores, bic_fit(restarts, covariance, **hmm_kwargs), max_folds,
                             random_state)
    return [np.full(len(s), -np.inf) if r is None else r for s, r in zip(seqs, runs)]


def fit_progress_threshold(sequences: Sequence[np.ndarray], restarts: int = 10, random_state: int = 0,
                           max_folds: int = 10, rel_margin: float = 0.5, abs_margin: float = 1.0,
                           min_support: int = 2, covariance: str = "full", **hmm_kwargs: Any) -> ProgressThreshold:
    """A progress-dependent threshold from held-out running scores (see the module docstring).

    tau_k = min(r_k) - max(abs_margin, rel_margin * (median(r_k) - min(r_k))) over the
    held-out running scores r_k after keyframe k (:meth:`ProgressThreshold.from_running`).
    """
    runs = heldout_running(sequences, restarts, random_state, max_folds, covariance, **hmm_kwargs)
    return ProgressThreshold.from_running(runs, rel_margin=rel_margin, abs_margin=abs_margin,
                                          min_support=min_support)


@dataclass(frozen=True)
class Plan:
    """One plan of a skill: how it was made, its state path and its trajectory.

    Attributes
    ----------
    kind : {"most_likely", "next_best", "sampled"}
    path : StatePath
    trajectory : Trajectory
    keyframes : array, shape (K, 7)
        The plan's keyframes in the object frame: x, y, z, qw, qx, qy, qz.
    """

    kind: str
    path: action.StatePath
    trajectory: Trajectory
    keyframes: np.ndarray


def retry_plans(skill: Any, object_pose: np.ndarray | None = None, tries: int = 3,
                random_state: int | np.random.Generator | None = None, v_avg: float = 0.1, dt: float = 0.01,
                angular_speed: float = 0.5, planner: str = planners.DEFAULT_PLANNER) -> Iterator[Plan]:
    """Up to ``tries`` different plans of ``skill`` (a :class:`keylfd.skill.Skill`), best first.

    ``planner``'s state path (kind ``"most_likely"``); then the other planners' paths
    (``"next_best"``) that differ from those and skip no state most demonstrations
    visit (:func:`keylfd.planners.common_states`); then keyframes sampled from the
    emission Gaussians along the first path (``"sampled"``, ``random_state`` seeds them).
    ``object_pose`` (shape (7,), robot frame) puts the trajectories in the robot frame.
    """
    if isinstance(tries, bool) or not isinstance(tries, (int, np.integer)) or tries < 1:
        raise DataError(f"tries: expected an integer >= 1, got {tries!r}")
    planners.check_planner(planner)
    model = skill.action_model
    info = getattr(skill, "info", {}) or {}
    best = planners.plan_path(model, info, planner)
    common = set(planners.common_states(info, model.n_states))
    candidates = [best]
    for other in planners.PLANNERS:
        if other != planner:
            try:
                path = planners.plan_path(model, info, other)
            except DataError:
                continue
            if common <= set(path.states):
                candidates.append(path)
    kw = dict(v_avg=v_avg, dt=dt, angular_speed=angular_speed)
    rng = np.random.default_rng(random_state)
    means = np.asarray(model.means_, dtype=np.float64)
    seen: set[tuple[int, ...]] = set()
    made = 0
    for i, path in enumerate(candidates):
        if made == tries:
            return
        if path.states in seen:
            continue
        seen.add(path.states)
        traj = action.trajectory(model, path, object_pose, **kw)
        made += 1
        yield Plan("most_likely" if i == 0 else "next_best", path, traj, action.keyframe_poses(means[list(path.states)]))
    while made < tries:
        drawn, _ = model.sample(random_state=rng, path=np.asarray(best.states, dtype=np.intp))
        traj = action.trajectory_through(drawn, object_pose, **kw)
        made += 1
        yield Plan("sampled", best, traj, action.keyframe_poses(drawn))
