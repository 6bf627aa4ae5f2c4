"""Self-improvement with the goal model as the objective (issue #7 part 3).

The robot practises a skill on its own: it samples executions from its action
model, executes them in the simulated world, and keeps those its goal model
judges successful; the action model is refit on the teacher's demonstrations
plus the kept executions, and the next round samples from the refit model.
The physics predicate never enters the loop: executions run with
``run_trial(..., judge=False)``, which does not read it.  It is read only
afterwards, to score fresh evaluation trials and to audit what the judge kept.

Exploration (:class:`SampledPlanner`)
    The state path is the skill's planner's (:mod:`keylfd.execution.planning`, the default;
    ``planner="alg1"`` draws among Alg. 1's candidate paths with probability
    proportional to exp(log pi + sum log T + log zeta)).  Keyframes are drawn from
    the states' emission Gaussians along it (deviations scaled by ``scale``) around the planner's
    keyframes (:func:`keylfd.execution.planning.sampled_keyframes`), projected onto SE(3) and
    splined at the study's trial speeds; the planner records the object-frame keyframes the arm
    was commanded to pass through.

Judge
    An execution is eligible when it ran (reachable, not stopped), the object
    was perceived at one keyframe at least, and the skill's goal judge
    (:mod:`keylfd.monitoring.judge`: the end state and the course in the features
    the demonstrations change, both against thresholds calibrated on held-out
    demonstrations) accepts it -- ``threshold="judge"``, the default.  The judge's
    verdict on every practice execution is recorded (``Practice.judged``), so that
    precision *and* recall can be audited afterwards.  Of a round's eligible
    executions at most ``keep_best`` are kept, those with the largest judge margin
    (the smallest score-minus-threshold of its parts): one kept failure costs more
    than one missed success.  The paper's monitor stays selectable: a log tau on the
    43-D goal log-likelihood, ``"calibrated"`` (the inner-CV rule of
    :func:`keylfd.study.crossval.thresholds.calibrate_threshold`), ``"paper"`` (-500),
    ``"strict"`` (the larger of the two), ``"median"`` (the median of that rule's
    held-out demonstration scores) or a number; ranked by log-likelihood then.  The
    goal model and the judge stay fixed: they must not learn from their own judgements.

Refit
    :func:`keylfd.hmm.select_bic` (same restarts as the skill) on the teacher's
    kinesthetic action sequences plus every execution kept so far, each kept
    one repeated ``weight`` times (an integer weight in the likelihood: an
    execution the robot itself got right counts more than a teacher's
    demonstration, which the robot's arm may not reproduce), with quaternions on one hemisphere
    (:func:`keylfd.skill.prepare_actions`).  The new skill is the old one with
    the new action model (``dataclasses.replace``), same goal model and thresholds.
    A round that keeps nothing leaves the model as it was.

Seeds (all :func:`~keylfd.study.trials.trial.derived_seed` of the study seed,
teacher index and skill code): improvement execution j (over all rounds) at
pose ``trial_pose(j)`` with scene seed ``500 + j`` and planner seed ``600 + j``;
refit of round r ``700 + r``; threshold calibration ``800``; evaluation trial k
at ``trial_pose(k)`` with the Table-3 seed ``100 + k`` (so "before" are the
Table-3 trials, paired scene by scene) and optional fresh trials ``900 + k``.

Audit (:mod:`keylfd.study.beyond.improve_trials`): each practice execution keeps its World as the
execution left it (``run_trial(..., keep_world=True)``, nothing read from it during practice); after
the last round the predicate is read once on each practice execution that ran -- the state it would
have been read on at the end of the execution, where a replay of the same scene and trajectory
would reach it again (tests check both) -- and the judge's precision and recall on the practice
executions and the precision of what was kept come from it.  "Executions spent" counts the
improvement executions only.
"""

from __future__ import annotations

import dataclasses
import time
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np

