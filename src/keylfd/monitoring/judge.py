"""The goal judge: did an execution reach the goal the demonstrations showed, and did it get there their way?

The paper's monitor (:func:`keylfd.monitoring.monitor.monitor`) sums the goal model's
log densities over every observation keyframe of all 43 features.  In the study that
sum is dominated by what the outcome does not change (the arm occluding the object,
the camera) and by how many keyframes there are, and it ranks failed executions
above successful ones.  The judge looks where the outcome is:

1. **Features the demonstrations change** (:class:`keylfd.hmm.features.FeatureSelection`):
   chosen from the demonstrations alone; the judge's own HMM is fitted on them by the
   goal model's BIC selection, with the judge's own ridge (below).
2. **The end state**: the last observation under the terminal states,
   ``log sum_i zeta_i N(q_last; mu_i, Sigma_i)``.
3. **The course**: the forward log-likelihood with terminal probabilities divided by
   the number of observations, so that fewer keyframes are not rewarded.
4. **The change**: ``log sum_i zeta_i N(q_last; mu_i, Sigma_i) - log sum_i pi_i N(q_last; mu_i, Sigma_i)``,
   whether the last observation is likelier under the states the demonstrations ended in than
   under those they started in; it passes above 0, the boundary between the two with equal
   priors, a threshold no calibration moves.  The end part alone is soft where the
   demonstrations' end states spread widely and overlap their start (an empty bowl's colour
   and surface depend on the faces in view; a teacher's last keyframe may come with few beans
   in the bowl): a held-out threshold then sits low enough to accept an execution that changed
   nothing.  An object left as it started is what this part rejects, whatever the spread.
   Measured on the study's benchmark (8 teachers, 48 executions per skill, physics labels), pour's
   accuracy rose from 69.0 % to 91.9 % at seed 0 and from 70.8 % to 86.2 % at seed 1, close_box's
   did not move (README, "The goal judge").

The end and course parts have a threshold calibrated on *held-out* demonstrations (the one held-out
engine, :mod:`keylfd.heldout`, with its :class:`~keylfd.heldout.MarginRule`): an inner
cross-validation refits the judge's HMM without each demonstration and scores its last
keyframe (end) and its whole sequence (course).  The same held-out running scores give
early stop's progress thresholds (:class:`~keylfd.monitoring.monitor.ProgressThreshold`).
The execution is judged successful when every deciding part passes (``JudgeRule.parts``).

The judge's ridge is fixed (``JudgeRule.reg_covar``, 0.3 in standardised units), not chosen by
held-out likelihood as the goal model's is.  A chosen feature changes by at least
``min_effect`` pooled standard deviations between the first and the last keyframe, which in
units of its spread over all keyframes is more than one unit; a ridge of 0.3 (a standard
deviation of about 0.55) still leaves a failure that stays at the start a few standard deviations
away.  Demonstrations repeat their own end state much more exactly than a robot execution
does (the closed lid of a simulated box has the same colour to a fraction of a level every
time; the robot's arm, pose and light differ), and the held-out likelihood, asked on the
demonstrations alone, picks a ridge near 1e-3 that rejects the robot's own successes.  Measured
on the seed-0 study's benchmark (8 teachers, 48 executions per skill, physics labels): median
per-teacher AUC close_box / pour 0.83 / 0.67 with the goal model's ridge and ``min_effect`` 3,
0.90 / 0.88 with a ridge of 0.1, 0.91 / 0.90 with 0.3, 0.91 / 0.83 with 1; with 0.3 and
``min_effect`` 2, 0.96 / 0.93 (end and course parts; with the change part 0.96 / 0.96, and
0.97 / 0.92 at seed 1, where ridges 0.1 and 1 measure within a few points of 0.3).

pi and zeta without a floor: Baum-Welch adds a pseudo-count to pi, T and zeta.  With nine
demonstrations a sequence ending in a state where no demonstration ended then pays only
about 7 nats, which the end-state check cannot afford; the paper's zeta is estimated like
pi with no floor.  The judge re-estimates pi and zeta from the posteriors of the first
and last keyframes of its training sequences without the pseudo-count
(``floor=False``, the default; T keeps its own).
"""

from __future__ import annotations

import copy
import time
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from scipy.special import logsumexp

from keylfd import tally
from keylfd.errors import DataError, FormatError, InvalidChoiceError
from keylfd.heldout import MarginRule, heldout_scores
from keylfd.hmm import GaussianHMM, select_bic
from keylfd.hmm._memo import Memo
from keylfd.hmm.features import ChosenFeatures, FeatureSelection
from keylfd.monitoring.monitor import Part, ProgressThreshold, json_score, running_scores, start_score
from keylfd.ranges import check_float, check_int

