"""Beyond the paper: online monitoring with early failure detection, and retrying with another plan (issue
#7).

*Early stop.*  After every observed action keyframe k of an execution, the
goal model's running log-likelihood r_k (forward variables summed, no terminal
term) is compared with a progress-dependent threshold tau_k learned from the
teacher's demonstrations (:func:`keylfd.early.fit_progress_threshold`: held-out
running scores of an inner cross-validation, the same goal sequences and
model settings as ``Skill.learn(goal_from="all")``).  An *alarm* at k stops the
arm there.  The decision after keyframe k depends only on observations
0..k, so replaying the recorded running scores of the Table-3 executions gives
exactly the alarms online monitoring would have raised (:func:`early_stop_stats`);
only the physical outcome after an early stop is not known offline.

Indices are *observation* indices: a keyframe at which the object could not be
perceived gives no observation, the monitor skips it (as the Table-3 monitor
does), so "keyframes before the end" counts the observations still to come.

*Retry.*  :func:`retry_batch` executes each Table-3 scene with the early
monitor watching, first with the library's default planner (:mod:`keylfd.planners`); when the robot's own
monitoring says "failed" (an alarm, or
the end-of-execution verdict below log tau) the scene is reset as a person
would reset it (a new seeded jitter of the same object pose: the box re-opened,
the beans back in the cup) and the next plan of :func:`keylfd.early.retry_plans`
is tried: the other planners' complete paths, then keyframes sampled from the action
model's emission Gaussians.  The physics predicate is read after every try
only to score it; the robot's decision never sees it.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from keylfd.demo import DemoSet
from keylfd.early import Plan, fit_progress_threshold, retry_plans
from keylfd.errors import DataError, InvalidChoiceError
from keylfd.monitor import GOAL_THRESHOLD, EarlyMonitor, ProgressThreshold
from keylfd.skill import Skill
from keylfd.study.trials.monitoring import Execution, Thresholds, threshold_for
from keylfd.study.beyond.retry_first import first_try
from keylfd.study.crossval.thresholds import json_float
from keylfd.study.trials.trial import ANGULAR_SPEED, V_AVG, learn_skill, run_trial, trial_pose

#: Seed offsets of this module (Table 3 uses 99 for learning and 100 + k for trial k's scene).
from keylfd.study.seeds import SKILL_CODES, derived_seed
PROGRESS_SEED = 300
RESET_SEED = 400
PLAN_SEED = 500
#: Margins of the progress threshold: the same rule as the calibrated end-of-execution threshold
#: (:class:`keylfd.study.crossval.thresholds.CalibrationRule` defaults), applied keyframe by keyframe.
REL_MARGIN = 0.5
ABS_MARGIN = 1.0
THRESHOLD_RULES = ("paper", "calibrated")


def progress_threshold(demos: DemoSet, restarts: int, seed: int, teacher_index: int, skill: str,
                       rel_margin: float = REL_MARGIN, abs_margin: float = ABS_MARGIN) -> ProgressThreshold:
    """The progress threshold of one teacher's skill from its demonstrations (training data only).

    Seeded by ``derived_seed(seed, teacher_index, SKILL_CODES[skill], 300)``.
    """
    return fit_progress_threshold(demos.goal_sequences(include_goal_only=True), restarts=restarts,
                                  random_state=derived_seed(seed, teacher_index, SKILL_CODES[skill], PROGRESS_SEED),
                                  rel_margin=rel_margin, abs_margin=abs_margin)


def progress_thresholds(demoset: DemoSet, teachers: Sequence[str], skills: Sequence[str], restarts: int, seed: int
                        ) -> dict[tuple[str, str], ProgressThreshold]:
    """:func:`progress_threshold` of every (teacher, skill); a teacher's index is its position in
    ``teachers``."""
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
        rows = entry["executions"] if planner is None else entry["execution_by_planner"][planner]["executions"]
        for e in rows:
            def num(v: float | None) -> float:
                return -math.inf if v is None else float(v)  # results.json stores -inf as null
            executions.append(Execution(e["teacher"], skill, e["trial"], e["pose"], e["success"],
                                        num(e["log_likelihood"]), [num(v) for v in e["running"]], e["quantities"]))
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


def _rate(k: int, n: int) -> float | None:
    return k / n if n else None


def _group(rows: list[tuple[Execution, EarlyDecision, dict[str, EarlyDecision]]]) -> dict[str, object]:
    fails = [(e, d) for e, d, _ in rows if not e.success]
    wins = [(e, d) for e, d, _ in rows if e.success]
    leads = [int(d.lead) for _, d in fails if d.early]
    out: dict[str, object] = {
        "n": len(rows), "failures": len(fails), "successes": len(wins),
        "failures_alarmed": sum(d.alarm_at is not None for _, d in fails),
        "failures_detected_early": len(leads),
        "detected_early_rate": _rate(len(leads), len(fails)),
        "keyframes_before_end": _summary(leads),
        "false_alarms": sum(d.alarm_at is not None for _, d in wins),
        "false_alarms_early": sum(d.early for _, d in wins),
        "false_alarm_rate": _rate(sum(d.alarm_at is not None for _, d in wins), len(wins)),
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
        by_rule = {r: early_decision(e.running, e.log_likelihood, p, threshold_for(rules, r, e.teacher, e.skill))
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
                            "progress": [json_float(progress[(e.teacher, skill)].at(k)) for k in range(len(e.running))],
                            "judged": {r: {"end": x.end_success, "online": x.success} for r, x in ds.items()}})
        out[skill] = {"per_teacher": {t: _group(rs) for t, rs in teachers.items()}, "overall": _group(everything),
                      "progress": {t: [json_float(v) for v in progress[(t, skill)].thresholds] for t in teachers},
                      "executions": listing}
    return out


# -- retry ------------------------------------------------------------------------------------------


def _nth_plan(t: int, tries: int, plan_seed: int, record: dict):
    """``plan(model, object_pose)`` giving the t-th plan (0-based) of :func:`retry_plans` for the perceived
    pose."""
    def plan(model: Skill, object_pose: np.ndarray):
        chosen: Plan | None = None
        for i, p in enumerate(retry_plans(model, object_pose, tries=tries, random_state=plan_seed,
                                          v_avg=V_AVG, dt=0.01, angular_speed=ANGULAR_SPEED)):
            if i == t:
                chosen = p
                break
        if chosen is None:  # retry_plans always yields ``tries`` plans; this guards the index
            raise DataError(f"retry: plan {t + 1} of {tries} was not produced")
        record.update(kind=chosen.kind, states=list(chosen.path.states),
                      keyframes=np.round(chosen.keyframes, 6).tolist())
        return chosen.trajectory
    return plan


def _watcher(monitor: EarlyMonitor, record: dict):
    def watch(k: int, features: np.ndarray | None) -> bool:
        if features is None:  # unobservable keyframe: nothing to judge, keep going
            return False
        alarm = monitor.check(features)
        record["running"].append(json_float(alarm.running))
        record["progress"].append(json_float(alarm.threshold))
        if alarm.failed and record["alarm_at"] is None:
            record["alarm_at"] = int(alarm.keyframe)
        return bool(alarm.failed)
    return watch


def retry_episode(model: Skill, skill: str, pose: int, scene_seeds: Sequence[int], progress: ProgressThreshold,
                  threshold: float, plan_seed: int, tries: int = 3, first: dict | None = None) -> dict[str, object]:
    """Up to ``tries`` executions of ``skill`` at ``pose``, the t-th in the scene of ``scene_seeds[t]``.

    The robot goes on to the next plan only when its own monitoring says the try failed (an
    early alarm, or the end verdict < ``threshold``).  Returns a JSON-serialisable dict:
    ``{"tries": [{try, seed, kind, states, keyframes, stopped_at, alarm_at, running, progress,
    log_likelihood, judged_success, success, n_keyframes}], "success": physics success of the try
    the robot stopped at, "any_success", "n_tries"}``.  ``stopped_at`` is the action keyframe after which
    the arm stopped, ``alarm_at`` the observation index of the alarm (they differ when a keyframe was
    unobservable); ``kind`` is None when the object was not found and nothing was planned.
    ``first``: try 1's record when it is known without executing (:mod:`keylfd.study.beyond.retry_first`).
    """
    if isinstance(tries, bool) or not isinstance(tries, (int, np.integer)) or tries < 1:
        raise DataError(f"tries: expected an integer >= 1, got {tries!r}")
    if len(scene_seeds) < tries:
        raise DataError(f"scene_seeds: expected {tries} seeds (one per try), got {len(scene_seeds)}")
    records: list[dict[str, object]] = [] if first is None else [dict(first)]
    accepted = bool(records and records[0]["judged_success"])  # the robot's own verdict on a known try 1
    for t in range(int(tries) if accepted else len(records), int(tries)):
        record: dict[str, Any] = {"try": t + 1, "seed": int(scene_seeds[t]), "kind": None, "states": [],
                                  "keyframes": [], "alarm_at": None, "running": [], "progress": []}
        monitor = EarlyMonitor(model.goal_model, progress, threshold)
        out = run_trial(model, skill, pose, int(scene_seeds[t]), plan=_nth_plan(t, int(tries), plan_seed, record),
                        watch=_watcher(monitor, record), judge=True)
        judged = record["alarm_at"] is None and math.isfinite(out.log_likelihood) and out.log_likelihood >= threshold
        record.update(stopped_at=out.stopped_at, log_likelihood=json_float(out.log_likelihood),
                      judged_success=bool(judged), success=bool(out.success),
                      n_keyframes=int(out.quantities.get("n_keyframes", 0)))
        records.append(record)
        if judged:
            break
    return {"tries": records, "success": bool(records[-1]["success"]),
            "any_success": any(bool(r["success"]) for r in records), "n_tries": len(records)}


def retry_batch(teacher: str, teacher_index: int, skill: str, demos: DemoSet, n_trials: int, seed: int,
                restarts: int = 10, tries: int = 3, threshold_rule: str = "calibrated",
                final_threshold: float | None = None, progress: ProgressThreshold | None = None,
                table3: Sequence[Execution] = ()) -> dict[str, object]:
    """Every Table-3 trial of one teacher's skill as a retry episode (see the module docstring).

    Try 1 of trial k is the Table-3 scene (seed ``derived_seed(seed, teacher_index, code, 100 + k)``)
    with the Table-3 model and plan; try t > 1 a scene reset by a person,
    ``derived_seed(seed, teacher_index, code, 400 + 10 k + t)``.  ``final_threshold`` overrides the
    rule's log tau ("paper": -500; "calibrated": the teacher's inner-CV calibration, computed here
    unless given); ``progress`` overrides the progress threshold fitted here.  ``table3``: the
    default planner's executions of these scenes (by trial), whose try 1 is reused where exact.
    """
    if threshold_rule not in THRESHOLD_RULES:
        raise InvalidChoiceError("threshold rule", threshold_rule, THRESHOLD_RULES)
    if skill not in SKILL_CODES:
        raise InvalidChoiceError("skill", skill, sorted(SKILL_CODES))
    code = SKILL_CODES[skill]
    model = learn_skill(demos, restarts, derived_seed(seed, teacher_index, code, 99))
    if final_threshold is None:
        if threshold_rule == "paper":
            final_threshold = GOAL_THRESHOLD
        else:
            from keylfd.study.crossval.analysis import teacher_calibrations

            final_threshold = teacher_calibrations(demos, "all", skills=[skill], restarts=restarts, seed=seed,
                                                   n_jobs=1)[skill][teacher].threshold
    tau = float(final_threshold)
    if math.isnan(tau):
        raise DataError("final_threshold: expected a number (log tau), got NaN")
    progress = progress or progress_threshold(demos, restarts, seed, teacher_index, skill)
    episodes = []
    for k in range(int(n_trials)):
        seeds = [derived_seed(seed, teacher_index, code, 100 + k)]
        seeds += [derived_seed(seed, teacher_index, code, RESET_SEED + 10 * k + t) for t in range(2, tries + 1)]
        plan_seed = derived_seed(seed, teacher_index, code, PLAN_SEED + k)
        known = next((e for e in table3 if e.trial == k), None)
        ep = retry_episode(model, skill, trial_pose(k), seeds, progress, tau, plan_seed, tries,
                           first_try(model, known, seeds[0], progress, tau, tries, plan_seed))
        episodes.append({"trial": k, "pose": trial_pose(k), **ep})
    return {"teacher": teacher, "skill": skill, "tries": int(tries), "threshold_rule": threshold_rule,
            "threshold": json_float(tau), "progress": [json_float(v) for v in progress.thresholds],
            "episodes": episodes}


def _retry_group(episodes: list[dict], one_try: list[bool] | None) -> dict[str, object]:
    n = len(episodes)
    first = [bool(ep["tries"][0]["success"]) for ep in episodes]
    first_full = [bool(ep["tries"][0]["success"]) for ep in episodes if ep["tries"][0]["stopped_at"] is None]
    used = [int(ep["n_tries"]) for ep in episodes]
    by_kind: dict[str, list[int]] = {}
    for ep in episodes:
        for t in ep["tries"]:
            tally = by_kind.setdefault(str(t.get("kind")), [0, 0])
            tally[0] += bool(t["success"])
            tally[1] += 1
    return {
        "episodes": n,
        "success_within_k": _rate(sum(bool(ep["success"]) for ep in episodes), n),
        "any_try_succeeded": _rate(sum(bool(ep["any_success"]) for ep in episodes), n),
        "first_try_online": _rate(sum(first), n),
        "first_try_run_to_end": _rate(sum(first_full), len(first_full)),
        "one_try_table3": None if one_try is None else _rate(sum(one_try), len(one_try)),
        "mean_tries": float(np.mean(used)) if used else None,
        "stopped_early": sum(ep["tries"][0]["stopped_at"] is not None for ep in episodes),
        "physics_success_by_plan_kind": {k: {"successes": v[0], "tries": v[1]} for k, v in sorted(by_kind.items())},
    }


def retry_stats(batches: Iterable[Mapping[str, Any]], table3: Iterable[Execution] = ()) -> dict[str, object]:
    """Success within k tries against one try, per skill and teacher.

    ``one_try_table3`` is the Table-3 result of the same scenes (``table3`` executions, matched by
    teacher, skill and trial): try 1 is the same scene and plan run to the end without early stop.
    ``first_try_online`` is try 1 as executed here (an early stop can change its physical outcome),
    ``first_try_run_to_end`` the same over the episodes whose try 1 was not stopped.
    """
    t3 = {(e.teacher, e.skill, e.trial): e.success for e in table3}
    grouped: dict[str, dict[str, list[dict]]] = {}
    for b in batches:
        grouped.setdefault(str(b["skill"]), {}).setdefault(str(b["teacher"]), []).extend(b["episodes"])
    out: dict[str, object] = {}
    for skill in sorted(grouped):
        per_teacher = {}
        every: list[dict] = []
        every_t3: list[bool] = []
        for t, eps in sorted(grouped[skill].items()):
            mine = [t3.get((t, skill, int(ep["trial"]))) for ep in eps]
            one = None if any(m is None for m in mine) else [bool(m) for m in mine]
            per_teacher[t] = _retry_group(eps, one)
            every.extend(eps)
            every_t3.extend(one or [])
        out[skill] = {"per_teacher": per_teacher,
                      "overall": _retry_group(every, every_t3 if len(every_t3) == len(every) else None)}
    return out
