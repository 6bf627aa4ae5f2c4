"""Beyond the paper (its Sec. 4.7): early failure detection from progress-dependent thresholds.

*Early stop.*  During an execution the goal model's running log-likelihood
after keyframe k (forward variables summed, no terminal term) is compared with
a progress-dependent threshold (:class:`keylfd.monitoring.monitor.ProgressThreshold`).
Those thresholds are learned here from **held-out** running scores of the
demonstrations: an inner K-fold cross-validation (K = min(n, ``max_folds``))
fits the goal model on the other folds exactly as :meth:`keylfd.skill.Skill.learn`
does (BIC selection, same hyperparameters) and scores the held-out
demonstrations keyframe by keyframe.  In-sample scores would be optimistic and
raise false alarms on every new execution.

Retrying with another plan is :func:`keylfd.execution.planning.retry_plans`.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np

from keylfd.errors import DataError
from keylfd.heldout import bic_fit, heldout_scores
from keylfd.monitoring.monitor import ProgressThreshold, running_scores
from keylfd.ridge import with_goal_ridge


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
        raise DataError("heldout_running: needs at least 3 demonstrations (2 to fit, 1 to hold out), "
                        f"got {n}")
    hmm_kwargs = with_goal_ridge(seqs, hmm_kwargs, covariance)
    runs, _ = heldout_scores(seqs, running_scores, bic_fit(restarts, covariance, **hmm_kwargs), max_folds,
                             random_state)
    return [np.full(len(s), -np.inf) if r is None else r for s, r in zip(seqs, runs)]


def fit_progress_threshold(sequences: Sequence[np.ndarray], restarts: int = 10, random_state: int = 0,
                           max_folds: int = 10, rel_margin: float = 0.5, abs_margin: float = 1.0,
                           min_support: int = 2, covariance: str = "full",
                           **hmm_kwargs: Any) -> ProgressThreshold:
    """A progress-dependent threshold from held-out running scores (see the module docstring).

    tau_k = min(r_k) - max(abs_margin, rel_margin * (median(r_k) - min(r_k))) over the
    held-out running scores r_k after keyframe k (:meth:`ProgressThreshold.from_running`).
    """
    runs = heldout_running(sequences, restarts, random_state, max_folds, covariance, **hmm_kwargs)
    return ProgressThreshold.from_running(runs, rel_margin=rel_margin, abs_margin=abs_margin,
                                          min_support=min_support)