#: The parts of a judge's verdict (module docstring).
PARTS: tuple[str, ...] = ("end", "course", "change")
#: The change part's threshold: the end states as likely as the start states (module docstring).
CHANGE_THRESHOLD = 0.0

#: Judges fitted in this process by content key (sequences, settings, seed); answers only inside
#: :func:`keylfd.tally.remembering`, as the selections' memo (:meth:`GoalJudge.fit`).
_MEMO = Memo(64, scoped=True)


def reestimate_chain(model: GaussianHMM, sequences: Sequence[np.ndarray]) -> GaussianHMM:
    """A copy of ``model`` whose pi and zeta are the posteriors of the first / last keyframes, unfloored.

    pi_i = mean_k P(s_1 = i | X_k), zeta_i = mean_k P(s_T = i | X_k) over ``sequences`` (the
    training sequences, shape (T_k, D) each): the M-step of Baum-Welch without its pseudo-count.
    """
    log_pi = np.log(np.asarray(model.startprob_))
    log_t = np.log(np.asarray(model.transmat_))
    with np.errstate(divide="ignore"):
        log_zeta = np.log(np.asarray(model.endprob_))
    first = np.zeros(model.n_states)
    last = np.zeros(model.n_states)
    for x in sequences:
        log_b = model.log_emission(x)
        alpha = model.forward(x)
        beta = np.zeros_like(alpha)  # log beta with the terminal term
        beta[-1] = log_zeta
        for t in range(len(x) - 2, -1, -1):
            beta[t] = logsumexp(log_t + (log_b[t + 1] + beta[t + 1])[None, :], axis=1)
        g0 = log_pi + log_b[0] + beta[0]
        g_last = alpha[-1] + log_zeta
        first += np.exp(g0 - logsumexp(g0))
        last += np.exp(g_last - logsumexp(g_last))
    out = copy.copy(model)
    out.startprob_ = first / first.sum()
    out.endprob_ = last / last.sum()
    return out


def end_score(model: GaussianHMM, observations: np.ndarray) -> float:
    """``log sum_i zeta_i N(q_last; mu_i, Sigma_i)`` of the last row of ``observations`` (p, d)."""
    with np.errstate(divide="ignore"):
        log_zeta = np.log(np.asarray(model.endprob_))
    return float(logsumexp(log_zeta + model.log_emission(observations[-1:])[0]))


def change_score(model: GaussianHMM, observations: np.ndarray) -> float:
    """log of zeta- over pi-weighted densities of the last row of ``observations`` (p, d): > 0 where the
    end states explain it better than the start states."""
    return end_score(model, observations) - start_score(model, observations[-1:])


def course_score(model: GaussianHMM, observations: np.ndarray) -> float:
    """log P(Q; M) with terminal probabilities, divided by the number of observations p."""
    return float(model.score(observations)) / len(observations)


@dataclass(frozen=True)
class JudgeRule:
    """How a judge is learned: the feature selection, the threshold rule, the chain's floor.

    Attributes
    ----------
    selection : FeatureSelection
    margin : MarginRule
        Inner folds and margin of both parts' thresholds and of the progress thresholds.
    floor : bool
        Keep Baum-Welch's pseudo-count floor on pi and zeta (module docstring); default False.
    parts : tuple of str
        The parts that decide (all of :data:`PARTS` by default; each is always computed and reported).
    inner_restarts : int
        Baum-Welch restarts of each held-out refit (at the judge's own number of states).
    reg_covar : float
        The ridge of the judge's HMM, standardised units (> 0; module docstring).
    """

    selection: FeatureSelection = FeatureSelection()
    margin: MarginRule = MarginRule()
    floor: bool = False
    parts: tuple[str, ...] = PARTS
    inner_restarts: int = 3
    reg_covar: float = 0.3

    def __post_init__(self) -> None:
        check_int(self.inner_restarts, "inner_restarts", 1)
        check_float(self.reg_covar, "reg_covar", 0.0, low_open=True)
        object.__setattr__(self, "parts", tuple(self.parts))
        if not self.parts or any(p not in PARTS for p in self.parts):
            raise InvalidChoiceError("judge part", next((p for p in self.parts if p not in PARTS), ""), PARTS)

    def as_dict(self) -> dict[str, object]:
        return {"selection": self.selection.as_dict(), "margin": self.margin.as_dict(), "floor": self.floor,
                "parts": list(self.parts), "inner_restarts": int(self.inner_restarts),
                "reg_covar": float(self.reg_covar)}

    @classmethod
    def from_dict(cls, d: object) -> JudgeRule:
        if not isinstance(d, Mapping):
            raise DataError(f"judge rule: expected an object, got {type(d).__name__}")
        margin = {k: v for k, v in dict(d.get("margin", {})).items() if k not in ("name", "formula")}
        return cls(FeatureSelection.from_dict(d.get("selection", {})), MarginRule(**margin),
                   bool(d.get("floor", False)), tuple(d.get("parts", PARTS)), int(d.get("inner_restarts", 3)),
                   float(d.get("reg_covar", 0.3)))


