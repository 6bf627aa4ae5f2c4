"""Goal monitoring (paper Sec. 4.7).

The goal model scores the observations taken at the action keyframes of an
execution with the forward algorithm *including* the terminal probabilities;
the execution is judged a failure when log P(Q; M_G) < log tau.  The paper
fixes log tau = -500 for goal models and -1000 for action models.

:class:`Monitor` does the same online, one observation at a time: ``update``
returns the running log-likelihood (forward alpha summed, no terminal term,
since the execution is not over), ``finish`` applies the terminal term and
returns the same :class:`Verdict` as the offline :func:`monitor`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from collections.abc import Mapping
from typing import Any, Protocol

import numpy as np
from scipy.special import logsumexp

from keylfd.errors import DataError, FormatError, InvalidChoiceError
from keylfd.heldout import min_minus_margin
from keylfd.hmm.protocols import MarkovChain
from keylfd.ranges import check_int

#: The paper's fixed thresholds (log tau).
GOAL_THRESHOLD = -500.0
ACTION_THRESHOLD = -1000.0
#: Who judges an execution: the goal judge (:mod:`keylfd.monitoring.judge`, the default wherever a
#: skill has one) or the paper's whole-sequence likelihood against log tau.
MONITORS: tuple[str, ...] = ("judge", "paper")


def check_monitor(name: str) -> str:
    """``name`` if it is one of :data:`MONITORS`; InvalidChoiceError otherwise."""
    if name not in MONITORS:
        raise InvalidChoiceError("monitor", name, MONITORS)
    return name


class Judge(Protocol):
    """What monitoring needs of a goal judge (:class:`keylfd.monitoring.judge.GoalJudge` is one)."""

    @property
    def progress(self) -> ProgressThreshold | None: ...

    def parts(self, observations: np.ndarray) -> dict[str, Part]: ...
    def accepts(self, parts: Mapping[str, Part]) -> bool: ...
    def running(self, observations: np.ndarray) -> np.ndarray: ...

    @property
    def rule(self) -> Any: ...


class ScoringModel(MarkovChain, Protocol):
    """What monitoring needs of a goal model (a fitted :class:`keylfd.hmm.GaussianHMM` is one)."""

    @property
    def n_features_(self) -> int: ...

    def score(self, X: np.ndarray) -> float: ...
    def forward(self, X: np.ndarray) -> np.ndarray: ...
    def log_emission(self, X: np.ndarray) -> np.ndarray: ...


def json_score(value: float) -> float | None:
    """A score for JSON: a non-finite one (zero probability) becomes None."""
    return float(value) if np.isfinite(value) else None


@dataclass(frozen=True)
class Part:
    """One part of a judge's verdict (:mod:`keylfd.monitoring.judge`): a score against its threshold."""

    score: float
    threshold: float

    @property
    def passed(self) -> bool:
        return bool(self.score >= self.threshold)

    def as_dict(self) -> dict[str, object]:
        return {"score": json_score(self.score), "threshold": float(self.threshold), "passed": self.passed}