from keylfd.execution import action
from keylfd.execution import planning as planners
from keylfd.execution import poses
from keylfd.data.demonstration import Demonstration, DemoSet
from keylfd.errors import DataError, InvalidChoiceError, KeylfdError
from keylfd.ranges import check_int
from keylfd.hmm import select_bic
from keylfd.monitoring.monitor import GOAL_THRESHOLD
from keylfd.skill import Skill, prepare_actions
from keylfd.study.crossval.thresholds import calibrate_threshold
from keylfd.study.trials.trial import ANGULAR_SPEED, V_AVG, TrialOutcome, run_trial, trial_pose
from keylfd.study.seeds import SKILL_CODES, derived_seed
from keylfd.execution.trajectory import Trajectory, spline

#: What keeps a practice execution: the goal judge, or a log tau rule of the paper's monitor (or a number).
THRESHOLD_RULES = ("judge", "calibrated", "paper", "strict", "median")
#: Seed offsets (see the module docstring).
EXEC_SEED, PLAN_SEED, REFIT_SEED, CALIBRATION_SEED, TRIAL_SEED, FRESH_SEED = 500, 600, 700, 800, 100, 900


class SampledPlanner:
    """``plan(model, object_pose) -> Trajectory`` drawing a path and keyframes from the action model.

    Parameters
    ----------
    random_state : int or numpy Generator
    scale : float
        Factor on the emission deviations (1 = the states' Gaussians, 0 = their means).
    planner : str
        Whose state path to follow (:data:`keylfd.execution.planning.PLANNERS`).

    Attributes
    ----------
    keyframes_ : array, shape (K, 7) or None
        The last plan's keyframes in the object frame (x, y, z, qw, qx, qy, qz).
    states_ : tuple of int
        The last plan's state path.
    """

    def __init__(self, random_state: int | np.random.Generator, scale: float = 1.0,
                 planner: str = planners.DEFAULT_PLANNER):
        if not (np.isfinite(scale) and scale >= 0):
            raise DataError(f"scale: expected a finite number >= 0, got {scale!r}")
        self.planner = planners.check_planner(planner)
        self.rng = np.random.default_rng(random_state)
        self.scale = float(scale)
        self.keyframes_: np.ndarray | None = None
        self.states_: tuple[int, ...] = ()

    def __call__(self, model: Skill, object_pose: np.ndarray) -> Trajectory:
        am = model.action_model
        path = model.state_path(planner=self.planner)  # raises when no path connects
        if self.planner == "alg1":
            paths = action.state_paths(am)
            prob = np.exp(np.array([p.log_prob for p in paths]) - path.log_prob)
            path = paths[int(self.rng.choice(len(paths), p=prob / prob.sum()))]
        keyframes = planners.sampled_keyframes(am, model.info, path, self.planner, self.rng, self.scale)
        self.keyframes_, self.states_ = keyframes, tuple(int(s) for s in path.states)
        placed = poses.object_to_robot(poses.check_pose(object_pose, "object_pose"), keyframes)
        placed[:, 3:] = poses.align_quaternion_signs(placed[:, 3:])
        return spline(placed, v_avg=V_AVG, dt=0.01, angular_speed=ANGULAR_SPEED, frame="robot")


@dataclass(frozen=True)
class Practice:
    """One improvement execution: what was executed, what the judge saw, and whether it was kept."""

    round: int
    index: int
    pose: int
    seed: int
    log_likelihood: float
    kept: bool
    why: str
    outcome: TrialOutcome = field(repr=False)
    #: The goal judge's verdict and margin on the execution (None: nothing to judge / no judge).
    judged: bool | None = None
    margin: float | None = None
    keyframes: np.ndarray | None = field(default=None, repr=False)
    goals: np.ndarray | None = field(default=None, repr=False)

    def demonstration(self, teacher: str | None, skill: str) -> Demonstration:
        """The execution as a kinesthetic demonstration.

        Action = the commanded object-frame keyframes, goal = what the camera saw there (an
        unobservable keyframe repeats its nearest observation, counted in ``meta["n_unobserved"]``;
        the goal model never learns from these).
        """
        if self.keyframes is None or self.goals is None or len(self.goals) != len(self.keyframes):
            raise DataError(f"practice execution {self.index}: no observation for each of its keyframes")
        missing = int(self.outcome.quantities.get("n_unobserved", 0))
        return Demonstration.from_arrays(self.goals, self.keyframes, teacher=teacher, skill=skill,
                                         object_pose=self.outcome.object_pose,
                                         meta={"source": "self-improvement", "round": self.round,
                                               "execution": self.index, "seed": self.seed,
                                               "n_unobserved": missing})


