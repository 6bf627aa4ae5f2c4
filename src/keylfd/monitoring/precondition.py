"""Pre-condition check (paper Sec. 7.2): is the skill executable from the scene in front of the robot?

Before executing, the goal keyframe of the current scene (the first keyframe of
an execution: centroid and yaw 0 by construction, everything else as perceived)
is scored against the goal model's start states with
:func:`keylfd.monitoring.monitor.start_score`, s(q) = log sum_i pi_i N(q; mu_i, Sigma_i).
A scene whose object looks like the one the demonstrations started from is
accepted; one that does not (the box already closed, the object of another
shape or colour) is rejected.

Threshold rule
--------------
As for the calibrated goal threshold (:mod:`keylfd.study.crossval.thresholds`), in-sample
scores of a 43-D HMM fitted to a handful of demonstrations are far too
optimistic, so the threshold comes from held-out start keyframes: a K-fold
cross-validation over the demonstrations (K = min(n, ``max_folds``), i.e.
leave-one-out for one teacher's <= 9), each fold's goal model fitted with
:func:`keylfd.hmm.select_bic` exactly as :meth:`keylfd.skill.Skill.learn` fits
it, the held-out demonstrations' first keyframes scored with ``start_score``::

    threshold = min(s) - max(abs_margin, rel_margin * (median(s) - min(s)))

over the finite held-out scores s: every held-out start passes, with a margin
that grows with their spread.

Optionally (``versus_goal=True``) a second, likelihood-ratio criterion asks
whether the scene looks more like where the demonstrations *start* than where
they *end*: r(q) = s(q) - log sum_i zeta_i N(q; mu_i, Sigma_i), with the
model's terminal weights zeta (the occupancy of the last keyframe's state, a
distribution like pi).  This matters when BIC picks few states and one of them
is a broad catch-all that some demonstrations also start in: that state then
carries start weight, and a scene already in the goal state (a closed box) can
score *higher* under ``s`` than a new, valid start does under the tight start
state -- ``s`` alone cannot tell "not started" from "done".  The demonstrations
contain examples of both: their first keyframes (executable) and their last
ones (the goal reached, i.e. what a "done" scene looks like).  A last keyframe
is made to look like a first one by zeroing its pose-relative features
(``relative``: centroid and yaw, which are 0 at any first keyframe), and the
ratio threshold is the one that best separates the held-out first keyframes
from the held-out last ones (highest balanced accuracy; among equals the one
farthest from every held-out ratio), :func:`separating_threshold`.

Feature subset
--------------
``features`` restricts both scores to some of the goal vector's features: the
exact marginal of every state's Gaussian, N(q_S; mu_{i,S}, Sigma_{i,SS}).  Why:
the demonstrations' first keyframes were perceived with the teacher's hand or
the guided arm next to the object, the pre-condition check's scene with the arm
in its start pose, so the features that depend on what else is in view (point
count, the surface histogram) shift between the two, and a 43-D full covariance
fitted to a handful of keyframes is so tight along them that a valid new scene
scores like an outlier.  The object's colour and box geometry do not depend on
that (as long as the object is not hidden).

With fewer than ``MIN_HELD_OUT`` demonstrations, or no finite held-out score,
the rule falls back to the in-sample scores of the model fitted on all of them
(inflated, so the threshold is too high: it rejects valid scenes it should
accept) and says so
(``fallback=True``).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Protocol

import numpy as np
from scipy.special import logsumexp

from keylfd.data.demonstration import DemoSet
from keylfd.errors import DataError, FormatError
from keylfd.heldout import bic_fit, heldout_scores, min_minus_margin
from keylfd.hmm import select_bic
from keylfd.monitoring.monitor import ScoringModel, start_score
from keylfd.ranges import check_int
from keylfd.ridge import with_goal_ridge

#: Fewest demonstrations for the held-out rule (one held out, at least two to fit on).
MIN_HELD_OUT = 3


class GaussianScoringModel(ScoringModel, Protocol):
    """A goal model whose emissions have marginals on a feature subset (a GaussianHMM has)."""

    def marginal(self, features: Sequence[int]) -> ScoringModel: ...


def _log_emission(model: GaussianScoringModel, q: np.ndarray, features: tuple[int, ...] | None) -> np.ndarray:
    """log N(q; mu_i, Sigma_i) per state, shape (N,), on all features or the marginal on ``features``."""
    start_score(model, q)  # shape / finiteness checks of the whole observation
    if features is None:
        return model.log_emission(q.reshape(1, -1))[0]
    f = list(features)  # marginal() rejects an index the model does not have
    return model.marginal(f).log_emission(q[f].reshape(1, -1))[0]


def start_score_of(model: GaussianScoringModel, observation: np.ndarray,
                   features: Sequence[int] | None = None) -> float:
    """log sum_i pi_i N(q; mu_i, Sigma_i) (:func:`keylfd.monitoring.monitor.start_score`).

    Optionally on a feature subset ``features``.
    """
    q = np.asarray(observation, dtype=np.float64).reshape(-1)
    with np.errstate(divide="ignore"):
        log_pi = np.log(np.asarray(model.startprob_, dtype=np.float64))
    return float(logsumexp(log_pi + _log_emission(model, q, _features(features))))


def goal_score(model: GaussianScoringModel, observation: np.ndarray,
               features: Sequence[int] | None = None) -> float:
    """log sum_i zeta_i N(q; mu_i, Sigma_i): how well one observation fits the states demonstrations end in.

    ``zeta`` is the model's ``endprob_`` (a distribution over last states, see :mod:`keylfd.hmm`);
    ``features`` as for :func:`start_score_of`.
    """
    q = np.asarray(observation, dtype=np.float64).reshape(-1)
    with np.errstate(divide="ignore"):
        log_zeta = np.log(np.asarray(model.endprob_, dtype=np.float64))
    return float(logsumexp(log_zeta + _log_emission(model, q, _features(features))))


def _features(features: Sequence[int] | None) -> tuple[int, ...] | None:
    if features is None:
        return None
    f = tuple(int(i) for i in features)
    if not f or min(f) < 0 or len(set(f)) != len(f):
        raise DataError(f"features: expected distinct non-negative feature indices, got {features!r}")
    return f


def separating_threshold(positives: np.ndarray, negatives: np.ndarray) -> float:
    """The threshold t (accept ``x >= t``) with the highest balanced accuracy on the two samples.

    Candidates are the midpoints between consecutive distinct finite values and one unit beyond
    the extremes; among equally accurate ones, the one farthest from every finite value wins
    (the middle of the widest gap).  Values may be +-inf (they still count).
    """
    pos, neg = np.asarray(positives, dtype=np.float64), np.asarray(negatives, dtype=np.float64)
    if pos.size == 0 or neg.size == 0 or np.isnan(pos).any() or np.isnan(neg).any():
        raise DataError("separating_threshold: expected two non-empty samples without NaN")
    values = np.unique(np.concatenate([pos, neg]))
    values = values[np.isfinite(values)]
    if values.size == 0:
        return 0.0
    cands = np.concatenate([[values[0] - 1.0], (values[:-1] + values[1:]) / 2, [values[-1] + 1.0]])
    acc = 0.5 * ((pos[None, :] >= cands[:, None]).mean(axis=1) + (neg[None, :] < cands[:, None]).mean(axis=1))
    gap = np.min(np.abs(cands[:, None] - values[None, :]), axis=1)
    best = np.flatnonzero(acc >= acc.max() - 1e-12)
    return float(cands[best[np.argmax(gap[best])]])


@dataclass(frozen=True)
class PreconditionCheck:
    """A learned accept/reject rule on the start score of the current scene's goal keyframe.

    Attributes
    ----------
    threshold : float
        Lowest accepted ``start_score`` (log density of a 43-D observation).
    ratio_threshold : float or None
        Lowest accepted ``start_score - goal_score``; None when the rule does not use it.
    scores : tuple of float
        Held-out start score of every demonstration's first keyframe (in-sample when ``fallback``),
        ``-inf`` if unexplained.
    start_ratios, end_ratios : tuple of float
        Held-out start-minus-goal log ratios of the first keyframes and of the last keyframes made
        first-like (demonstrations with one keyframe have no last one); empty unless ``versus_goal``.
    n_folds : int
        K of the cross-validation (0 for the in-sample fallback).
    fallback : bool
        True when in-sample scores had to be used.
    rel_margin, abs_margin : float
        The margin rule (module docstring).
    features : tuple of int or None
        The feature subset both scores use (None: all).
    """

    threshold: float
    ratio_threshold: float | None = None
    scores: tuple[float, ...] = ()
    start_ratios: tuple[float, ...] = ()
    end_ratios: tuple[float, ...] = ()
    n_folds: int = 0
    fallback: bool = False
    rel_margin: float = 0.5
    abs_margin: float = 1.0
    features: tuple[int, ...] | None = None

    def __post_init__(self) -> None:
        if not math.isfinite(self.threshold):
            raise DataError(f"PreconditionCheck: threshold must be finite, got {self.threshold}")
        if self.ratio_threshold is not None and not math.isfinite(self.ratio_threshold):
            raise DataError("PreconditionCheck: ratio_threshold must be finite or None, "
                            f"got {self.ratio_threshold}")

    @classmethod
    def fit(cls, demos: DemoSet | Sequence[np.ndarray], restarts: int = 10, random_state: int = 0,
            covariance: str = "full", versus_goal: bool = False, relative: Sequence[int] = (),
            features: Sequence[int] | None = None, rel_margin: float = 0.5, abs_margin: float = 1.0,
            max_folds: int = 10, **hmm_kwargs: float | int) -> PreconditionCheck:
        """Learn the rule from demonstrations' goal sequences (first row = start keyframe).

        Parameters
        ----------
        demos : DemoSet or list of array, shape (T_k, D)
            A DemoSet gives ``goal_sequences(include_goal_only=True)`` (as the goal model is learned).
        restarts, covariance, **hmm_kwargs
            As for the goal model (:func:`keylfd.hmm.select_bic`); without ``reg_covar`` its ridge
            is chosen from the sequences as :meth:`keylfd.skill.Skill.learn` does.
        random_state : int
            Seeds the fold assignment and the fold models.
        versus_goal : bool
            Also learn the start-versus-goal ratio criterion.
        relative : sequence of int
            Feature indices that are relative to the first keyframe (0 there): zeroed in a last
            keyframe to make it look like a first one (for the 43-D goal vector: centroid 4, 5, 6
            and yaw 7, ``keylfd.perception.features.CENTROID`` / ``YAW``).
        features : sequence of int or None
            Score only these features (exact Gaussian marginals; module docstring); None: all.
        rel_margin, abs_margin : float
            Margin rule (>= 0).
        max_folds : int
            Upper bound on K (>= 2).
        """
        seqs = demos.goal_sequences(include_goal_only=True) if isinstance(demos, DemoSet) else list(demos)
        seqs = [np.asarray(s, dtype=np.float64) for s in seqs]
        if len(seqs) < 2:
            raise DataError(f"PreconditionCheck.fit: needs at least 2 goal demonstrations, got {len(seqs)}")
        if any(s.ndim != 2 or s.shape[0] == 0 or s.shape[1] != seqs[0].shape[1] for s in seqs):
            raise DataError("PreconditionCheck.fit: every goal sequence must be an array (T_k >= 1, D), "
                            "same D")
        rel = np.asarray(relative, dtype=int).reshape(-1)
        feats = _features(features)
        if feats is not None and max(feats) >= seqs[0].shape[1]:
            raise DataError(f"PreconditionCheck.fit: feature indices must be in 0..{seqs[0].shape[1] - 1}")
        if rel.size and (rel.min() < 0 or rel.max() >= seqs[0].shape[1]):
            raise DataError("PreconditionCheck.fit: relative feature indices must be "
                            f"in 0..{seqs[0].shape[1] - 1}")
        for name, value in (("rel_margin", rel_margin), ("abs_margin", abs_margin)):
            if not np.isfinite(value) or value < 0:
                raise DataError(f"PreconditionCheck.fit: {name} must be a finite number >= 0, got {value!r}")
        if isinstance(max_folds, bool) or int(max_folds) < 2:
            raise DataError(f"PreconditionCheck.fit: max_folds must be an integer >= 2, got {max_folds!r}")

        def as_first(seq: np.ndarray) -> np.ndarray:
            last = seq[-1].copy()
            last[rel] = 0.0
            return last

        n = len(seqs)
        ridge_kw = with_goal_ridge(seqs, hmm_kwargs, covariance)
        fit_kw = dict(restarts=restarts, covariance=covariance, **ridge_kw)
        scores = np.full(n, -np.inf)
        starts = np.full(n, -np.inf)
        ends = np.full(n, np.nan)  # NaN: no last keyframe, or its fold failed
        k = 0
        if n >= MIN_HELD_OUT:
            def held_out(model, seq: np.ndarray) -> tuple[float, float, float]:
                score, ratio = _scores(model, seq[0], feats)
                return score, ratio, _scores(model, as_first(seq), feats)[1] if len(seq) > 1 else np.nan

            # A fold whose every fit failed: its held-out starts count as unexplained.
            triples, k = heldout_scores(seqs, held_out, bic_fit(**fit_kw), int(max_folds), random_state)
            for i, t in enumerate(triples):
                if t is not None:
                    scores[i], starts[i], ends[i] = t
        fallback = not np.isfinite(scores).any()
        if fallback:  # too few demonstrations (or no usable fold): in-sample scores, and say so
            model, _ = select_bic(seqs, random_state=int(random_state), **fit_kw)
            pairs = [_scores(model, s[0], feats) for s in seqs]
            scores, starts = np.array([p[0] for p in pairs]), np.array([p[1] for p in pairs])
            ends = np.array([_scores(model, as_first(s), feats)[1] if len(s) > 1 else np.nan for s in seqs])
            k = 0
        finite = np.isfinite(scores)
        if not finite.any():
            raise DataError("PreconditionCheck.fit: the goal model gives every start keyframe zero density")
        threshold = min_minus_margin(scores[finite], rel_margin, abs_margin)
        ratio_threshold = None
        ends = ends[~np.isnan(ends)]
        if versus_goal and ends.size:
            ratio_threshold = separating_threshold(starts, ends)
        return cls(threshold, ratio_threshold, tuple(float(s) for s in scores),
                   tuple(float(r) for r in starts) if versus_goal else (),
                   tuple(float(r) for r in ends) if versus_goal else (), k, bool(fallback),
                   float(rel_margin), float(abs_margin), feats)

    def ratio(self, goal_model: GaussianScoringModel, observation: np.ndarray) -> float:
        """``start_score - goal_score`` of one observation (``-inf`` when the start score is)."""
        return _scores(goal_model, observation, self.features)[1]

    def check(self, goal_model: GaussianScoringModel, observation: np.ndarray) -> tuple[bool, float, float]:
        """Is the skill executable from the scene whose goal keyframe is ``observation``, shape (D,)?

        Returns
        -------
        ok : bool
            Accepted: ``score >= threshold`` (and the ratio criterion holds, if the rule has one).
        score : float
            The start score (on ``features``; ``-inf``: zero density).
        threshold : float
        """
        score, ratio = _scores(goal_model, observation, self.features)
        ok = score >= self.threshold
        if self.ratio_threshold is not None:
            ok = ok and ratio >= self.ratio_threshold
        return bool(ok), float(score), float(self.threshold)

    def as_dict(self) -> dict[str, object]:
        """JSON-ready form (non-finite scores become None)."""
        def j(v: float) -> float | None:
            return float(v) if math.isfinite(v) else None
        return {"threshold": self.threshold, "ratio_threshold": self.ratio_threshold,
                "scores": [j(s) for s in self.scores], "start_ratios": [j(r) for r in self.start_ratios],
                "end_ratios": [j(r) for r in self.end_ratios], "n_folds": self.n_folds,
                "fallback": self.fallback, "rel_margin": self.rel_margin, "abs_margin": self.abs_margin,
                "features": None if self.features is None else list(self.features),
                "rule": "start score >= min(s) - max(abs_margin, rel_margin * (median(s) - min(s))), "
                        "s = held-out start scores; ratio rule: start - goal log ratio >= the threshold "
                        "best separating held-out first keyframes from held-out last keyframes"}


    @classmethod
    def from_dict(cls, d: object, where: str = "precondition") -> PreconditionCheck:
        """Inverse of :meth:`as_dict` (None scores back to ``-inf``); a FormatError naming ``where``."""
        def f(v: object) -> float:
            return -math.inf if v is None else float(v)  # type: ignore[arg-type]
        try:
            if not isinstance(d, dict):
                raise TypeError(f"expected an object, got {type(d).__name__}")
            ratio = d.get("ratio_threshold")
            feats = d.get("features")
            return cls(float(d["threshold"]), None if ratio is None else float(ratio),
                       tuple(f(v) for v in d.get("scores", [])),
                       tuple(f(v) for v in d.get("start_ratios", [])),
                       tuple(f(v) for v in d.get("end_ratios", [])),
                       check_int(d.get("n_folds", 0), "n_folds", 0),
                       bool(d.get("fallback", False)), float(d.get("rel_margin", 0.5)),
                       float(d.get("abs_margin", 1.0)),
                       None if feats is None else tuple(check_int(i, "features", 0) for i in feats))
        except (KeyError, TypeError, ValueError, DataError) as err:
            raise FormatError(f"{where}: not a pre-condition check ({err})") from None


def _scores(model: GaussianScoringModel, first: np.ndarray,
            features: tuple[int, ...] | None = None) -> tuple[float, float]:
    """(start score, start-minus-goal log ratio) of one keyframe.

    The ratio is -inf when the start score is.
    """
    s = start_score_of(model, first, features)
    if math.isnan(s):
        raise DataError("PreconditionCheck: the goal model gave a NaN start score")
    if not math.isfinite(s):
        return s, -math.inf
    return s, s - goal_score(model, first, features)
