"""Recognition thresholds: the paper's fixed log tau and one calibrated from training data only.

Two rules are reported side by side in every analysis:

``"paper"``
    The paper's fixed log tau (Sec. 6): -500 for goal models, -1000 for action
    models (:data:`keylfd.monitoring.monitor.GOAL_THRESHOLD`, ``ACTION_THRESHOLD``).

``"calibrated"``
    :func:`calibrate_threshold`.  A goal model is a one-class classifier
    trained on successful demonstrations only, so the honest estimate of how a
    *new* successful demonstration scores is the score of a demonstration the
    model did not see: in-sample scores of a 43-D HMM fitted to a handful of
    sequences are inflated by hundreds of nats (on the synthetic set about +250
    in-sample against -100 to -200 held out).  The rule therefore runs an inner
    K-fold cross-validation over the *training* demonstrations of the fold
    (K = min(n, ``max_folds``), i.e. leave-one-out for one teacher's <= 9
    demonstrations): fit on K-1 folds, score the held-out ones, and set

        log tau = min(s) - max(abs_margin, rel_margin * (median(s) - min(s)))

    over the finite held-out scores s.  The minimum accepts every validation
    demonstration; the margin (half the spread between the median and the worst
    held-out demonstration, at least ``abs_margin`` nats) leaves room for the
    unseen tail while scaling with how variable the teacher's demonstrations
    are, which a fixed number of nats cannot do across 7-D and 43-D models.
    The test demonstrations of a fold never enter (tests check this).  With
    fewer than 3 training demonstrations, or no finite held-out score, the rule
    falls back to the paper's value and says so (``fallback=True``).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any, Literal

import numpy as np

from keylfd.execution import poses
from keylfd.errors import DataError, InvalidChoiceError
from keylfd.heldout import MarginRule, heldout_scores
from keylfd.hmm import GaussianHMM, select_bic
from keylfd.monitoring.monitor import ACTION_THRESHOLD, GOAL_THRESHOLD
from keylfd.ridge import with_goal_ridge
from keylfd.skill import prepare_actions

ModelKind = Literal["goal", "action"]
MODEL_KINDS: tuple[str, ...] = ("goal", "action")
RULES: tuple[str, ...] = ("paper", "calibrated")
#: The value of a goal model's "calibrated" rule where the goal judge decides
#: (:mod:`keylfd.monitoring.judge`: its own thresholds, calibrated on held-out demonstrations).
JUDGE = "judge"
PAPER_THRESHOLDS: dict[str, float] = {"goal": GOAL_THRESHOLD, "action": ACTION_THRESHOLD}


#: The calibrated threshold's rule is the held-out engine's one (:class:`keylfd.heldout.MarginRule`).
CalibrationRule = MarginRule


@dataclass(frozen=True)
class Calibration:
    """A calibrated threshold and the evidence behind it.

    Attributes
    ----------
    threshold : float
        log tau.
    scores : tuple of float
        Held-out log-likelihood of every training demonstration, in training
        order (``-inf`` if the inner model gave it zero probability or its fit failed).
    n_folds : int
        K of the inner cross-validation (0 when it did not run).
    fallback : bool
        True when the paper's threshold was used instead (too few demonstrations
        or no finite held-out score).
    """

    threshold: float
    scores: tuple[float, ...]
    n_folds: int
    fallback: bool

    def as_dict(self) -> dict[str, object]:
        return {"threshold": self.threshold, "scores": [json_float(s) for s in self.scores],
                "n_folds": self.n_folds, "fallback": self.fallback}


def json_float(value: float) -> float | None:
    """A float for JSON: non-finite log-likelihoods (zero probability) become ``None``."""
    value = float(value)
    if np.isnan(value):
        raise DataError("log-likelihood: got NaN (expected a number or -inf)")
    return value if np.isfinite(value) else None


def check_kind(kind: str) -> str:
    if kind not in MODEL_KINDS:
        raise InvalidChoiceError("model", kind, MODEL_KINDS)
    return kind


def fit_model(sequences: Sequence[np.ndarray], kind: ModelKind, restarts: int, random_state: int,
              covariance: str = "full", **hmm_kwargs: Any) -> GaussianHMM:
    """A BIC-selected HMM over goal sequences (T_k, D) or action sequences (T_k, 7), object frame.

    A goal model's ``reg_covar`` is chosen from ``sequences`` (:func:`keylfd.ridge.with_goal_ridge`)
    unless ``hmm_kwargs`` gives a number.
    """
    check_kind(kind)
    seqs = [np.asarray(s, dtype=np.float64) for s in sequences]
    if kind == "action":
        seqs = prepare_actions([s.copy() for s in seqs])
    else:  # the goal model's ridge as Skill.learn has it: chosen from these sequences unless given
        hmm_kwargs = with_goal_ridge(seqs, hmm_kwargs, covariance)
    model, _ = select_bic(seqs, restarts=restarts, covariance=covariance, random_state=random_state,
                          **hmm_kwargs)
    return model


def score(model: GaussianHMM, sequence: np.ndarray, kind: ModelKind) -> float:
    """log P(X; M) with terminal probabilities; action quaternions are put on the model's hemisphere first.

    The hemisphere alignment is the one :meth:`keylfd.skill.Skill.recognize_actions` applies.
    """
    x = np.array(sequence, dtype=np.float64)
    if check_kind(kind) == "action":
        x = poses.check_pose(np.atleast_2d(x), "actions")
        reference = poses.common_hemisphere(np.asarray(model.means_)[:, 3:]).mean(axis=0)
        x[:, 3:] = poses.align_to_reference(x[:, 3:], reference)
    value = float(model.score(x))
    if np.isnan(value):
        raise DataError("score: the model gave a NaN log-likelihood")
    return value


def calibrate_threshold(sequences: Sequence[np.ndarray], kind: ModelKind = "goal", restarts: int = 10,
                        random_state: int = 0, rule: CalibrationRule = CalibrationRule(),
                        covariance: str = "full", **hmm_kwargs: Any) -> Calibration:
    """The calibrated log tau of a model trained on ``sequences`` (training data only).

    Parameters
    ----------
    sequences : list of array, shape (T_k, D)
        The training demonstrations of the fold (goal or action keyframes).
    kind : {"goal", "action"}
    restarts, covariance, **hmm_kwargs
        As for the model itself (:func:`keylfd.hmm.select_bic`); a goal model's ``reg_covar``,
        if not given, is chosen once from ``sequences`` (:func:`keylfd.ridge.with_goal_ridge`)
        and every inner model uses it.
    random_state : int
        Seeds the fold assignment and the inner fits.
    rule : CalibrationRule
    """
    paper = PAPER_THRESHOLDS[check_kind(kind)]
    n = len(sequences)
    if n < 3:
        return Calibration(paper, (), 0, True)
    if kind == "goal":  # one ridge for the inner models: the one of the model being calibrated
        hmm_kwargs = with_goal_ridge(sequences, hmm_kwargs, covariance)
    held, k = heldout_scores(
        sequences, lambda model, x: score(model, x, kind),
        lambda train, seed: fit_model(train, kind, restarts, seed, covariance, **hmm_kwargs),
        int(rule.max_folds), random_state)
    # A fold whose every inner fit failed: its held-out demonstrations count as unexplained (-inf).
    scores = np.array([-np.inf if s is None else s for s in held])
    finite = scores[np.isfinite(scores)]
    if finite.size == 0:
        return Calibration(paper, tuple(float(s) for s in scores), k, True)
    return Calibration(rule.threshold(finite), tuple(float(s) for s in scores), k, False)
