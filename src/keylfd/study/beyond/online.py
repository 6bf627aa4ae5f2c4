"""Beyond the paper: online monitoring with early failure detection (issue #7).

Retrying with another plan when the monitor says "failed" is :mod:`keylfd.study.beyond.retry`.

*Early stop.*  After every observed action keyframe k of an execution, the
goal model's running log-likelihood r_k (forward variables summed, no terminal
term) is compared with a progress-dependent threshold tau_k learned from the
teacher's demonstrations (:func:`keylfd.monitoring.progress.fit_progress_threshold`: held-out
running scores of an inner cross-validation, the same goal sequences and
model settings as ``Skill.learn(goal_from="all")``).  An *alarm* at k stops the
arm there.  The decision after keyframe k depends only on observations
0..k, so replaying the recorded running scores of the Table-3 executions gives
exactly the alarms online monitoring would have raised (:func:`early_stop_stats`);
only the physical outcome after an early stop is not known offline.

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

from keylfd.data.demonstration import DemoSet
from keylfd.monitoring.progress import fit_progress_threshold
from keylfd.errors import DataError
from keylfd.monitoring.monitor import GOAL_THRESHOLD, ProgressThreshold
from keylfd.study.crossval.thresholds import json_float
from keylfd.study.seeds import SKILL_CODES, derived_seed
from keylfd.study.trials.monitoring import Execution, Thresholds, threshold_for

#: Seed offsets of this module (Table 3 uses 99 for learning and 100 + k for trial k's scene).
PROGRESS_SEED = 300
#: Margins of the progress threshold: the same rule as the calibrated end-of-execution threshold
#: (:class:`keylfd.study.crossval.thresholds.CalibrationRule` defaults), applied keyframe by keyframe.
REL_MARGIN = 0.5
ABS_MARGIN = 1.0


def progress_threshold(demos: DemoSet, restarts: int, seed: int, teacher_index: int, skill: str,
                       rel_margin: float = REL_MARGIN, abs_margin: float = ABS_MARGIN) -> ProgressThreshold:
    """The progress threshold of one teacher's skill from its demonstrations (training data only).

    Seeded by ``derived_seed(seed, teacher_index, SKILL_CODES[skill], 300)``.
    """
    return fit_progress_threshold(demos.goal_sequences(include_goal_only=True), restarts=restarts,
                                  random_state=derived_seed(seed, teacher_index, SKILL_CODES[skill],
                                                            PROGRESS_SEED),
                                  rel_margin=rel_margin, abs_margin=abs_margin)


def progress_thresholds(demoset: DemoSet, teachers: Sequence[str], skills: Sequence[str], restarts: int,
                        seed: int) -> dict[tuple[str, str], ProgressThreshold]:
    """:func:`progress_threshold` of every (teacher, skill); a teacher's index: its place in ``teachers``."""
    return {(t, s): progress_threshold(demoset.filter(teacher=t, skill=s), restarts, seed, i, s)
            for s in skills for i, t in enumerate(teachers)}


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
            def num(v: float | None) -> float:
                return -math.inf if v is None else float(v)  # results.json stores -inf as null
            executions.append(Execution(e["teacher"], skill, e["trial"], e["pose"], e["success"],
                                        num(e["log_likelihood"]), [num(v) for v in e["running"]],
                                        e["quantities"]))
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
        The end-of-execution verdict alone: log P(Q; M_G) >= log tau.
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


def early_decision(running: Sequence[float], log_likelihood: float, progress: ProgressThreshold,
                   threshold: float) -> EarlyDecision:
    """Replay online monitoring on recorded running scores, shape (p,), and the final log-likelihood."""
    r = [float(v) for v in running]
    alarm = next((k for k, v in enumerate(r) if v < progress.at(k)), None)
    return EarlyDecision(alarm, len(r), bool(float(log_likelihood) >= float(threshold)))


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
                     final_thresholds: Thresholds | None = None) -> dict[str, dict[str, object]]:
    """Early failure detection on recorded executions, per skill and teacher.

    Parameters
    ----------
    executions : iterable of Execution
        With ``running`` (one score per observation) and the final ``log_likelihood``.
    progress : mapping (teacher, skill) -> ProgressThreshold
    final_thresholds : mapping rule -> log tau or {(teacher, skill): log tau}
        The end-of-execution rules (default ``{"paper": -500}``), as for
        :func:`keylfd.study.trials.monitoring.monitoring_stats`.

    Returns
    -------
    dict
        ``{skill: {"per_teacher": {t: G}, "overall": G, "progress": {t: [tau_k]}, "executions": [...]}}`` with
        G = ``{n, failures, successes, failures_alarmed, failures_detected_early, detected_early_rate,
        keyframes_before_end: {mean, median, distribution}, false_alarms, false_alarms_early,
        false_alarm_rate, accuracy: {rule: {end, online}}}``.  ``failures_alarmed`` counts alarms at any
        keyframe, ``..._early`` only those before the last observation; a false alarm is an alarm on an
        execution the physics calls successful; accuracy "end" is the paper's decision (final
        log-likelihood >= log tau), "online" is "no alarm and final verdict above log tau".
    """
    rules = {"paper": GOAL_THRESHOLD} if final_thresholds is None else dict(final_thresholds)
    if not rules:
        raise DataError("final_thresholds: expected at least one rule")
    rows: dict[str, dict[str, list]] = {}
    for e in executions:
        if not isinstance(e, Execution):
            raise DataError(f"executions: expected Execution values, got {type(e).__name__}")
        if (e.teacher, e.skill) not in progress:
            raise DataError(f"progress: no progress threshold for teacher {e.teacher!r}, skill {e.skill!r}")
        p = progress[(e.teacher, e.skill)]
        by_rule = {r: early_decision(e.running, e.log_likelihood, p,
                                     threshold_for(rules, r, e.teacher, e.skill))
                   for r in rules}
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
                            "running": [json_float(v) for v in e.running],
                            "progress": [json_float(progress[(e.teacher, skill)].at(k))
                                         for k in range(len(e.running))],
                            "judged": {r: {"end": x.end_success, "online": x.success}
                                       for r, x in ds.items()}})
        out[skill] = {"per_teacher": {t: _group(rs) for t, rs in teachers.items()},
                      "overall": _group(everything),
                      "progress": {t: [json_float(v) for v in progress[(t, skill)].thresholds]
                                   for t in teachers},
                      "executions": listing}
    return out
