"""Held-out scores of an inner cross-validation, and the one threshold rule built on them.

A goal model is a one-class classifier fitted to a handful of demonstrations:
its in-sample scores are inflated (for a 43-D HMM by hundreds of nats), so
everything that must know how a *new* demonstration scores asks a model that
did not see it.  This module is that engine, used by

- the calibrated goal / action threshold (:func:`keylfd.study.crossval.thresholds.calibrate_threshold`),
- the progress thresholds of early stop (:func:`keylfd.monitoring.progress.fit_progress_threshold`),
- the pre-condition check (:meth:`keylfd.monitoring.precondition.PreconditionCheck.fit`),
- the goal model's ridge (:func:`keylfd.ridge.choose_ridge`).

The steps:

1. :func:`inner_folds`: K = min(n, ``max_folds``) folds over the n training
   sequences (leave-one-out for n <= ``max_folds``), each with its own fit seed.
2. :func:`heldout_scores`: per fold, fit a model on the other folds (by default
   a BIC selection exactly as the model itself is fitted, :func:`bic_fit`) and
   score the held-out sequences with any score function: the whole-sequence
   log-likelihood (:func:`sequence_score`), the running one
   (:func:`keylfd.monitoring.monitor.running_scores`), a start score ...  A fold whose
   every fit failed leaves its sequences unscored (``None``).
3. :class:`MarginRule`: ``min(s) - max(abs_margin, rel_margin * (median(s) - min(s)))``
   over finite held-out scores s: every held-out demonstration passes, with a
   margin that scales with their spread.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any, TypeVar

import numpy as np

from keylfd.errors import DataError
from keylfd.ranges import check_float, check_int

T = TypeVar("T")
#: ``fit(training sequences, seed) -> model``; raises DataError when every fit failed.
Fit = Callable[[list[np.ndarray], int], Any]
#: ``score(model, sequence) -> value``.
Score = Callable[[Any, np.ndarray], T]


def inner_folds(n: int, max_folds: int, random_state: int) -> list[tuple[np.ndarray, np.ndarray, int]]:
    """Folds of an inner K-fold cross-validation over ``n`` sequences, K = min(n, ``max_folds``).

    Returns (train indices, held-out indices, seed of that fold's fit) per fold.  Child 0 of
    ``SeedSequence(random_state)`` shuffles the assignment (only when K < n: otherwise fold j
    holds sequence j, leave-one-out), child j + 1 seeds fold j's fit.
    """
    check_int(max_folds, "max_folds", 2)
    k = min(int(n), int(max_folds))
    children = np.random.SeedSequence(int(random_state)).spawn(k + 1)
    order = np.random.default_rng(children[0]).permutation(n) if k < n else np.arange(n)
    everything = np.arange(n)
    return [(np.setdiff1d(everything, held), held, int(child.generate_state(1)[0]))
            for held, child in zip(np.array_split(order, k), children[1:])]


def bic_fit(restarts: int = 10, covariance: str = "full", **hmm_kwargs: Any) -> Fit:
    """A :data:`Fit` that selects a GaussianHMM by BIC (:func:`keylfd.hmm.select_bic`) with these settings."""
    from keylfd.hmm import select_bic

    def fit(train: list[np.ndarray], seed: int) -> Any:
        return select_bic(train, restarts=restarts, covariance=covariance, random_state=seed,
                          **hmm_kwargs).model

    return fit


def sequence_score(model: Any, sequence: np.ndarray) -> float:
    """log P(X; M) of one whole sequence, with terminal probabilities (:meth:`GaussianHMM.score`)."""
    value = float(model.score(sequence))
    if np.isnan(value):
        raise DataError("score: the model gave a NaN log-likelihood")
    return value


def heldout_scores(sequences: Sequence[np.ndarray], score: Score[T], fit: Fit, max_folds: int = 10,
                   random_state: int = 0) -> tuple[list[T | None], int]:
    """Score every sequence with a model fitted on the other folds.

    Parameters
    ----------
    sequences : list of array, shape (T_k, D)
    score : callable
        ``score(model, sequence)``, e.g. :func:`sequence_score` or
        :func:`keylfd.monitoring.monitor.running_scores`.
    fit : callable
        ``fit(training sequences, seed) -> model`` (:func:`bic_fit`); a DataError (every fit
        failed) leaves that fold's sequences unscored.
    max_folds, random_state
        As for :func:`inner_folds`.

    Returns
    -------
    scores : list
        One per sequence, in order: its held-out score, or None if its fold could not be fitted.
    n_folds : int
        K.
    """
    seqs = list(sequences)
    folds = inner_folds(len(seqs), max_folds, random_state)
    out: list[T | None] = [None] * len(seqs)
    for train, held, seed in folds:
        try:
            model = fit([seqs[i] for i in train], seed)
        except DataError:
            continue
        for i in held:
            out[i] = score(model, seqs[i])
    return out, len(folds)


def min_minus_margin(values: np.ndarray, rel_margin: float = 0.5, abs_margin: float = 1.0) -> float:
    """``min(v) - max(abs_margin, rel_margin * (median(v) - min(v)))`` of finite values ``v`` (non-empty)."""
    v = np.asarray(values, dtype=np.float64)
    if v.size == 0 or not np.isfinite(v).all():
        raise DataError("min_minus_margin: expected a non-empty array of finite scores")
    lo = float(np.min(v))
    return lo - max(float(abs_margin), float(rel_margin) * (float(np.median(v)) - lo))


@dataclass(frozen=True)
class MarginRule:
    """The held-out threshold rule's hyperparameters: K of the inner folds and the margin.

    Attributes
    ----------
    max_folds : int
        At most this many inner folds (>= 2).
    rel_margin, abs_margin : float
        The margin ``max(abs_margin, rel_margin * (median - min))`` below the lowest held-out score (>= 0).
    """

    max_folds: int = 10
    rel_margin: float = 0.5
    abs_margin: float = 1.0

    def __post_init__(self) -> None:
        check_int(self.max_folds, "max_folds", 2)
        for name in ("rel_margin", "abs_margin"):
            check_float(getattr(self, name), name, 0.0)

    def threshold(self, values: np.ndarray) -> float:
        """:func:`min_minus_margin` of the finite ``values``."""
        return min_minus_margin(values, self.rel_margin, self.abs_margin)

    def as_dict(self) -> dict[str, object]:
        return {"name": "inner-cv-min-minus-margin", "max_folds": int(self.max_folds),
                "rel_margin": float(self.rel_margin), "abs_margin": float(self.abs_margin),
                "formula": "min(s) - max(abs_margin, rel_margin * (median(s) - min(s))), "
                           "s = held-out log-likelihoods of an inner K-fold CV over the training "
                           "demonstrations, "
                           "K = min(n, max_folds)"}