@dataclass(frozen=True)
class Verdict:
    """Outcome of monitoring one execution.

    Attributes
    ----------
    log_likelihood : float
        log P(Q; M) with terminal probabilities.
    threshold : float
        log tau the decision used.
    success : bool
        ``log_likelihood >= threshold``.
    running : tuple of float
        Running log-likelihood after each observation keyframe (no terminal term).
    monitor : {"paper", "judge"}
        Which monitor decided ``success``: the paper's (``log_likelihood >= threshold``) or the
        goal judge (:mod:`keylfd.monitoring.judge`: every deciding part of ``parts`` passed).
    parts : dict of str -> Part
        The judge's parts ("end", "course", "change"), empty for the paper's monitor.
    """

    log_likelihood: float
    threshold: float
    success: bool
    running: tuple[float, ...] = field(default_factory=tuple)
    monitor: str = "paper"
    parts: Mapping[str, Part] = field(default_factory=dict)
    #: The judge's parts that decide ``success`` (the others are reported only).
    deciding: tuple[str, ...] = ()

    @property
    def paper_success(self) -> bool:
        """The paper's decision on the same observations, whichever monitor decided."""
        return bool(self.log_likelihood >= self.threshold)

    @property
    def failed_parts(self) -> tuple[str, ...]:
        """The judge's parts that did not pass ("end", "course", "change"), in that order."""
        return tuple(name for name, part in self.parts.items() if not part.passed)

    @property
    def margin(self) -> float:
        """How far ``success`` is from flipping (>= 0: judged successful).

        The paper's monitor: ``log_likelihood - threshold``.  The judge: the smallest
        ``score - threshold`` of its deciding parts (both in nats per keyframe).
        """
        if self.monitor == "judge":
            deciding = [p.score - p.threshold for name, p in self.parts.items() if name in self.deciding]
            return float(min(deciding))
        return self.log_likelihood - self.threshold

    def as_dict(self) -> dict[str, object]:
        out: dict[str, object] = {"log_likelihood": self.log_likelihood, "threshold": self.threshold,
                                  "success": self.success, "running": list(self.running),
                                  "monitor": self.monitor}
        if self.parts:
            out["parts"] = {name: part.as_dict() for name, part in self.parts.items()}
            out["failed_parts"] = list(self.failed_parts)
        return out


def _check_threshold(threshold: float) -> float:
    threshold = float(threshold)
    if math.isnan(threshold):
        raise DataError("threshold: expected a number (log tau), got NaN")
    return threshold


def _observations(model: ScoringModel, observations: np.ndarray) -> np.ndarray:
    q = np.asarray(observations, dtype=np.float64)
    if q.ndim == 1:
        q = q[None, :]
    d = int(model.n_features_)
    if q.ndim != 2 or q.shape[0] == 0 or q.shape[1] != d:
        raise DataError(f"observations: expected shape (p, {d}) with p >= 1 keyframes, "
                        f"got {np.shape(observations)}")
    if not np.isfinite(q).all():
        row = int(np.argwhere(~np.isfinite(q))[0, 0])
        raise DataError(f"observations: keyframe {row} contains NaN or infinite values")
    return q


def _log_terminal(model: ScoringModel) -> np.ndarray:
    zeta = getattr(model, "endprob_", None)
    if zeta is None:
        return np.zeros(len(model.startprob_))
    with np.errstate(divide="ignore"):
        return np.log(np.asarray(zeta, dtype=np.float64))


def monitor(model: ScoringModel, observations: np.ndarray, threshold: float = GOAL_THRESHOLD,
            judge: Judge | None = None) -> Verdict:
    """Judge an execution from its observation keyframes, array shape (p, D).

    Without ``judge`` the paper's monitor decides (log P(Q; M) >= ``threshold``); with one, the
    judge's parts decide, and the verdict still carries the paper's log-likelihood.
    """
    threshold = _check_threshold(threshold)
    q = _observations(model, observations)
    alpha = model.forward(q)
    running = tuple(float(v) for v in logsumexp(alpha, axis=1))
    ll = float(model.score(q))
    if judge is None:
        return Verdict(ll, threshold, bool(ll >= threshold), running)
    parts = judge.parts(q)
    return Verdict(ll, threshold, judge.accepts(parts), running, "judge", parts, judge.rule.parts)


