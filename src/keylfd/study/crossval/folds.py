"""Cross-validation folds: what one fold trains and tests on, its seed, and running many folds in parallel.

A :class:`FoldTask` is self-contained (training and test arrays, its seed), so
folds run in any order, in any process, with the same result: the seed of a
fold is derived from ``(seed, analysis, skill, teacher, variant, fold)`` through
:class:`numpy.random.SeedSequence`, never from the order of execution.
"""

from __future__ import annotations

import functools
import hashlib
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np

from keylfd.config import LearnConfig
from keylfd.errors import DataError, InvalidChoiceError
from keylfd.study.crossval import thresholds
from keylfd.study.parallel import Backend, map_tasks
from keylfd.study.crossval.thresholds import JUDGE, PAPER_THRESHOLDS, Calibration, CalibrationRule, json_float

#: Variant -> (model kind, include goal-only demonstrations).
VARIANTS: dict[str, tuple[str, bool]] = {"all": ("goal", True), "reduced": ("goal", False),
                                         "action": ("action", False)}


@dataclass(frozen=True)
class TestScore:
    """One held-out demonstration: its index in the analysed DemoSet, teacher, kind and log-likelihood."""

    index: int
    teacher: str
    kind: str
    log_likelihood: float
    #: The fold's goal judge accepted it (None for action folds, which have no judge).
    judged: bool | None = None

    def recognised(self, threshold: float | str) -> bool:
        """Recognised by log tau ``threshold``, or by the fold's goal judge when it is ``JUDGE``."""
        if threshold == JUDGE:
            return bool(self.judged)
        return bool(self.log_likelihood >= float(threshold))


@dataclass(frozen=True, eq=False)
class FoldTask:
    """One fold: fit on ``train``, score ``test``; ``teacher`` is the teacher the fold is about."""

    analysis: str
    skill: str
    variant: str
    teacher: str
    fold: int
    train: tuple[np.ndarray, ...]
    test: tuple[np.ndarray, ...]
    test_ids: tuple[tuple[int, str, str], ...]
    seed: int

    @property
    def kind(self) -> str:
        return VARIANTS[self.variant][0]


@dataclass(frozen=True)
class FoldResult:
    """Outcome of one fold: test scores and both thresholds (computed from ``train`` only)."""

    analysis: str
    skill: str
    variant: str
    teacher: str
    fold: int
    n_train: int
    n_states: int
    tests: tuple[TestScore, ...]
    thresholds: dict[str, float | str]
    calibration: Calibration | None
    ridge: float = 1e-3
    #: The fold's goal judge: its features and thresholds (None for action folds).
    judge: dict | None = None

    def as_dict(self) -> dict[str, object]:
        return {"teacher": self.teacher, "fold": self.fold, "n_train": self.n_train,
                "n_states": self.n_states,
                "ridge": self.ridge,
                "thresholds": dict(self.thresholds),
                "calibration": None if self.calibration is None else self.calibration.as_dict(),
                **({} if self.judge is None else {"judge": self.judge}),
                "tests": [{"index": t.index, "teacher": t.teacher, "kind": t.kind,
                           "log_likelihood": json_float(t.log_likelihood),
                           "recognised": {r: t.recognised(v) for r, v in self.thresholds.items()}}
                          for t in self.tests]}


@dataclass(frozen=True)
class CVConfig:
    """Learning settings shared by every fold."""

    restarts: int = 10
    covariance: str = "full"
    rule: CalibrationRule = field(default_factory=CalibrationRule)
    #: The goal models' ridge: "auto" (chosen from each fold's training set, :mod:`keylfd.ridge`) or a number.
    goal_ridge: float | str = "auto"

    def as_dict(self) -> dict[str, object]:
        return {"restarts": self.restarts, "covariance": self.covariance, "calibration": self.rule.as_dict(),
                "goal_ridge": self.goal_ridge}


def _stable_int(text: str) -> int:
    return int.from_bytes(hashlib.sha256(text.encode()).digest()[:4], "little")


def fold_seed(seed: int, analysis: str, skill: str, teacher: str, variant: str, fold: int) -> int:
    """The seed of one fold: a function of its identity only (not of execution order)."""
    key = (_stable_int(analysis), _stable_int(skill), _stable_int(teacher), _stable_int(variant), int(fold))
    return int(np.random.SeedSequence(int(seed), spawn_key=key).generate_state(1)[0])