@dataclass
class ImprovementResult:
    """The improved skill and the record of how it got there."""

    skill: Skill
    threshold: float | None
    practice: list[Practice] = field(default_factory=list)
    #: The skill after each round (``rounds`` entries; a round that kept nothing repeats the last).
    by_round: list[Skill] = field(default_factory=list)
    kept: list[Demonstration] = field(default_factory=list)
    n_states: list[int] = field(default_factory=list)
    seconds: float = 0.0

    @property
    def spent(self) -> int:
        return len(self.practice)


def judge_threshold(rule: str | float, demos: DemoSet, restarts: int, seed: int) -> float | None:
    """log tau of a paper's-monitor rule from the training demonstrations only; None for "judge"."""
    if not isinstance(rule, str):
        value = float(rule)
        if not np.isfinite(value):
            raise DataError(f"threshold: expected a finite log tau, got {rule!r}")
        return value
    if rule not in THRESHOLD_RULES:
        raise InvalidChoiceError("threshold rule", rule, THRESHOLD_RULES)
    if rule == "judge":
        return None
    if rule == "paper":
        return GOAL_THRESHOLD
    cal = calibrate_threshold(demos.goal_sequences(include_goal_only=True), "goal", restarts, seed)
    if rule == "median":
        finite = [s for s in cal.scores if np.isfinite(s)]
        return float(np.median(finite)) if finite else GOAL_THRESHOLD
    return cal.threshold if rule == "calibrated" else max(cal.threshold, GOAL_THRESHOLD)


def _eligible(t: TrialOutcome, keyframes: np.ndarray | None, threshold: float | None) -> tuple[bool, str]:
    if keyframes is None or not t.quantities.get("executed"):
        return False, "not executed"
    if t.stopped_at is not None:
        return False, "stopped"
    if not np.isfinite(t.log_likelihood):
        return False, "nothing observed"
    if threshold is None:
        if t.judge is None:
            raise DataError("practice: the skill has no goal judge; use a log tau rule")
        if not t.judge["success"]:
            return False, "judge rejected (" + ", ".join(t.judge["failed_parts"]) + ")"
        return True, "kept"
    if not t.log_likelihood >= threshold:
        return False, "below log tau"
    return True, "kept"


def _rank(p: Practice, threshold: float | None) -> float:
    """What orders a round's eligible executions: the judge's margin, or the 43-D log-likelihood."""
    if threshold is None:
        return -np.inf if p.margin is None else float(p.margin)
    return float(p.log_likelihood)


class _Observed:
    """``watch`` that records every keyframe's goal vector (None when unobservable) and never stops."""

    def __init__(self) -> None:
        self.seen: list[np.ndarray | None] = []

    def __call__(self, k: int, features: np.ndarray | None) -> bool:
        self.seen.append(None if features is None else np.array(features, dtype=np.float64))
        return False

    def goals(self) -> np.ndarray | None:
        """Per keyframe, shape (K, D); an unobservable keyframe repeats the previous (or next) observation."""
        idx = [i for i, f in enumerate(self.seen) if f is not None]
        if not idx:
            return None
        return np.stack([self.seen[min(idx, key=lambda i: (abs(i - k), i > k))]
                         for k in range(len(self.seen))])


def refit(skill: Skill, demos: DemoSet, kept: Sequence[Demonstration], restarts: int, seed: int,
          weight: int = 1) -> Skill:
    """``skill`` with its action model refit on the demonstrations plus ``kept`` (each ``weight`` times)."""
    check_int(weight, "weight", 1)
    seqs = demos.action_sequences() + [d.actions() for d in kept for _ in range(int(weight))]
    prepared = prepare_actions([np.array(s) for s in seqs])
    model, table = select_bic(prepared, restarts=restarts, covariance=skill.info.get("covariance", "full"),
                              random_state=seed)
    info = {**skill.info, "n_action_demonstrations": len(demos.action_sequences()),
            "n_self_demonstrations": len(kept),
            # what the planners read
            "self_weight": int(weight), **planners.action_structure(model, prepared)}
    return dataclasses.replace(skill, action_model=model, action_bic=tuple(table), info=info)


