"""The cross-validation analyses of the paper's Sec. 6.1, over a DemoSet of several teachers and skills.

A held-out demonstration is *recognised* when its log-likelihood under the
fold's model (forward algorithm with terminal probabilities) is >= log tau.
Every analysis reports two thresholds side by side, ``"paper"`` (fixed -500 /
-1000) and ``"calibrated"`` (from the fold's training set only, see
:mod:`keylfd.study.crossval.thresholds`).  Variants:

``"all"``      goal model on every demonstration (goal-only and kinesthetic);
``"reduced"``  goal model on the kinesthetic demonstrations only, for training
               *and* test (the paper "removed the goal-only demonstrations");
``"action"``   action model on the kinesthetic demonstrations' action keyframes.

Analyses (``analysis`` names used in results):

``"aggregate"`` (6.1.1) leave one teacher out: train on the other teachers, test on t
                (variants all, reduced, action);
``"table2a"``   (6.1.2) 1-vs-rest: train on teacher t, test on every other teacher's
                demonstrations (all, reduced); accuracy pooled over those;
``"table2b"``   (6.1.3) within-teacher leave-one-out (all, reduced).

Each returns ``{skill: summary}`` with, per variant, ``per_teacher[t]`` =
``{"paper": acc, "calibrated": acc, "n_test": int, ...}`` (accuracies in [0, 1]),
``average`` = the mean of the per-teacher accuracies (the paper's "Avg."),
``folds`` (every test score and threshold) and ``skipped``.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable, Iterable, Sequence

import numpy as np

from keylfd.data.demonstration import DemoSet
from keylfd.errors import DataError, InvalidChoiceError
from keylfd.study.crossval.folds import CVConfig, FoldResult, FoldTask, make_task, run_folds, sequences
from keylfd.study.parallel import Backend
from keylfd.study.crossval.thresholds import RULES, Calibration, CalibrationRule

ANALYSES: tuple[str, ...] = ("aggregate", "table2a", "table2b")
ANALYSIS_VARIANTS: dict[str, tuple[str, ...]] = {"aggregate": ("all", "reduced", "action"),
                                                 "table2a": ("all", "reduced"), "table2b": ("all", "reduced")}
Items = list[tuple[int, object]]


def _by_skill(demoset: DemoSet, skills: Iterable[str] | None) -> dict[str, dict[str, Items]]:
    """skill -> teacher -> [(index in demoset, demonstration)], teachers sorted."""
    if not isinstance(demoset, DemoSet):
        raise DataError(f"expected a DemoSet, got {type(demoset).__name__}")
    for i, d in enumerate(demoset):
        if d.teacher is None or d.skill is None:
            raise DataError(f"demonstration {i}: the study needs a teacher and a skill name on every "
                            "demonstration")
    wanted = demoset.skills if skills is None else list(skills)
    out: dict[str, dict[str, Items]] = {}
    for skill in wanted:
        if skill not in demoset.skills:
            raise InvalidChoiceError("skill", skill, demoset.skills)
        per: dict[str, Items] = {}
        for i, d in enumerate(demoset):
            if d.skill == skill:
                per.setdefault(d.teacher, []).append((i, d))
        out[skill] = dict(sorted(per.items()))
    return out


def _tasks_between(analysis: str, skill: str, teachers: dict[str, Items], seed: int, skipped: list,
                   own_trains: bool) -> list[FoldTask]:
    """One fold per teacher and variant: the teacher's own demonstrations against everyone else's.

    ``own_trains`` False is the aggregate analysis (train on the others, test the teacher),
    True the 1-vs-rest one (train on the teacher, test the others).
    """
    tasks = []
    for variant in ANALYSIS_VARIANTS[analysis]:
        for t, own in teachers.items():
            mine = sequences(own, variant)
            others = sequences([x for u, items in teachers.items() if u != t for x in items], variant)
            train, test = (mine, others) if own_trains else (others, mine)
            if len(train) < 2 or not test:
                skipped.append({"analysis": analysis, "skill": skill, "variant": variant, "teacher": t,
                                "reason": f"{len(train)} training and {len(test)} test demonstrations"})
                continue
            tasks.append(make_task(analysis, skill, variant, t, 0, train, test, seed))
    return tasks


def _tasks_aggregate(skill: str, teachers: dict[str, Items], seed: int, skipped: list) -> list[FoldTask]:
    return _tasks_between("aggregate", skill, teachers, seed, skipped, own_trains=False)


def _tasks_one_vs_rest(skill: str, teachers: dict[str, Items], seed: int, skipped: list) -> list[FoldTask]:
    return _tasks_between("table2a", skill, teachers, seed, skipped, own_trains=True)


def _tasks_within(skill: str, teachers: dict[str, Items], seed: int, skipped: list) -> list[FoldTask]:
    tasks = []
    for variant in ANALYSIS_VARIANTS["table2b"]:
        for t, own in teachers.items():
            items = sequences(own, variant)
            if len(items) < 3:
                skipped.append({"analysis": "table2b", "skill": skill, "variant": variant, "teacher": t,
                                "reason": f"{len(items)} demonstrations (leave-one-out needs at least 3)"})
                continue
            for k, held in enumerate(items):
                train = [x for x in items if x is not held]
                tasks.append(make_task("table2b", skill, variant, t, k, train, [held], seed))
    return tasks


_BUILDERS: dict[str, Callable[[str, dict[str, Items], int, list], list[FoldTask]]] = {
    "aggregate": _tasks_aggregate, "table2a": _tasks_one_vs_rest, "table2b": _tasks_within}


def _rates(folds: Sequence[FoldResult]) -> dict[str, object]:
    """Accuracy under each rule over every test demonstration of ``folds`` (each judged by its own fold)."""
    n = sum(len(f.tests) for f in folds)
    out: dict[str, object] = {rule: (sum(t.recognised(f.thresholds[rule]) for f in folds for t in f.tests) / n
                                     if n else None) for rule in RULES}
    out["n_test"] = n
    return out


def _summarise(analysis: str, results: Sequence[FoldResult], skipped: list) -> dict[str, object]:
    summary: dict[str, object] = {}
    for variant in ANALYSIS_VARIANTS[analysis]:
        mine = [r for r in results if r.variant == variant]
        per_teacher: dict[str, dict] = {}
        for teacher in sorted({r.teacher for r in mine}):
            folds = [r for r in mine if r.teacher == teacher]
            entry = _rates(folds)
            if analysis != "table2b":
                (fold,) = folds
                entry.update(n_train=fold.n_train, n_states=fold.n_states, thresholds=dict(fold.thresholds))
            if analysis == "table2a":
                entry["per_test_teacher"] = {
                    u: _rates([_only(fold, u)]) for u in sorted({t.teacher for t in fold.tests})}
            per_teacher[teacher] = entry
        average = {rule: (float(np.mean([e[rule] for e in per_teacher.values()])) if per_teacher else None)
                   for rule in RULES}
        summary[variant] = {"per_teacher": per_teacher, "average": average,
                            "folds": [r.as_dict() for r in mine],
                            "skipped": [s for s in skipped if s["analysis"] == analysis
                                        and s["variant"] == variant]}
    return summary


def _only(fold: FoldResult, teacher: str) -> FoldResult:
    return dataclasses.replace(fold, tests=tuple(t for t in fold.tests if t.teacher == teacher))


def cross_validate(demoset: DemoSet, analyses: Sequence[str] = ANALYSES, *,
                   skills: Iterable[str] | None = None, restarts: int = 10, seed: int = 0,
                   n_jobs: int | None = None, progress: bool = False, covariance: str = "full",
                   rule: CalibrationRule | None = None, backend: Backend | None = None,
                   goal_ridge: float | str = "auto") -> dict[str, dict[str, object]]:
    """Run the named analyses for every skill, all folds in one parallel map.

    Parameters
    ----------
    demoset : DemoSet
        Every demonstration must carry a teacher and a skill name.
    analyses : subset of ("aggregate", "table2a", "table2b")
    restarts : int
        Baum-Welch restarts per number of states in every BIC selection.
    seed : int
        Root seed; each fold's seed depends on (seed, analysis, skill, teacher, variant, fold) only.
    n_jobs : int or None
        Worker processes (default ``os.cpu_count()``); results do not depend on it.
    progress : bool
        A rich progress bar over the folds.
    backend : keylfd.study.parallel.Backend or None
        Where the folds run (default worker processes, or a RayBackend); results do not depend on it.

    Returns
    -------
    dict
        ``{skill: {analysis: summary}}``, see the module docstring.
    """
    for a in analyses:
        if a not in ANALYSES:
            raise InvalidChoiceError("analysis", a, ANALYSES)
    config = CVConfig(restarts=restarts, covariance=covariance, rule=rule or CalibrationRule(),
                      goal_ridge=goal_ridge)
    grouped = _by_skill(demoset, skills)
    tasks: list[FoldTask] = []
    skipped: list[dict] = []
    for skill, teachers in grouped.items():
        if len(teachers) < 2 and any(a in ("aggregate", "table2a") for a in analyses):
            raise DataError(f"skill {skill!r}: between-teacher analyses need at least 2 teachers, got "
                            f"{len(teachers)}")
        for a in analyses:
            tasks.extend(_BUILDERS[a](skill, teachers, seed, skipped))
    results = run_folds(tasks, config, n_jobs=n_jobs, progress=progress, backend=backend)
    return {skill: {a: _summarise(a, [r for r in results if r.skill == skill and r.analysis == a],
                                  [s for s in skipped if s["skill"] == skill])
                    for a in analyses}
            for skill in grouped}


def aggregate_loto(demoset: DemoSet, **kwargs) -> dict[str, dict[str, object]]:
    """Sec. 6.1.1: leave one teacher out (all / reduced goal models, action model); ``{skill: summary}``."""
    return {s: v["aggregate"] for s, v in cross_validate(demoset, ("aggregate",), **kwargs).items()}


def one_vs_rest(demoset: DemoSet, **kwargs) -> dict[str, dict[str, object]]:
    """Sec. 6.1.2 / Table 2(a): train on one teacher, test on the others; ``{skill: summary}``."""
    return {s: v["table2a"] for s, v in cross_validate(demoset, ("table2a",), **kwargs).items()}


def within_teacher_loo(demoset: DemoSet, **kwargs) -> dict[str, dict[str, object]]:
    """Sec. 6.1.3 / Table 2(b): leave-one-out within each teacher; ``{skill: summary}``."""
    return {s: v["table2b"] for s, v in cross_validate(demoset, ("table2b",), **kwargs).items()}


def teacher_calibrations(demoset: DemoSet, variant: str = "all", *, skills: Iterable[str] | None = None,
                         restarts: int = 10, seed: int = 0, n_jobs: int | None = None, progress: bool = False,
                         covariance: str = "full", rule: CalibrationRule | None = None,
                         backend: Backend | None = None,
                         goal_ridge: float | str = "auto") -> dict[str, dict[str, Calibration]]:
    """The calibrated goal threshold of each teacher's own model (the one monitoring the robot trials).

    ``variant`` "all" (goal-only + kinesthetic, like ``Skill.learn(goal_from="all")``) or
    "reduced" (kinesthetic only).  Returns ``{skill: {teacher: Calibration}}``.
    """
    if variant not in ("all", "reduced"):
        raise InvalidChoiceError("variant", variant, ("all", "reduced"))
    config = CVConfig(restarts=restarts, covariance=covariance, rule=rule or CalibrationRule(),
                      goal_ridge=goal_ridge)
    tasks = [make_task("teacher", skill, variant, t, 0, sequences(own, variant), [], seed)
             for skill, teachers in _by_skill(demoset, skills).items() for t, own in teachers.items()]
    out: dict[str, dict[str, Calibration]] = {}
    for r in run_folds(tasks, config, n_jobs=n_jobs, progress=progress, description="calibration",
                       backend=backend):
        out.setdefault(r.skill, {})[r.teacher] = r.calibration
    return out