def sequences(demos: Sequence, variant: str) -> list[tuple[int, object]]:
    """(index, demonstration) pairs a variant uses: all, kinesthetic only, kinesthetic (actions)."""
    if variant not in VARIANTS:
        raise InvalidChoiceError("variant", variant, tuple(VARIANTS))
    include_goal_only = VARIANTS[variant][1]
    return [(i, d) for i, d in demos if include_goal_only or d.kind == "kinesthetic"]


def data_of(demo, variant: str) -> np.ndarray:
    return demo.actions() if VARIANTS[variant][0] == "action" else demo.goals()


def make_task(analysis: str, skill: str, variant: str, teacher: str, fold: int,
              train: Sequence[tuple[int, object]], test: Sequence[tuple[int, object]], seed: int) -> FoldTask:
    return FoldTask(analysis, skill, variant, teacher, fold,
                    tuple(data_of(d, variant) for _, d in train), tuple(data_of(d, variant) for _, d in test),
                    tuple((int(i), str(d.teacher), str(d.kind)) for i, d in test),
                    fold_seed(seed, analysis, skill, teacher, variant, fold))


def run_fold(task: FoldTask, config: CVConfig) -> FoldResult:
    """Fit the fold's model, score its test demonstrations; decide them by tau_c from its training set.

    tau_c of a goal fold is the goal judge learned from the fold's training sequences (as
    :meth:`keylfd.skill.Skill.learn` learns it, with the fold model's ridge); that of an action
    fold, and of the per-teacher calibration (``analysis == "teacher"``), the calibrated
    whole-sequence threshold (:func:`keylfd.study.crossval.thresholds.calibrate_threshold`).
    """
    model_seed, cal_seed, judge_seed = (int(s) for s in np.random.SeedSequence(task.seed).generate_state(3))
    where = f"{task.analysis} {task.skill!r} teacher {task.teacher!r} {task.variant} fold {task.fold}"
    try:
        # a goal model takes the configured ridge unless it is chosen from the data ("auto")
        default = task.kind == "action" or config.goal_ridge == "auto"
        ridge = {} if default else {"reg_covar": config.goal_ridge}
        model = thresholds.fit_model(task.train, task.kind, config.restarts, model_seed, config.covariance,
                                     **ridge)
        judge = None
        if task.kind == "goal" and task.analysis != "teacher":
            judge = LearnConfig(restarts=config.restarts, covariance=config.covariance).fit_judge(
                list(task.train), judge_seed)
        tests = tuple(TestScore(i, t, k, thresholds.score(model, x, task.kind),
                                None if judge is None else judge.accepts(judge.parts(x)))
                      for (i, t, k), x in zip(task.test_ids, task.test))
        cal = None
        if judge is None:
            # Only the training sequences are handed to the calibration (tests check this); its inner
            # goal models have the fold model's ridge (chosen from the same training sequences).
            inner = {} if task.kind == "action" else {"reg_covar": float(model.reg_covar)}
            cal = thresholds.calibrate_threshold(list(task.train), task.kind, config.restarts, cal_seed,
                                                 config.rule, config.covariance, **inner)
    except DataError as err:
        raise DataError(f"{where}: {err}") from None
    tau_c: float | str = JUDGE if judge is not None else float(cal.threshold)  # type: ignore[union-attr]
    summary = None if judge is None else {"features": list(judge.features.indices), "end": judge.end,
                                          "course": judge.course}
    return FoldResult(task.analysis, task.skill, task.variant, task.teacher, task.fold, len(task.train),
                      int(model.n_states), tests, {"paper": PAPER_THRESHOLDS[task.kind], "calibrated": tau_c},
                      cal, float(model.reg_covar), summary)


def run_folds(tasks: Sequence[FoldTask], config: CVConfig, n_jobs: int | None = None,
              progress: bool = False, description: str = "cross-validation",
              backend: Backend | None = None) -> list[FoldResult]:
    """Run every fold over ``n_jobs`` workers of ``backend`` (default: processes); results in task order."""
    return map_tasks(functools.partial(run_fold, config=config), tasks, jobs=n_jobs, label=description,
                     progress=progress, backend=backend)