@dataclass(frozen=True, eq=False)
class GoalJudge:
    """A fitted judge (module docstring); :meth:`fit` learns one from goal keyframe sequences.

    Attributes
    ----------
    features : ChosenFeatures
        What the judge watches, indices into the goal model's D features.
    model : GaussianHMM
        The judge's HMM over those features (pi and zeta re-estimated unless ``rule.floor``).
    end, course : float
        The calibrated thresholds of the end-state score and of the per-keyframe course score
        (the change part's is :data:`CHANGE_THRESHOLD`).
    progress : ProgressThreshold or None
        Thresholds on the running course score by keyframe (early stop); None with too few
        held-out scores.
    rule : JudgeRule
    evidence : dict
        The held-out scores the thresholds came from and how many folds (for reports).
    """

    features: ChosenFeatures
    model: GaussianHMM
    end: float
    course: float
    progress: ProgressThreshold | None = None
    rule: JudgeRule = JudgeRule()
    evidence: dict[str, Any] = field(default_factory=dict)

    @classmethod
    def fit(cls, sequences: Sequence[np.ndarray], restarts: int = 10, random_state: int = 0,
            covariance: str = "full", rule: JudgeRule = JudgeRule(),
            **hmm_kwargs: Any) -> GoalJudge:
        """Choose the features, fit the judge's HMM, calibrate both parts on held-out demonstrations.

        Parameters
        ----------
        sequences : list of array, shape (T_k, D)
            The goal keyframes of the demonstrations (at least 3: one held out, two to fit on).
        restarts, covariance, **hmm_kwargs
            The BIC selection's settings (:func:`keylfd.hmm.select_bic`); the ridge is
            ``rule.reg_covar``.
        random_state : int
            Seeds the selection (child 0) and the inner folds (child 1).
        rule : JudgeRule

        A fit is a deterministic function of its arguments, so inside :func:`keylfd.tally.remembering`
        (the study's tasks) a judge this process already fitted on the same sequences, settings and
        seed is handed back (a copy) instead of being fitted again: an experiment that relearns a
        trial's skill does not repeat its judge's held-out refits.
        """
        seqs = [np.asarray(s, dtype=np.float64) for s in sequences]
        key = tally.content_key(seqs, random_state, {"restarts": restarts, "covariance": covariance,
                                                     "rule": rule.as_dict(),
                                                     **hmm_kwargs})
        known = _MEMO.get(key)
        if known is not None:
            tally.record("goal_judge_reused", key)
            return copy.deepcopy(known)  # the caller owns its judge (its model and evidence are mutable)
        t0 = time.perf_counter()
        try:
            judge = cls._fit(seqs, restarts, random_state, covariance, rule, hmm_kwargs)
        finally:
            tally.record("goal_judge", key, seconds=time.perf_counter() - t0)
        _MEMO.put(key, copy.deepcopy(judge))
        return judge

    @classmethod
    def _fit(cls, seqs: list[np.ndarray], restarts: int, random_state: int, covariance: str,
             rule: JudgeRule, hmm_kwargs: dict[str, Any]) -> GoalJudge:
        """:meth:`fit` on float sequences, without the memo."""
        if len(seqs) < 3:
            raise DataError("goal judge: needs at least 3 goal demonstrations (one to hold out), "
                            f"got {len(seqs)}")
        check_int(restarts, "restarts", 1)
        reg_covar = rule.reg_covar
        chosen = rule.selection.select(seqs)
        sub = [chosen.take(s) for s in seqs]
        fit_seed, fold_seed = (int(s) for s in np.random.SeedSequence(int(random_state)).generate_state(2))

        def chain(model: GaussianHMM, train: list[np.ndarray]) -> GaussianHMM:
            return model if rule.floor else reestimate_chain(model, train)

        selected = select_bic(sub, restarts=restarts, covariance=covariance, random_state=fit_seed,
                              reg_covar=reg_covar, **hmm_kwargs).model
        model = chain(selected, sub)

        def fit(train: list[np.ndarray], seed: int) -> GaussianHMM:
            # The held-out judges have the judge's own structure (its N), refitted without the fold.
            best = None
            for child in np.random.SeedSequence(seed).spawn(rule.inner_restarts):
                m = GaussianHMM(selected.n_states, covariance=covariance, reg_covar=reg_covar,
                                random_state=int(child.generate_state(1)[0]), **hmm_kwargs)
                try:
                    with np.errstate(over="raise", invalid="raise", divide="raise", under="ignore"):
                        m.fit(train)
                except (ArithmeticError, np.linalg.LinAlgError, DataError):
                    continue
                if best is None or m.log_likelihood_ > best.log_likelihood_:
                    best = m
            if best is None:
                raise DataError(f"goal judge: every inner fit with {selected.n_states} states failed")
            return chain(best, train)

        def score(model: GaussianHMM, x: np.ndarray) -> tuple[float, float, np.ndarray, float]:
            return (end_score(model, x), course_score(model, x), running_scores(model, x),
                    change_score(model, x))

        held, n_folds = heldout_scores(sub, score, fit, rule.margin.max_folds, fold_seed)
        # A fold whose fits all failed leaves its demonstrations unexplained: they do not set the threshold.
        scored = [h for h in held if h is not None]
        ends = np.array([h[0] for h in scored])
        courses = np.array([h[1] for h in scored])
        changes = np.array([h[3] for h in scored])  # reported only: the change part's threshold is fixed
        if not np.isfinite(ends).any() or not np.isfinite(courses).any():
            raise DataError("goal judge: no held-out demonstration got a finite score")
        end = rule.margin.threshold(ends[np.isfinite(ends)])
        course = rule.margin.threshold(courses[np.isfinite(courses)])
        try:
            progress = ProgressThreshold.from_running([h[2] for h in scored],
                                                      rel_margin=rule.margin.rel_margin,
                                                      abs_margin=rule.margin.abs_margin)
        except DataError:
            progress = None
        evidence = {"end_scores": [json_score(v) for v in ends],
                    "course_scores": [json_score(v) for v in courses],
                    "change_scores": [json_score(v) for v in changes],
                    "n_folds": int(n_folds), "n_unscored": len(held) - len(scored)}
        return cls(chosen, model, float(end), float(course), progress, rule, evidence)

    def parts(self, observations: np.ndarray) -> dict[str, Part]:
        """Every part of the verdict on observation keyframes, shape (p, D) of the goal model's D features."""
        x = self.features.take(np.atleast_2d(observations))
        return {"end": Part(end_score(self.model, x), self.end),
                "course": Part(course_score(self.model, x), self.course),
                "change": Part(change_score(self.model, x), CHANGE_THRESHOLD)}

    def accepts(self, parts: Mapping[str, Part]) -> bool:
        """Whether every deciding part (``rule.parts``) passed."""
        return all(parts[p].passed for p in self.rule.parts)

    def running(self, observations: np.ndarray) -> np.ndarray:
        """Running course log-likelihood after each keyframe (no terminal term), shape (p,)."""
        return running_scores(self.model, self.features.take(np.atleast_2d(observations)))

    def as_dict(self) -> dict[str, object]:
        """The JSON part of a saved judge (its HMM's arrays are saved beside it)."""
        return {"features": self.features.as_dict(), "end": self.end, "course": self.course,
                "progress": None if self.progress is None else self.progress.as_dict(),
                "rule": self.rule.as_dict(), "evidence": self.evidence,
                "hyperparams": self.model.get_hyperparams()}

    def arrays(self) -> dict[str, np.ndarray]:
        return {k: np.asarray(v) for k, v in self.model.get_params_arrays().items()}

    @classmethod
    def from_saved(cls, d: object, arrays: Mapping[str, np.ndarray], where: str = "judge") -> GoalJudge:
        """Inverse of :meth:`as_dict` / :meth:`arrays`; a FormatError naming ``where`` if damaged."""
        try:
            if not isinstance(d, Mapping):
                raise TypeError(f"expected an object, got {type(d).__name__}")
            model = GaussianHMM.from_arrays(dict(d["hyperparams"]), dict(arrays))
            progress = d.get("progress")
            judge = cls(ChosenFeatures.from_dict(d["features"], f"{where}: features"), model,
                        float(d["end"]), float(d["course"]),
                        None if progress is None
                        else ProgressThreshold.from_dict(progress, f"{where}: progress"),
                        JudgeRule.from_dict(d.get("rule", {})), dict(d.get("evidence", {})))
        except (KeyError, TypeError, ValueError, DataError) as err:
            raise FormatError(f"{where}: {err}") from None
        n_chosen = len(judge.features.indices)
        if model.n_features_ != n_chosen or not np.isfinite([judge.end, judge.course]).all():
            raise FormatError(f"{where}: its model has {model.n_features_} features for "
                              f"{n_chosen} chosen ones, or a threshold is not finite")
        return judge
