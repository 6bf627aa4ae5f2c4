"""Beyond the paper: retrying with another plan when the robot's own judge says "failed" (issue 20 item 2).

:func:`retry_batch` executes each Table-3 scene with early stop watching, first with the
library's default planner (:mod:`keylfd.execution.planning`).  When the robot's own
monitoring says "failed" -- the goal judge's progress alarm (its running course score in
its chosen features below the judge's progress threshold) or the judge's end verdict
(:mod:`keylfd.monitoring.judge`) -- the scene is reset as a person would reset it (a new
seeded jitter of the same object pose: the box re-opened, the beans back in the cup) and
the next plan of :func:`keylfd.execution.planning.retry_plans` is tried: the other
planners' complete paths, then keyframes drawn from the action model's state Gaussians
(the paper's "variance on the action model"), so that each try differs.  The robot stops
at the first try the judge accepts.  The physics predicate is read after every try only to
score it; the robot's decision never sees it.

The paper's monitor stays selectable (``threshold_rule="paper"`` or ``"calibrated"``, or an
explicit ``final_threshold``): the 43-D goal model's running log-likelihood against
``progress`` and its end log-likelihood against log tau.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Mapping, Sequence
from typing import Any

import numpy as np

from keylfd.data.demonstration import DemoSet
from keylfd.execution.limits import MotionLimitError
from keylfd.execution.planning import Plan, retry_plans
from keylfd.errors import DataError, InvalidChoiceError
from keylfd.ranges import check_int
from keylfd.monitoring.monitor import GOAL_THRESHOLD, EarlyMonitor, ProgressThreshold
from keylfd.skill import Skill
from keylfd.study.beyond.online import rate
from keylfd.study.beyond.retry_first import first_try
from keylfd.study.crossval.thresholds import json_float
from keylfd.study.seeds import SKILL_CODES, derived_seed
from keylfd.study.trials.monitoring import Execution
from keylfd.study.trials.trial import (ANGULAR_SPEED, V_AVG, learn_skill, plan_quantities, run_trial,
                                      trial_pose, untouched)

#: Seed offsets of this module (Table 3 uses 99 for learning and 100 + k for trial k's scene, early stop 300).
RESET_SEED = 400
PLAN_SEED = 500
#: What tells the retrying robot it is done: the goal judge, or a log tau of the paper's monitor.
THRESHOLD_RULES = ("judge", "paper", "calibrated")


def _nth_plan(t: int, tries: int, plan_seed: int, record: dict):
    """``plan(model, object_pose)``: the t-th plan (0-based) of :func:`retry_plans` for the perceived pose."""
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


def retry_episode(model: Skill, skill: str, pose: int, scene_seeds: Sequence[int],
                  progress: ProgressThreshold | None, threshold: float | None, plan_seed: int, tries: int = 3,
                  first: dict | None = None) -> dict[str, object]:
    """Up to ``tries`` executions of ``skill`` at ``pose``, the t-th in the scene of ``scene_seeds[t]``.

    The robot goes on to the next plan only when its own monitoring says the try failed.  With
    ``threshold=None`` the goal judge decides (``model.judge``): an alarm of its running course
    score against ``progress`` (default the judge's own progress thresholds; none: no early
    stop), or its end verdict.  With a number, the paper's monitor: the goal model's running
    log-likelihood against ``progress`` and its end log-likelihood against ``threshold``.
    Returns a JSON-serialisable dict: ``{"tries": [{try, seed, kind, states, keyframes,
    stopped_at, alarm_at, running, progress, log_likelihood, judged_success, judge, success,
    n_keyframes, quantities}], "success": physics success of the try the robot stopped at,
    "any_success", "n_tries"}``.  ``stopped_at`` is the action keyframe after which the arm
    stopped, ``alarm_at`` the observation index of the alarm (they differ when a keyframe was
    unobservable); ``kind`` is None when the object was not found and nothing was planned;
    ``judge`` the judge's entry (:func:`keylfd.study.trials.monitoring.judge_entry`);
    ``quantities`` the trial's and its plan's (for failure causes).  ``first``: try 1's record
    when it is known without executing (:mod:`keylfd.study.beyond.retry_first`).
    """
    check_int(tries, "tries", 1)
    if len(scene_seeds) < tries:
        raise DataError(f"scene_seeds: expected {tries} seeds (one per try), got {len(scene_seeds)}")
    judge = model.judge if threshold is None else None
    if threshold is None and judge is None:
        raise DataError("retry: the skill has no goal judge; give a log tau (the paper's monitor)")
    watched = progress if progress is not None else None if judge is None else judge.progress
    records: list[dict[str, object]] = [] if first is None else [dict(first)]
    accepted = bool(records and records[0]["judged_success"])  # the robot's own verdict on a known try 1
    for t in range(int(tries) if accepted else len(records), int(tries)):
        record: dict[str, Any] = {"try": t + 1, "seed": int(scene_seeds[t]), "kind": None, "states": [],
                                  "keyframes": [], "alarm_at": None, "running": [], "progress": []}
        watch = None
        if watched is not None:
            end_tau = GOAL_THRESHOLD if threshold is None else threshold
            monitor = EarlyMonitor(model.goal_model, watched, end_tau, judge=judge)
            watch = _watcher(monitor, record)
        try:
            out = run_trial(model, skill, pose, int(scene_seeds[t]),
                            plan=_nth_plan(t, int(tries), plan_seed, record), watch=watch, judge=True)
        except MotionLimitError as err:
            # A plan the arm refuses (a sampled keyframe out of the workspace or too fast to reach):
            # the robot does not move, physics judges the scene as it stands, the next plan is tried.
            success, _, _, q = untouched(skill, pose, int(scene_seeds[t]))
            record.update(stopped_at=None, log_likelihood=None, judged_success=False, judge=None,
                          success=bool(success), n_keyframes=0, refused=str(err),
                          quantities={k: json_float(v) for k, v in {**q, "limits": 0.0}.items()})
            records.append(record)
            continue
        if threshold is None:
            end_ok = bool(out.judge is not None and out.judge["success"])
        else:
            end_ok = math.isfinite(out.log_likelihood) and out.log_likelihood >= threshold
        judged = record["alarm_at"] is None and end_ok
        planned = plan_quantities(model, tuple(record["states"])) if record["states"] else {}
        q = {**out.quantities, **planned}
        record.update(stopped_at=out.stopped_at, log_likelihood=json_float(out.log_likelihood),
                      judged_success=bool(judged), judge=out.judge, success=bool(out.success),
                      n_keyframes=int(out.quantities.get("n_keyframes", 0)),
                      quantities={k: json_float(v) for k, v in q.items()})
        records.append(record)
        if judged:
            break
    return {"tries": records, "success": bool(records[-1]["success"]),
            "any_success": any(bool(r["success"]) for r in records), "n_tries": len(records)}


def retry_batch(teacher: str, teacher_index: int, skill: str, demos: DemoSet, n_trials: int, seed: int,
                restarts: int = 10, tries: int = 3, threshold_rule: str = "judge",
                final_threshold: float | None = None, progress: ProgressThreshold | None = None,
                table3: Sequence[Execution] = ()) -> dict[str, object]:
    """Every Table-3 trial of one teacher's skill as a retry episode (see the module docstring).

    Try 1 of trial k is the Table-3 scene (seed ``derived_seed(seed, teacher_index, code, 100 + k)``)
    with the Table-3 model and plan; try t > 1 a scene reset by a person,
    ``derived_seed(seed, teacher_index, code, 400 + 10 k + t)``.  ``threshold_rule`` "judge" (default):
    the skill's goal judge decides and watches (its own progress thresholds unless ``progress`` is
    given).  "paper" (-500) / "calibrated" (the teacher's inner-CV calibration, computed here) or an
    explicit ``final_threshold``: the paper's monitor, with ``progress`` on the 43-D running score
    (none: no early stop).  ``table3``: the default planner's executions of these scenes (by trial),
    whose try 1 is reused where exact.
    """
    if threshold_rule not in THRESHOLD_RULES:
        raise InvalidChoiceError("threshold rule", threshold_rule, THRESHOLD_RULES)
    if skill not in SKILL_CODES:
        raise InvalidChoiceError("skill", skill, sorted(SKILL_CODES))
    code = SKILL_CODES[skill]
    model = learn_skill(demos, restarts, derived_seed(seed, teacher_index, code, 99))
    if final_threshold is None and threshold_rule == "paper":
        final_threshold = GOAL_THRESHOLD
    elif final_threshold is None and threshold_rule == "calibrated":
        from keylfd.study.crossval.analysis import teacher_calibrations

        final_threshold = teacher_calibrations(demos, "all", skills=[skill], restarts=restarts, seed=seed,
                                               n_jobs=1)[skill][teacher].threshold
    tau = None if final_threshold is None else float(final_threshold)
    if tau is not None and math.isnan(tau):
        raise DataError("final_threshold: expected a number (log tau), got NaN")
    if tau is None and model.judge is None:
        raise DataError(f"retry: {teacher}'s {skill} has no goal judge (fewer than 3 goal demonstrations)")
    watched = progress if progress is not None else None if model.judge is None else model.judge.progress
    episodes = []
    for k in range(int(n_trials)):
        seeds = [derived_seed(seed, teacher_index, code, 100 + k)]
        seeds += [derived_seed(seed, teacher_index, code, RESET_SEED + 10 * k + t)
                  for t in range(2, tries + 1)]
        plan_seed = derived_seed(seed, teacher_index, code, PLAN_SEED + k)
        known = next((e for e in table3 if e.trial == k), None)
        ep = retry_episode(model, skill, trial_pose(k), seeds, watched, tau, plan_seed, tries,
                           first_try(model, known, seeds[0], watched, tau, tries, plan_seed))
        episodes.append({"trial": k, "pose": trial_pose(k), **ep})
    return {"teacher": teacher, "skill": skill, "tries": int(tries),
            "threshold_rule": "fixed" if tau is not None and threshold_rule == "judge" else threshold_rule,
            "threshold": None if tau is None else json_float(tau),
            "progress": None if watched is None else [json_float(v) for v in watched.thresholds],
            "episodes": episodes}


def within_tries(episodes: Sequence[Mapping[str, Any]], k: int) -> float | None:
    """Success had the robot been allowed at most ``k`` tries: the physics of try min(n_tries, k).

    The robot stops at the first try its judge accepts, so an episode cut to k tries ends at the
    same try as the full one when that came within k, else at try k (a prefix of the same tries).
    """
    ok = [bool(ep["tries"][min(int(ep["n_tries"]), k) - 1]["success"]) for ep in episodes]
    return rate(sum(ok), len(ok))


def judge_accuracy(episodes: Sequence[Mapping[str, Any]]) -> dict[str, object]:
    """How right the robot's "accepted" / "failed" was over every try (physics as the truth).

    precision = accepted tries that physics calls successful / accepted tries; recall = accepted /
    successful tries; "rejected_successes" are tries judged failed (alarm or end verdict) that
    physics calls successful -- after an early stop physics sees the stopped execution.
    """
    tries = [t for ep in episodes for t in ep["tries"]]
    acc = [bool(t["success"]) for t in tries if t["judged_success"]]
    good = sum(bool(t["success"]) for t in tries)
    return {"tries": len(tries), "accepted": len(acc), "accepted_successful": int(sum(acc)),
            "precision": rate(sum(acc), len(acc)), "recall": rate(sum(acc), good),
            "rejected_successes": int(good - sum(acc))}


def _retry_group(episodes: list[dict], one_try: list[bool] | None, tries: int) -> dict[str, object]:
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
        "success_within_k": rate(sum(bool(ep["success"]) for ep in episodes), n),
        "success_by_tries": [within_tries(episodes, k) for k in range(1, tries + 1)],
        "judge": judge_accuracy(episodes),
        "any_try_succeeded": rate(sum(bool(ep["any_success"]) for ep in episodes), n),
        "first_try_online": rate(sum(first), n),
        "first_try_run_to_end": rate(sum(first_full), len(first_full)),
        "one_try_table3": None if one_try is None else rate(sum(one_try), len(one_try)),
        "mean_tries": float(np.mean(used)) if used else None,
        "stopped_early": sum(ep["tries"][0]["stopped_at"] is not None for ep in episodes),
        "physics_success_by_plan_kind": {k: {"successes": v[0], "tries": v[1]}
                                         for k, v in sorted(by_kind.items())},
    }


def retry_stats(batches: Iterable[Mapping[str, Any]], table3: Iterable[Execution] = ()) -> dict[str, object]:
    """Success within k tries against one try, per skill and teacher.

    ``one_try_table3`` is the Table-3 result of the same scenes (``table3`` executions, matched by
    teacher, skill and trial): try 1 is the same scene and plan run to the end without early stop.
    ``first_try_online`` is try 1 as executed here (an early stop can change its physical outcome),
    ``first_try_run_to_end`` the same over the episodes whose try 1 was not stopped;
    ``success_by_tries`` the success within 1, 2, ... tries (:func:`within_tries`, up to the
    batches' ``tries``); ``judge`` how right the robot's verdicts were (:func:`judge_accuracy`).
    """
    t3 = {(e.teacher, e.skill, e.trial): e.success for e in table3}
    grouped: dict[str, dict[str, list[dict]]] = {}
    batches = list(batches)
    tries = max((int(b.get("tries") or max((int(ep["n_tries"]) for ep in b["episodes"]), default=1))
                 for b in batches), default=1)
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
            per_teacher[t] = _retry_group(eps, one, tries)
            every.extend(eps)
            every_t3.extend(one or [])
        out[skill] = {"per_teacher": per_teacher,
                      "overall": _retry_group(every, every_t3 if len(every_t3) == len(every) else None,
                                             tries)}
    return out