class Monitor:
    """Online monitoring: feed observation keyframes one at a time.

    Parameters
    ----------
    model : fitted goal HMM
    threshold : float
        log tau of the final decision.
    """

    def __init__(self, model: ScoringModel, threshold: float = GOAL_THRESHOLD, judge: Judge | None = None):
        self.model = model
        self.judge = judge
        self.threshold = _check_threshold(threshold)
        with np.errstate(divide="ignore"):
            self._log_pi = np.log(np.asarray(model.startprob_, dtype=np.float64))
            self._log_t = np.log(np.asarray(model.transmat_, dtype=np.float64))
        self._log_zeta = _log_terminal(model)
        self.reset()

    def reset(self) -> None:
        """Forget the observations so far."""
        self._alpha: np.ndarray | None = None
        self._running: list[float] = []
        self._seen: list[np.ndarray] = []

    @property
    def running(self) -> tuple[float, ...]:
        return tuple(self._running)

    @property
    def n_observations(self) -> int:
        return len(self._running)

    def update(self, observation: np.ndarray) -> float:
        """Add one observation keyframe, shape (D,); return the running log-likelihood."""
        q = _observations(self.model, observation)
        if q.shape[0] != 1:
            raise DataError(f"Monitor.update: expected one observation of shape ({q.shape[1]},), "
                            f"got {q.shape[0]}")
        log_b = self.model.log_emission(q)[0]
        if self._alpha is None:
            alpha = self._log_pi + log_b
        else:
            alpha = logsumexp(self._alpha[:, None] + self._log_t, axis=0) + log_b
        self._alpha = alpha
        self._seen.append(q[0])
        value = float(logsumexp(alpha))
        self._running.append(value)
        return value

    def finish(self) -> Verdict:
        """The terminal-weighted verdict on the observations so far (as :func:`monitor` would give)."""
        if self._alpha is None:
            raise DataError("Monitor.finish: no observation keyframe was given")
        ll = float(logsumexp(self._alpha + self._log_zeta))
        if self.judge is None:
            return Verdict(ll, self.threshold, bool(ll >= self.threshold), self.running)
        parts = self.judge.parts(np.stack(self._seen))
        return Verdict(ll, self.threshold, self.judge.accepts(parts), self.running, "judge", parts,
                       self.judge.rule.parts)


def running_scores(model: ScoringModel, observations: np.ndarray) -> np.ndarray:
    """Running log-likelihood after each keyframe (forward alpha summed, no terminal term), shape (p,)."""
    q = _observations(model, observations)
    return logsumexp(model.forward(q), axis=1)


@dataclass(frozen=True)
class ProgressThreshold:
    """A threshold on the running log-likelihood that depends on how far the execution is.

    In the spirit of Park et al. (2016)'s progress-varying threshold: after
    keyframe k of an execution, the running log-likelihood of the observations
    so far is compared with ``thresholds[k]``, learned from the demonstrations'
    forward scores at keyframe index k.  Indices past the last learned one use
    the last threshold.

    Attributes
    ----------
    thresholds : tuple of float
        One per keyframe index 0, 1, ...
    support : tuple of int
        How many demonstrations reached each index.
    """

    thresholds: tuple[float, ...]
    support: tuple[int, ...] = ()

    def __post_init__(self) -> None:
        if not self.thresholds or not all(math.isfinite(t) for t in self.thresholds):
            raise DataError("ProgressThreshold: expected at least one finite threshold")

    def at(self, k: int) -> float:
        """The threshold after keyframe ``k`` (0-based)."""
        if k < 0:
            raise DataError(f"ProgressThreshold.at: keyframe index must be >= 0, got {k}")
        return self.thresholds[min(k, len(self.thresholds) - 1)]

    @classmethod
    def from_running(cls, running: list[np.ndarray], rel_margin: float = 0.5, abs_margin: float = 1.0,
                     min_support: int = 2) -> ProgressThreshold:
        """Learn from running scores of demonstrations (ideally held out: see ``keylfd.study``).

        At every index k reached by at least ``min_support`` demonstrations,
        tau_k = min(r_k) - max(abs_margin, rel_margin * (median(r_k) - min(r_k))):
        every demonstration passes, with a margin that grows with their spread.
        Later indices, reached by fewer demonstrations, keep the last such threshold.
        """
        runs = [np.asarray(r, dtype=np.float64) for r in running]
        if not runs or any(r.ndim != 1 or r.size == 0 for r in runs):
            raise DataError("ProgressThreshold.from_running: expected a non-empty list of 1-D score arrays")
        longest = max(r.size for r in runs)
        thresholds: list[float] = []
        support: list[int] = []
        for k in range(longest):
            column = np.array([r[k] for r in runs if r.size > k])
            column = column[np.isfinite(column)]
            if column.size < min_support:
                break
            thresholds.append(min_minus_margin(column, rel_margin, abs_margin))
            support.append(int(column.size))
        if not thresholds:
            raise DataError(f"ProgressThreshold.from_running: fewer than {min_support} finite scores "
                            "at keyframe 0")
        return cls(tuple(thresholds), tuple(support))

    @classmethod
    def fit(cls, model: ScoringModel, sequences: list[np.ndarray], **rule: Any) -> ProgressThreshold:
        """Learn from the model's own training sequences (in-sample scores: optimistic)."""
        return cls.from_running([running_scores(model, s) for s in sequences], **rule)

    def as_dict(self) -> dict[str, object]:
        """JSON-ready form (a saved :class:`keylfd.skill.Skill` keeps it)."""
        return {"thresholds": [float(t) for t in self.thresholds], "support": [int(n) for n in self.support]}

    @classmethod
    def from_dict(cls, d: object, where: str = "progress") -> ProgressThreshold:
        """Inverse of :meth:`as_dict`; a FormatError naming ``where`` if it is not one."""
        try:
            if not isinstance(d, dict):
                raise TypeError(f"expected an object, got {type(d).__name__}")
            thresholds = tuple(float(t) for t in d["thresholds"])
            support = tuple(check_int(n, "support", 0) for n in d.get("support", []))
            return cls(thresholds, support)
        except (KeyError, TypeError, ValueError, DataError) as err:
            raise FormatError(f"{where}: expected {{thresholds: [finite numbers], support: [counts]}} "
                              f"({err})") from None


