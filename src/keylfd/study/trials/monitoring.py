"""Robot-trial statistics (paper Sec. 6.2-6.3, Table 3): execution success and goal-monitoring outcomes.

Each execution of a teacher's learned action model has a ground truth (the
physics says the box closed / the beans landed in the bowl) and the goal
model's log-likelihood of the observations taken at its action keyframes.  A
threshold rule judges it: *positive* = judged success (log-likelihood >= log tau).

    TP  judged success,  physics success      TN  judged failure,  physics failure
    FP  judged success,  physics failure      FN  judged failure,  physics success

``baseline`` is the class-balance accuracy: that of always answering the
majority outcome, max(successes, failures) / trials.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Mapping
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from keylfd.errors import DataError
from keylfd.ranges import check_int
from keylfd.monitoring.monitor import GOAL_THRESHOLD
from keylfd.study.crossval.thresholds import JUDGE, json_float

#: rule -> one log tau for everyone, {(teacher, skill): log tau}, or :data:`JUDGE`.
Thresholds = Mapping[str, "float | str | Mapping[tuple[str, str], float]"]


@dataclass(frozen=True)
class Execution:
    """One robot execution of a learned skill.

    Parameters
    ----------
    teacher, skill : str
        Whose action model ran, which skill.
    trial : int
        Trial number (0-based) within the teacher's skill.
    pose : int, str or tuple of float
        Which initial object pose (an index or name), or the pose itself (7,): x, y, z, qw, qx, qy, qz.
    success : bool
        Physics ground truth.
    log_likelihood : float
        Goal-model log P(Q; M_G) of the observations, with terminal probabilities (``-inf`` allowed).
    running : tuple of float
        Running log-likelihood after each observation keyframe.
    quantities : dict of str -> float
        Measured outcome quantities (lid angle, beans in the bowl, ...), JSON-serialisable.
    judge : dict or None
        The goal judge's verdict, JSON-ready: ``{"success", "margin", "parts", "failed_parts"}``
        (:func:`judge_entry`); None when the skill had no judge.
    """

    teacher: str
    skill: str
    trial: int
    pose: int | str | tuple[float, ...]
    success: bool
    log_likelihood: float
    running: tuple[float, ...] = ()
    quantities: dict[str, float] = field(default_factory=dict)
    judge: Mapping[str, Any] | None = None

    def __post_init__(self) -> None:
        where = f"execution {self.teacher!r}/{self.skill!r} trial {self.trial}"
        for name in ("teacher", "skill"):
            if not isinstance(getattr(self, name), str) or not getattr(self, name):
                raise DataError(f"{where}: {name} must be a non-empty string")
        object.__setattr__(self, "trial", check_int(self.trial, f"{where}: trial"))
        if not isinstance(self.pose, (int, str)):
            object.__setattr__(self, "pose", tuple(float(v) for v in np.ravel(self.pose)))
        ll = float(self.log_likelihood)
        if math.isnan(ll) or ll == math.inf:
            raise DataError(f"{where}: log_likelihood is {ll} (expected a finite number or -inf)")
        object.__setattr__(self, "log_likelihood", ll)
        object.__setattr__(self, "success", bool(self.success))
        object.__setattr__(self, "running", tuple(float(v) for v in self.running))
        if any(math.isnan(v) for v in self.running):
            raise DataError(f"{where}: running log-likelihood contains NaN")
        quantities = {}
        for key, value in dict(self.quantities).items():
            try:
                quantities[str(key)] = float(value)
            except (TypeError, ValueError):
                raise DataError(f"{where}: quantity {key!r} is {value!r} (expected a number)") from None
        object.__setattr__(self, "quantities", quantities)

        if self.judge is not None and not isinstance(self.judge.get("success"), bool):
            raise DataError(f"{where}: judge must hold a boolean 'success', got {self.judge!r}")

    def judged(self, threshold: float | str) -> bool:
        """Judged successful by log tau ``threshold``, or by the goal judge when it is :data:`JUDGE`."""
        if threshold == JUDGE:
            return bool(self.judge is not None and self.judge["success"])
        return bool(self.log_likelihood >= float(threshold))

    def as_dict(self) -> dict[str, object]:
        return {"teacher": self.teacher, "skill": self.skill, "trial": int(self.trial),
                "pose": list(self.pose) if isinstance(self.pose, tuple) else self.pose,
                "success": self.success, "log_likelihood": json_float(self.log_likelihood),
                "running": [json_float(v) for v in self.running],
                "quantities": {k: json_float(v) for k, v in self.quantities.items()},
                **({} if self.judge is None else {"judge": dict(self.judge)})}


def judge_entry(verdict: Any, running: Any = ()) -> dict[str, Any] | None:
    """An Execution's ``judge`` from a :class:`keylfd.monitoring.monitor.Verdict` (None: not a judge's).

    ``running``: the judge's running course score after each observation (what early stop compares
    with the judge's progress thresholds, :meth:`keylfd.monitoring.judge.GoalJudge.running`).
    """
    if verdict is None or verdict.monitor != "judge":
        return None
    return {"success": bool(verdict.success), "margin": json_float(verdict.margin),
            "parts": {k: p.as_dict() for k, p in verdict.parts.items()},
            "failed_parts": list(verdict.failed_parts), "running": [json_float(v) for v in running]}


#: An Execution's ``judge`` when the robot saw nothing to judge (judged failed, as by the paper's monitor).
UNOBSERVED_JUDGE: dict[str, Any] = {"success": False, "margin": None, "parts": {},
                                    "failed_parts": ["observed"], "running": []}


def threshold_for(thresholds: Thresholds, rule: str, teacher: str, skill: str) -> float | str:
    """The log tau of ``rule`` for (teacher, skill): one value for everyone, that pair's own, or JUDGE."""
    value = thresholds[rule]
    if value == JUDGE:
        return JUDGE
    if isinstance(value, Mapping):
        if (teacher, skill) not in value:
            raise DataError(f"thresholds[{rule!r}]: no threshold for teacher {teacher!r}, skill {skill!r}")
        value = value[(teacher, skill)]
    value = float(value)  # type: ignore[arg-type]
    if not math.isfinite(value):
        raise DataError(f"thresholds[{rule!r}] for {teacher!r}/{skill!r}: got {value}, expected a finite log "
                        "tau")
    return value


