"""Self-improvement as an experiment of the study: one record per teacher x skill, and statistics over them.

:func:`improvement_batch` learns the skill as the Table-3 trials do, improves it
(:func:`keylfd.study.beyond.improve.improve_skill`), audits what the judge kept and evaluates the
skill before and after on the Table-3 scenes; :func:`improvement_stats` summarises the records.
The physics predicate is read here only, after the improvement is over.
"""

from __future__ import annotations

import time
from collections.abc import Sequence

from keylfd.data.demonstration import DemoSet
from keylfd.errors import DataError
from keylfd.skill import Skill
from keylfd.study.beyond.improve import (FRESH_SEED, TRIAL_SEED, ImprovementResult, ReplayPlanner,
                                         improve_skill)
from keylfd.study.crossval.thresholds import json_float
from keylfd.study.seeds import SKILL_CODES, derived_seed
from keylfd.study.trials.trial import learn_skill, plan_default, run_trial, trial_pose


def audit(result: ImprovementResult, model: Skill, skill: str) -> list[bool]:
    """Physics verdict on every kept execution, by a deterministic replay (after improvement only)."""
    out = []
    for p in result.practice:
        if p.kept:
            t = run_trial(model, skill, p.pose, p.seed, plan=ReplayPlanner(p.outcome.trajectory), judge=True)
            out.append(bool(t.success))
    return out


def _trials(model: Skill, skill: str, teacher_index: int, seed: int, n: int, offset: int) -> list[dict]:
    code = SKILL_CODES[skill]
    rows = []
    for k in range(n):
        t = run_trial(model, skill, trial_pose(k), derived_seed(seed, teacher_index, code, offset + k),
                      plan=plan_default, judge=True)
        rows.append({"trial": k, "pose": trial_pose(k), "success": bool(t.success),
                     "log_likelihood": json_float(t.log_likelihood)})
    return rows


def improvement_batch(teacher: str, teacher_index: int, skill: str, demos: DemoSet, n_trials: int, seed: int,
                      restarts: int = 10, rounds: int = 3, per_round: int = 6,
                      threshold: str | float = "paper", n_fresh: int = 0, scale: float = 1.0, weight: int = 2,
                      keep_best: int = 2, before: Sequence[dict] | None = None) -> dict:
    """Learn as the Table-3 trials do, improve, audit, evaluate; a JSON-serialisable record.

    ``before``: the Table-3 trials' rows (trial, pose, success, log_likelihood) when the caller has
    them already; otherwise they are executed again (same model, same scenes: the same outcomes).

    Keys: teacher, skill, threshold (log tau), rounds (per round: spent, kept, precision, n_states),
    spent, kept, precision (None when nothing was kept), before / after (per Table-3 trial: trial, pose,
    success, log_likelihood), fresh_before / fresh_after (the same on ``n_fresh`` new scenes), seconds.
    """
    t0 = time.perf_counter()
    code = SKILL_CODES[skill]
    model = learn_skill(demos, restarts, derived_seed(seed, teacher_index, code, 99))
    res = improve_skill(model, skill, demos, teacher_index, seed, rounds, per_round, threshold, restarts,
                        scale, weight, keep_best)
    # Everything below reads the predicate: the improvement is over.
    truth = iter(audit(res, model, skill))
    verdicts = {p.index: next(truth) for p in res.practice if p.kept}
    per_round_rows = []
    for r in range(rounds):
        ps = [p for p in res.practice if p.round == r]
        good = [verdicts[p.index] for p in ps if p.kept]
        per_round_rows.append({"round": r, "spent": len(ps), "kept": len(good),
                               "kept_successful": int(sum(good)),
                               "precision": sum(good) / len(good) if good else None,
                               "n_states": res.n_states[r + 1]})
    good = list(verdicts.values())
    out = {
        "teacher": teacher, "skill": skill, "threshold": json_float(res.threshold),
        "settings": {"rounds": rounds, "per_round": per_round,
                     "threshold_rule": threshold if isinstance(threshold, str) else "fixed", "scale": scale,
                     "weight": weight, "keep_best": keep_best, "restarts": restarts},
        "rounds": per_round_rows, "spent": res.spent, "kept": len(good), "kept_successful": int(sum(good)),
        "precision": sum(good) / len(good) if good else None,
        "practice": [{"round": p.round, "index": p.index, "pose": p.pose, "kept": p.kept, "why": p.why,
                      "log_likelihood": json_float(p.log_likelihood),
                      "success": verdicts.get(p.index)} for p in res.practice],
        "n_states": res.n_states, "improve_seconds": res.seconds,
        "before": [dict(r) for r in before] if before is not None else
        _trials(model, skill, teacher_index, seed, n_trials, TRIAL_SEED),
        # Nothing kept: the same model on the same scenes gives the same executions as before.
        "after": [dict(r) for r in before] if before is not None and not res.kept else
        _trials(res.skill, skill, teacher_index, seed, n_trials, TRIAL_SEED),
    }
    if n_fresh:
        out["fresh_before"] = _trials(model, skill, teacher_index, seed, n_fresh, FRESH_SEED)
        out["fresh_after"] = _trials(res.skill, skill, teacher_index, seed, n_fresh, FRESH_SEED)
    out["seconds"] = time.perf_counter() - t0
    return out


#: Trial sets of a batch: Table-3 scenes, and the fresh ones when the batch has them.
TRIAL_SETS = (("before", "after"), ("fresh_before", "fresh_after"))


def _rate(rows: Sequence[dict]) -> tuple[int, int]:
    return int(sum(bool(r["success"]) for r in rows)), len(rows)


def _summary(batches: Sequence[dict]) -> dict:
    out: dict = {"n_batches": len(batches)}
    for b_key, a_key in TRIAL_SETS:
        if all(b_key in b for b in batches) and batches:
            sb, nb = map(sum, zip(*(_rate(b[b_key]) for b in batches)))
            sa, na = map(sum, zip(*(_rate(b[a_key]) for b in batches)))
            out[b_key] = {"successes": sb, "trials": nb, "rate": sb / nb if nb else None}
            out[a_key] = {"successes": sa, "trials": na, "rate": sa / na if na else None}
    kept = sum(b["kept"] for b in batches)
    good = sum(b["kept_successful"] for b in batches)
    out.update(spent=int(sum(b["spent"] for b in batches)), kept=int(kept), kept_successful=int(good),
               precision=good / kept if kept else None)
    return out


def improvement_stats(batches: Sequence[dict]) -> dict:
    """Per skill, per teacher (within skill) and overall: success before/after, executions spent, precision.

    Returns a JSON-serialisable dict: ``{"overall": {...}, "skills": {skill: {"overall": {...},
    "teachers": {teacher: {...}}}}, "teachers": {teacher: {...} over their skills}, "settings": ...}``;
    each block has before/after (and fresh_before/fresh_after) {successes, trials, rate}, spent, kept,
    kept_successful, precision; rates are fractions (None for no trials).
    """
    if not batches:
        raise DataError("improvement_stats: no batches")
    skills: dict = {}
    for skill in sorted({b["skill"] for b in batches}):
        mine = [b for b in batches if b["skill"] == skill]
        skills[skill] = {"overall": _summary(mine),
                         "teachers": {b["teacher"]: {**_summary([b]), "threshold": b["threshold"],
                                                     "rounds": b["rounds"]} for b in mine}}
    per_teacher = {t: _summary([b for b in batches if b["teacher"] == t])
                   for t in dict.fromkeys(b["teacher"] for b in batches)}
    return {"overall": _summary(batches), "skills": skills, "teachers": per_teacher,
            "settings": batches[0].get("settings", {})}