@dataclass(frozen=True)
class Alarm:
    """Outcome of one online monitoring step."""

    keyframe: int
    running: float
    threshold: float

    @property
    def failed(self) -> bool:
        return self.running < self.threshold


class EarlyMonitor(Monitor):
    """Online monitoring that raises an alarm as soon as the running score drops below its progress threshold.

    ``check(q)`` adds one observation and returns an :class:`Alarm`; once the
    execution is over, ``finish()`` gives the usual terminal-weighted verdict.  With a
    ``judge`` the running score is the judge's course in its chosen features (and
    ``progress`` its thresholds, by default ``judge.progress``).
    """

    def __init__(self, model: ScoringModel, progress: ProgressThreshold | None = None,
                 threshold: float = GOAL_THRESHOLD, judge: Judge | None = None):
        super().__init__(model, threshold, judge)
        chosen = progress if progress is not None else judge.progress if judge is not None else None
        if chosen is None:
            raise DataError("EarlyMonitor: expected progress thresholds (or a judge that has them)")
        self.progress = chosen

    def check(self, observation: np.ndarray) -> Alarm:
        value = self.update(observation)
        k = self.n_observations - 1
        if self.judge is not None:
            value = float(self.judge.running(np.stack(self._seen))[-1])
        return Alarm(k, value, self.progress.at(k))


def start_score(model: ScoringModel, observation: np.ndarray) -> float:
    """log sum_i pi_i N(q; mu_i, Sigma_i): how well one observation fits the model's start states.

    The score behind the pre-condition check (paper Sec. 7.2): before executing, is the
    scene one the skill starts from?  On its own, over all 43 features, it does not tell an
    already-closed box from an open one in the study; :mod:`keylfd.monitoring.precondition` has rules that do.
    """
    q = _observations(model, observation)
    if q.shape[0] != 1:
        raise DataError(f"start_score: expected one observation keyframe, got {q.shape[0]}")
    with np.errstate(divide="ignore"):
        log_pi = np.log(np.asarray(model.startprob_, dtype=np.float64))
    return float(logsumexp(log_pi + model.log_emission(q)[0]))
