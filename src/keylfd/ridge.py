"""The goal model's ridge, chosen from the demonstrations by held-out likelihood.

A goal model's states are 43-D Gaussians fitted to a handful of keyframes each,
so their covariances are set mostly by the ridge ``reg_covar`` (standardised
units, :class:`keylfd.hmm.GaussianHMM`).  With a ridge too small a new
demonstration scores decades below the training ones, and the paper's fixed
log tau = -500 means nothing; with one too large every observation looks alike.
Which is right depends on how many demonstrations there are and how much they
vary, so the ridge is chosen from the demonstrations themselves, by one rule for
every skill:

    ridge = argmax over ``grid`` of mean_k log P(X_k; M_{-k}(ridge))

the mean held-out log-likelihood of an inner cross-validation
(:mod:`keylfd.heldout`: K = min(n, ``max_folds``) folds, a BIC selection per
fold with ``restarts`` restarts, the fold's held-out sequences scored whole).
A fold whose fits all fail makes that ridge's mean ``-inf``; among equal means
the larger ridge wins (the more regular model).  The folds' seeds come from
``random_state`` of the search, not from the caller's, so the same
demonstrations give the same ridge wherever a model is fitted on them (the
skill monitoring a trial and its calibrated threshold agree).  With fewer than
``MIN_SEQUENCES`` sequences nothing can be held out and the fixed
``DEFAULT_RIDGE`` is used (``fallback=True``).
"""

from __future__ import annotations

import math
import time
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from keylfd import tally
from keylfd.errors import DataError
from keylfd.heldout import bic_fit, heldout_scores, sequence_score
from keylfd.ranges import check_int

#: The ridges tried (standardised units: 1 is the data's own variance per feature), from the HMM's old
#: fixed default up to ten times the data's variance.
RIDGE_GRID: tuple[float, ...] = (1e-3, 1e-2, 0.1, 0.3, 1.0, 3.0, 10.0)
#: The ridge when there are too few sequences to hold one out (the HMM's default).
DEFAULT_RIDGE = 1e-3
#: Fewest sequences for the search (one held out, at least two to fit on).
MIN_SEQUENCES = 3


@dataclass(frozen=True)
class RidgeSearch:
    """Hyperparameters of the ridge choice (module docstring).

    Attributes
    ----------
    grid : tuple of float
        Candidate ridges (> 0), in increasing order.
    max_folds : int
        At most this many inner folds (>= 2).
    restarts : int
        Baum-Welch restarts per number of states in each fold's BIC selection (>= 1).  Fewer than
        the model's own: the search runs ``len(grid) * max_folds`` selections in every fit of a
        goal model (the study's cross-validation fits hundreds); the ridges it ranks differ by
        orders of magnitude in held-out likelihood.
    random_state : int
        Seeds the folds and their fits.
    """

    grid: tuple[float, ...] = RIDGE_GRID
    max_folds: int = 4
    restarts: int = 2
    random_state: int = 0

    def __post_init__(self) -> None:
        grid = tuple(float(g) for g in self.grid)
        if not grid or any(not math.isfinite(g) or g <= 0 for g in grid) or list(grid) != sorted(set(grid)):
            raise DataError("ridge grid: expected distinct finite ridges > 0 in increasing order, "
                            f"got {self.grid!r}")
        object.__setattr__(self, "grid", grid)
        for name, low in (("max_folds", 2), ("restarts", 1), ("random_state", 0)):
            check_int(getattr(self, name), f"ridge search {name}", low)

    def as_dict(self) -> dict[str, object]:
        return {"grid": list(self.grid), "max_folds": int(self.max_folds), "restarts": int(self.restarts),
                "random_state": int(self.random_state),
                "rule": "argmax over the grid of the mean held-out log-likelihood of an inner K-fold CV "
                        "(K = min(n, max_folds)); ties: the larger ridge"}

    @classmethod
    def from_dict(cls, d: object) -> RidgeSearch:
        """Inverse of :meth:`as_dict` (its ``rule`` text is ignored); DataError if ``d`` is not one."""
        if not isinstance(d, Mapping):
            raise DataError(f"ridge search: expected an object, got {type(d).__name__}")
        return cls(**{k: v for k, v in d.items() if k != "rule"})


@dataclass(frozen=True)
class RidgeChoice:
    """The chosen ridge and the evidence behind it.

    Attributes
    ----------
    ridge : float
        The chosen ``reg_covar`` (standardised units).
    grid : tuple of float
    mean_scores : tuple of float
        Mean held-out log-likelihood per ridge of the grid (``-inf``: some sequence unexplained).
    n_folds : int
        K (0 for the fallback).
    fallback : bool
        True when there were too few sequences and ``DEFAULT_RIDGE`` was used.
    """

    ridge: float
    grid: tuple[float, ...] = ()
    mean_scores: tuple[float, ...] = ()
    n_folds: int = 0
    fallback: bool = False

    def as_dict(self) -> dict[str, object]:
        return {"ridge": self.ridge, "grid": list(self.grid),
                "mean_scores": [s if math.isfinite(s) else None for s in self.mean_scores],
                "n_folds": self.n_folds, "fallback": self.fallback}