def improve_skill(model: Skill, skill: str, demos: DemoSet, teacher_index: int, seed: int, rounds: int = 3,
                  per_round: int = 6, threshold: str | float = "judge", restarts: int = 10,
                  scale: float = 1.0, weight: int = 2, keep_best: int = 2) -> ImprovementResult:
    """Improve ``model``'s action model by practice judged by its own goal judge (never the predicate).

    Parameters
    ----------
    model : Skill
        The skill learned from ``demos``.
    skill : str
        The scene to practise in.
    demos : DemoSet
        The teacher's demonstrations of ``skill`` (the kinesthetic ones are kept in every refit).
    teacher_index, seed : int
        Seed the practice scenes and plans (module docstring).
    rounds, per_round : int
        Practice rounds and executions per round.
    threshold : {"judge", "calibrated", "paper", "strict", "median"} or float
        What keeps an execution: the goal judge (default) or a log tau rule (module docstring).
    restarts : int
        Baum-Welch restarts per N in the refits (and the calibration).
    scale : float
        Exploration: factor on the emission deviations.
    weight : int
        Repetitions of each kept execution in the refit.
    keep_best : int
        Of a round's eligible executions keep at most this many: those with the largest judge
        margin (or goal log-likelihood under a log tau rule).
    """
    for name, value in (("rounds", rounds), ("per_round", per_round)):
        check_int(value, name, 1)
    check_int(keep_best, "keep_best", 1)
    t0 = time.perf_counter()
    code = SKILL_CODES[skill]
    tau = judge_threshold(threshold, demos, restarts,
                          derived_seed(seed, teacher_index, code, CALIBRATION_SEED))
    teacher = demos.teachers[0] if demos.teachers else None
    result = ImprovementResult(model, tau, n_states=[model.action_model.n_states])
    current = model
    for r in range(rounds):
        batch = [_practise(current, skill, r, r * per_round + i, teacher_index, seed, scale, tau)
                 for i in range(per_round)]
        passed = sorted((p for p in batch if p.kept), key=lambda p: -_rank(p, tau))
        ranked_out = {p.index for p in passed[int(keep_best):]}
        batch = [dataclasses.replace(p, kept=False, why="not among the round's best") if p.index in ranked_out
                 else p for p in batch]
        result.practice.extend(batch)
        new = [p.demonstration(teacher, skill) for p in batch if p.kept]
        result.kept.extend(new)
        if new:
            current = refit(current, demos, result.kept, restarts,
                            derived_seed(seed, teacher_index, code, REFIT_SEED + r), weight)
        result.n_states.append(current.action_model.n_states)
        result.by_round.append(current)
    result.skill = current
    result.seconds = time.perf_counter() - t0
    return result


def _practise(model: Skill, skill: str, r: int, j: int, teacher_index: int, seed: int, scale: float,
              tau: float | None) -> Practice:
    """Improvement execution j (round r), without the predicate."""
    code = SKILL_CODES[skill]
    pose, s = trial_pose(j), derived_seed(seed, teacher_index, code, EXEC_SEED + j)
    planner = SampledPlanner(derived_seed(seed, teacher_index, code, PLAN_SEED + j), scale)
    seen = _Observed()
    try:
        t = run_trial(model, skill, pose, s, plan=planner, watch=seen, judge=False, keep_world=True)
    except KeylfdError as err:  # an unplannable sample is a failed practice, not a crash
        t = TrialOutcome(None, -np.inf, (), {"executed": 0.0}, np.zeros((0, 0)))
        return Practice(r, j, pose, s, -np.inf, False, f"error: {err}", t)
    ok, why = _eligible(t, planner.keyframes_, tau)
    judged = None if t.judge is None else bool(t.judge["success"])  # nothing observed: judged failed
    margin = None if t.judge is None or t.judge.get("margin") is None else float(t.judge["margin"])
    return Practice(r, j, pose, s, t.log_likelihood, ok, why, t, judged=judged, margin=margin,
                    keyframes=planner.keyframes_, goals=seen.goals())
