"""Beyond the paper: online monitoring with early failure detection (issues #7, #19 item 5).

Retrying with another plan when the monitor says "failed" is :mod:`keylfd.study.beyond.retry`.

*Early stop.*  After every observed action keyframe k of an execution, the goal
judge's running course score r_k (:meth:`keylfd.monitoring.judge.GoalJudge.running`: the
forward log-likelihood in the judge's chosen features, no terminal term) is compared
with that teacher's judge progress threshold tau_k (held-out running scores of the
judge's inner cross-validation, :class:`keylfd.monitoring.monitor.ProgressThreshold`,
recorded in ``results["skills"][skill]["judge"]["per_teacher"][t]["progress"]``).  An *alarm*
at k stops the arm there.  The decision after keyframe k depends only on observations
0..k, so replaying each Table-3 execution's recorded ``judge["running"]`` gives exactly
the alarms online monitoring would have raised (:func:`early_stop_stats`); only the
physical outcome after an early stop is not known offline.  Nothing is refitted here.

The end-of-execution rules next to it: ``"judge"`` (the judge's verdict, the default),
and the paper's log tau rules on the 43-D goal model (``"paper"``, ``"calibrated"``).

Indices are *observation* indices: a keyframe at which the object could not be
perceived gives no observation, the monitor skips it (as the Table-3 monitor
does), so "keyframes before the end" counts the observations still to come.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from keylfd.errors import DataError, InvalidChoiceError
from keylfd.monitoring.monitor import GOAL_THRESHOLD, ProgressThreshold
from keylfd.study.crossval.thresholds import JUDGE, json_float
from keylfd.study.trials.monitoring import Execution, Thresholds, threshold_for

#: Which running score early stop watches: the judge's course (default) or the 43-D goal model's.
SCORES = ("judge", "paper")


def judge_progress(results: Mapping[str, Any]) -> dict[tuple[str, str], ProgressThreshold]:
    """Each (teacher, skill)'s judge progress thresholds from a results dict (none: left out).

    ``results["skills"][skill]["judge"]["per_teacher"][t]["progress"]``
    (:mod:`keylfd.study.trials.judges`), the thresholds the judge learned with the skill.
    """
    out: dict[tuple[str, str], ProgressThreshold] = {}
    for skill, entry in results["skills"].items():
        for t, block in (entry.get("judge") or {}).get("per_teacher", {}).items():
            if block.get("progress") is not None:
                out[(t, skill)] = ProgressThreshold.from_dict(block["progress"],
                                                              f"skills.{skill}.judge.per_teacher.{t}.progress")
    return out


def _num(v: float | None) -> float:
    return -math.inf if v is None else float(v)  # results.json stores -inf as null


def executions_from_results(results: Mapping[str, Any], planner: str | None = None
                            ) -> tuple[list[Execution], dict[tuple[str, str], float]]:
    """The Table-3 executions of a results dict and each (teacher, skill)'s calibrated goal log tau.

    ``planner``: the same scenes executed with that planner (``execution_by_planner``) instead of Alg. 1.
    """
    executions: list[Execution] = []
    calibrated: dict[tuple[str, str], float] = {}
    for skill, entry in results["skills"].items():
        for t, c in entry.get("calibrations", {}).items():
            calibrated[(t, skill)] = float(c["threshold"])
        rows = (entry["executions"] if planner is None
                else entry["execution_by_planner"][planner]["executions"])
        for e in rows:
            executions.append(Execution(e["teacher"], skill, e["trial"], e["pose"], e["success"],
                                        _num(e["log_likelihood"]), [_num(v) for v in e["running"]],
                                        e["quantities"], e.get("judge")))
    return executions, calibrated


@dataclass(frozen=True)
class EarlyDecision:
    """What online monitoring decides about one execution.

    Attributes
    ----------
    alarm_at : int or None
        First observation index k with r_k < tau_k (None: no alarm).
    n_observations : int
    end_success : bool
        The end-of-execution verdict alone (the judge's, or log P(Q; M_G) >= log tau).
    """

    alarm_at: int | None
    n_observations: int
    end_success: bool

    @property
    def early(self) -> bool:
        """An alarm before the last observation (the arm would have stopped before the end)."""
        return self.alarm_at is not None and self.alarm_at < self.n_observations - 1

    @property
    def lead(self) -> int | None:
        """Observations still to come when the alarm was raised (0: at the last one)."""
        return None if self.alarm_at is None else self.n_observations - 1 - self.alarm_at

    @property
    def success(self) -> bool:
        """The online decision: no alarm at any keyframe and the final verdict above threshold."""
        return self.alarm_at is None and self.end_success


def early_decision(running: Sequence[float | None], progress: ProgressThreshold,
                   end_success: bool) -> EarlyDecision:
    """Replay online monitoring on recorded running scores, shape (p,) (None: -inf), and the end verdict."""
    r = [_num(v) for v in running]
    alarm = next((k for k, v in enumerate(r) if v < progress.at(k)), None)
    return EarlyDecision(alarm, len(r), bool(end_success))


def running_of(e: Execution, score: str = "judge") -> list[float]:
    """The running scores early stop watches: the judge's course (``"judge"``) or the goal model's."""
    if score == "paper":
        return list(e.running)
    if e.judge is None:
        raise DataError(f"execution {e.teacher}/{e.skill}/{e.trial}: no judge entry to replay early stop on")
    return [_num(v) for v in e.judge.get("running", [])]


def _summary(values: list[int]) -> dict[str, object]:
    if not values:
        return {"mean": None, "median": None, "distribution": {}}
    counts = {str(v): values.count(v) for v in sorted(set(values))}
    return {"mean": float(np.mean(values)), "median": float(np.median(values)), "distribution": counts}


def rate(k: int, n: int) -> float | None:
    """k / n; None for n == 0."""
    return k / n if n else None


def _group(rows: list[tuple[Execution, EarlyDecision, dict[str, EarlyDecision]]]) -> dict[str, object]:
    fails = [(e, d) for e, d, _ in rows if not e.success]
    wins = [(e, d) for e, d, _ in rows if e.success]
    leads = [int(d.lead) for _, d in fails if d.early]
    out: dict[str, object] = {
        "n": len(rows), "failures": len(fails), "successes": len(wins),
        "failures_alarmed": sum(d.alarm_at is not None for _, d in fails),
        "failures_detected_early": len(leads),
        "detected_early_rate": rate(len(leads), len(fails)),
        "keyframes_before_end": _summary(leads),
        "false_alarms": sum(d.alarm_at is not None for _, d in wins),
        "false_alarms_early": sum(d.early for _, d in wins),
        "false_alarm_rate": rate(sum(d.alarm_at is not None for _, d in wins), len(wins)),
        "accuracy": {},
    }
    for rule in rows[0][2] if rows else ():
        end = sum(ds[rule].end_success == e.success for e, _, ds in rows)
        online = sum(ds[rule].success == e.success for e, _, ds in rows)
        out["accuracy"][rule] = {"end": end / len(rows), "online": online / len(rows)}
    return out


def early_stop_stats(executions: Iterable[Execution], progress: Mapping[tuple[str, str], ProgressThreshold],
                     final_thresholds: Thresholds | None = None,
                     score: str = "judge") -> dict[str, dict[str, object]]:
    """Early failure detection on recorded executions, per skill and teacher.

    Parameters
    ----------
    executions : iterable of Execution
        With ``judge`` (its ``running``: one judge course score per observation, and its verdict),
        or with ``running`` and ``log_likelihood`` for ``score="paper"``.
    progress : mapping (teacher, skill) -> ProgressThreshold
        Thresholds on that running score (the judge's own: :func:`judge_progress`).
    final_thresholds : mapping rule -> log tau, {(teacher, skill): log tau} or JUDGE
        The end-of-execution rules, as for :func:`keylfd.study.trials.monitoring.monitoring_stats`
        (default ``{"judge": JUDGE}``, or ``{"paper": -500}`` with ``score="paper"``); the first
        rule's decision is the one the alarm counts go with.
    score : {"judge", "paper"}
        Which running score is replayed (:func:`running_of`).

    Returns
    -------
    dict
        ``{skill: {"per_teacher": {t: G}, "overall": G, "progress": {t: [tau_k]}, "executions": [...]}}`` with
        G = ``{n, failures, successes, failures_alarmed, failures_detected_early, detected_early_rate,
        keyframes_before_end: {mean, median, distribution}, false_alarms, false_alarms_early,
        false_alarm_rate, accuracy: {rule: {end, online}}}``.  ``failures_alarmed`` counts alarms at any
        keyframe, ``..._early`` only those before the last observation; a false alarm is an alarm on an
        execution the physics calls successful; accuracy "end" is the rule's end verdict alone,
        "online" is "no alarm and the end verdict accepts".
    """
    if score not in SCORES:
        raise InvalidChoiceError("early stop score", score, SCORES)
    default: Thresholds = {"judge": JUDGE} if score == "judge" else {"paper": GOAL_THRESHOLD}
    rules = default if final_thresholds is None else dict(final_thresholds)
    if not rules:
        raise DataError("final_thresholds: expected at least one rule")
    rows: dict[str, dict[str, list]] = {}
    runs: dict[tuple[str, str, int], list[float]] = {}
    for e in executions:
        if not isinstance(e, Execution):
            raise DataError(f"executions: expected Execution values, got {type(e).__name__}")
        if (e.teacher, e.skill) not in progress:
            raise DataError(f"progress: no progress threshold for teacher {e.teacher!r}, skill {e.skill!r}")
        p = progress[(e.teacher, e.skill)]
        r = runs[(e.teacher, e.skill, e.trial)] = running_of(e, score)
        by_rule = {rule: early_decision(r, p, e.judged(threshold_for(rules, rule, e.teacher, e.skill)))
                   for rule in rules}
        first = next(iter(by_rule.values()))
        rows.setdefault(e.skill, {}).setdefault(e.teacher, []).append((e, first, by_rule))
    out: dict[str, dict[str, object]] = {}
    for skill in sorted(rows):
        teachers = dict(sorted(rows[skill].items()))
        everything = [row for rs in teachers.values() for row in rs]
        listing = []
        for e, d, ds in sorted(everything, key=lambda row: (row[0].teacher, row[0].trial)):
            listing.append({"teacher": e.teacher, "trial": e.trial, "success": e.success,
                            "alarm_at": d.alarm_at, "n_observations": d.n_observations, "lead": d.lead,
                            "running": [json_float(v) for v in runs[(e.teacher, skill, e.trial)]],
                            "progress": [json_float(progress[(e.teacher, skill)].at(k))
                                         for k in range(d.n_observations)],
                            "judged": {r: {"end": x.end_success, "online": x.success}
                                       for r, x in ds.items()}})
        out[skill] = {"per_teacher": {t: _group(rs) for t, rs in teachers.items()},
                      "overall": _group(everything),
                      "progress": {t: [json_float(v) for v in progress[(t, skill)].thresholds]
                                   for t in teachers},
                      "score": score, "executions": listing}
    return out