def choose_ridge(sequences: Sequence[np.ndarray], search: RidgeSearch = RidgeSearch(),
                 covariance: str = "full", **hmm_kwargs: Any) -> RidgeChoice:
    """The ridge of the grid whose models score held-out sequences best on average (module docstring).

    Parameters
    ----------
    sequences : list of array, shape (T_k, D)
        The goal keyframes the model will be fitted on.
    search : RidgeSearch
    covariance, **hmm_kwargs
        As for the model itself (:func:`keylfd.hmm.select_bic`), without ``reg_covar``.
    """
    if "reg_covar" in hmm_kwargs:
        raise DataError("choose_ridge: reg_covar is what is being chosen, do not pass it")
    seqs = [np.asarray(s, dtype=np.float64) for s in sequences]
    if len(seqs) < MIN_SEQUENCES:
        return RidgeChoice(DEFAULT_RIDGE, search.grid, (), 0, True)
    settings = {"grid": search.grid, "max_folds": search.max_folds, "restarts": search.restarts,
                "covariance": covariance, **hmm_kwargs}
    key = tally.content_key(seqs, search.random_state, settings)
    if key is not None and key in _KNOWN and tally.remembering_now():
        tally.record("choose_ridge_reused", key)
        return _KNOWN[key]
    t0 = time.perf_counter()
    try:
        choice = _search(seqs, search, covariance, hmm_kwargs)
    finally:
        tally.record("choose_ridge", key, seconds=time.perf_counter() - t0)
    if key is not None:
        _KNOWN[key] = choice
    return choice


#: Ridge choices made in this process (or handed to it by :func:`remember_choices`), by the content
#: key of everything the choice depends on: the sequences' bytes, the search and the model settings.
#: The search is deterministic (its folds and fits are seeded by ``search.random_state``), so a
#: repeated training set gets the choice it would have computed, without the 7 x K selections
#: (looked up inside :func:`keylfd.tally.remembering` only, as the selections' memo).
_KNOWN: dict[str, RidgeChoice] = {}


def known_choices() -> dict[str, RidgeChoice]:
    """A copy of this process's ridge choices by content key (to hand to another process)."""
    return dict(_KNOWN)


def remember_choices(choices: Mapping[str, RidgeChoice]) -> None:
    """Add choices made elsewhere by :func:`choose_ridge` (their keys are its content keys)."""
    for key, choice in choices.items():
        if not isinstance(choice, RidgeChoice):
            raise DataError(f"remember_choices: expected RidgeChoice values, got {type(choice).__name__}")
        _KNOWN[str(key)] = choice


def _search(seqs: list[np.ndarray], search: RidgeSearch, covariance: str,
            hmm_kwargs: dict[str, Any]) -> RidgeChoice:
    """:func:`choose_ridge` on checked arguments (at least ``MIN_SEQUENCES`` sequences)."""
    means = []
    k = 0
    for ridge in search.grid:
        fit = bic_fit(search.restarts, covariance, reg_covar=ridge, **hmm_kwargs)
        scores, k = heldout_scores(seqs, sequence_score, fit, search.max_folds, search.random_state)
        finite = [s for s in scores if s is not None]
        means.append(-math.inf if len(finite) < len(scores) else float(np.mean(finite)))
    best = len(means) - 1 - int(np.argmax(means[::-1]))  # the last (largest) of the equal best
    return RidgeChoice(search.grid[best], search.grid, tuple(means), k, False)


def check_ridge(ridge: object) -> float | str:
    """A ridge setting: ``"auto"`` or a finite number > 0 (as a float); DataError otherwise."""
    if isinstance(ridge, str):
        if ridge != "auto":
            raise DataError(f"goal ridge: expected 'auto' or a number > 0, got {ridge!r}")
        return ridge
    if isinstance(ridge, bool) or not isinstance(ridge, (int, float, np.floating)) or not ridge > 0 \
            or not math.isfinite(ridge):
        raise DataError(f"goal ridge: expected 'auto' or a finite number > 0, got {ridge!r}")
    return float(ridge)


def resolve_ridge(ridge: float | str, sequences: Sequence[np.ndarray], search: RidgeSearch = RidgeSearch(),
                  covariance: str = "full", **hmm_kwargs: Any) -> RidgeChoice:
    """``ridge="auto"``: :func:`choose_ridge`; a number: that ridge (no search)."""
    setting = check_ridge(ridge)
    if isinstance(setting, str):
        return choose_ridge(sequences, search, covariance, **hmm_kwargs)
    return RidgeChoice(setting)


def with_goal_ridge(sequences: Sequence[np.ndarray], hmm_kwargs: dict[str, Any], covariance: str = "full",
                    search: RidgeSearch = RidgeSearch()) -> dict[str, Any]:
    """``hmm_kwargs`` for a goal model fitted on ``sequences``: ``reg_covar`` kept if it is a number,
    chosen by :func:`choose_ridge` if it is absent or ``"auto"``.

    What every held-out user of goal models (calibrated threshold, progress thresholds,
    pre-condition check) calls, so that its inner models have the ridge of the model it serves.
    """
    kwargs = dict(hmm_kwargs)
    ridge = kwargs.pop("reg_covar", "auto")
    kwargs["reg_covar"] = resolve_ridge(ridge, sequences, search, covariance, **kwargs).ridge
    return kwargs