def confusion(executions: Iterable[Execution], threshold_of) -> dict[str, object]:
    """tp, tn, fp, fn, accuracy and class-balance baseline of executions judged by ``threshold_of(e)``."""
    c = {"tp": 0, "tn": 0, "fp": 0, "fn": 0}
    for e in executions:
        judged = e.judged(threshold_of(e))
        c[("t" if judged == e.success else "f") + ("p" if judged else "n")] += 1
    n = sum(c.values())
    successes = c["tp"] + c["fn"]
    out: dict[str, object] = dict(c)
    out["accuracy"] = (c["tp"] + c["tn"]) / n if n else None
    out["baseline"] = max(successes, n - successes) / n if n else None
    return out


def _execution(executions: list[Execution]) -> dict[str, object]:
    k = sum(e.success for e in executions)
    return {"successes": k, "trials": len(executions), "rate": k / len(executions) if executions else None}


def monitoring_stats(executions: Iterable[Execution], thresholds: Thresholds | None = None
                     ) -> dict[str, dict[str, object]]:
    """Execution success and monitoring outcomes per skill and teacher, under every threshold rule.

    Parameters
    ----------
    executions : iterable of Execution
    thresholds : mapping rule -> float or {(teacher, skill): float}
        Default ``{"paper": -500}``; the study passes ``{"paper": -500, "calibrated": {...}}``.

    Returns
    -------
    dict
        ``{skill: {"execution": {"per_teacher": {t: {successes, trials, rate}}, "overall": {...}},
        "monitoring": {rule: {"per_teacher": {t: {tp, tn, fp, fn, accuracy, baseline, threshold}},
        "overall": {tp, tn, fp, fn, accuracy, baseline}}}, "executions": [Execution.as_dict() + "judged"]}}``.
    """
    thresholds = {"paper": GOAL_THRESHOLD} if thresholds is None else dict(thresholds)
    if not thresholds:
        raise DataError("thresholds: expected at least one rule")
    execs = list(executions)
    for e in execs:
        if not isinstance(e, Execution):
            raise DataError(f"executions: expected Execution values, got {type(e).__name__}")
    out: dict[str, dict[str, object]] = {}
    for skill in sorted({e.skill for e in execs}):
        mine = sorted((e for e in execs if e.skill == skill), key=lambda e: (e.teacher, e.trial))
        teachers = sorted({e.teacher for e in mine})
        by_teacher = {t: [e for e in mine if e.teacher == t] for t in teachers}
        monitoring = {}
        for rule in thresholds:
            def tau(e: Execution, rule: str = rule) -> float:
                return threshold_for(thresholds, rule, e.teacher, e.skill)
            per_teacher = {}
            for t, es in by_teacher.items():
                per_teacher[t] = confusion(es, tau)
                per_teacher[t]["threshold"] = tau(es[0])
            monitoring[rule] = {"per_teacher": per_teacher, "overall": confusion(mine, tau)}
        out[skill] = {
            "execution": {"per_teacher": {t: _execution(es) for t, es in by_teacher.items()},
                          "overall": _execution(mine)},
            "monitoring": monitoring,
            "executions": [{**e.as_dict(), "judged": {r: e.judged(threshold_for(thresholds, r, e.teacher,
                                                                                e.skill))
                                                      for r in thresholds}} for e in mine],
        }
    return out


#: Why an execution failed (:mod:`keylfd.study.trials.causes`), in order of precedence.
CAUSES: tuple[str, ...] = ("object not observed", "no plan", "unreachable (IK)", "object pose misperceived",
                           "skipped a demonstrated state", "box pushed or tilted", "lid not closed",
                           "tilt too small", "poured beside the bowl", "other")


def cause_table(executions: Iterable[Mapping[str, Any]]) -> dict[str, Any]:
    """Counts of ``failure_cause`` per teacher and overall: ``{"per_teacher": {t: {cause: n}}, "overall":
    {...}}``."""
    per: dict[str, dict[str, int]] = {}
    overall: dict[str, int] = {}
    for e in executions:
        cause = e.get("failure_cause")
        row = per.setdefault(str(e["teacher"]), {})
        if cause is None:
            continue
        row[cause] = row.get(cause, 0) + 1
        overall[cause] = overall.get(cause, 0) + 1
    order = {c: i for i, c in enumerate(CAUSES)}

    def sort(counts: dict[str, int]) -> dict[str, int]:
        return dict(sorted(counts.items(), key=lambda kv: order.get(kv[0], len(order))))
    return {"per_teacher": {t: sort(v) for t, v in sorted(per.items())}, "overall": sort(overall)}
