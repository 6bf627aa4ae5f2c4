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
from keylfd.errors import DataError, KeylfdError
from keylfd.execution.planning import DEFAULT_PLANNER
from keylfd.skill import Skill
from keylfd.study.beyond.improve import FRESH_SEED, TRIAL_SEED, ImprovementResult, improve_skill
from keylfd.study.crossval.thresholds import json_float
from keylfd.study.seeds import SKILL_CODES, derived_seed
from keylfd.study.trials.trial import learn_skill, plan_default, plan_quantities, run_trial, trial_pose


def audit(result: ImprovementResult) -> dict[int, bool]:
    """Physics verdict on every practice execution that ran, read on the World it left (after practice only).

    Keyed by the execution's index.  An execution whose plan never ran (unplannable, unreachable)
    moved nothing: it is left out (the report counts it as a failure the judge rejected).
    """
    return {p.index: bool(p.outcome.final_world.outcome().success) for p in result.practice
            if p.outcome.final_world is not None and p.outcome.quantities.get("executed")}


def judge_counts(practice: Sequence, truth: dict[int, bool]) -> dict:
    """The judge's verdicts on practice executions against physics: precision and recall of "accepted"."""
    acc = [truth.get(p.index, False) for p in practice if p.judged]
    good = sum(truth.get(p.index, False) for p in practice)
    return {"executions": len(practice), "accepted": len(acc), "accepted_successful": int(sum(acc)),
            "successes": int(good), "precision": sum(acc) / len(acc) if acc else None,
            "recall": sum(acc) / good if good else None}


def _trials(model: Skill, skill: str, teacher_index: int, seed: int, n: int, offset: int) -> list[dict]:
    """The default plan of ``model`` on n scenes; each row keeps its quantities (for failure causes)."""
    code = SKILL_CODES[skill]
    try:
        planned = plan_quantities(model, model.state_path(planner=DEFAULT_PLANNER).states)
    except KeylfdError:
        planned = {}
    rows = []
    for k in range(n):
        t = run_trial(model, skill, trial_pose(k), derived_seed(seed, teacher_index, code, offset + k),
                      plan=plan_default, judge=True)
        rows.append({"trial": k, "pose": trial_pose(k), "success": bool(t.success),
                     "log_likelihood": json_float(t.log_likelihood),
                     "quantities": {key: json_float(v) for key, v in {**t.quantities, **planned}.items()}})
    return rows


def _share(rows: Sequence[dict]) -> float | None:
    return sum(bool(r["success"]) for r in rows) / len(rows) if rows else None


def improvement_batch(teacher: str, teacher_index: int, skill: str, demos: DemoSet, n_trials: int, seed: int,
                      restarts: int = 10, rounds: int = 3, per_round: int = 6,
                      threshold: str | float = "judge", n_fresh: int = 0, scale: float = 1.0, weight: int = 2,
                      keep_best: int = 2, before: Sequence[dict] | None = None) -> dict:
    """Learn as the Table-3 trials do, improve, audit, evaluate; a JSON-serialisable record.

    ``before``: the Table-3 trials' rows (trial, pose, success, log_likelihood) when the caller has
    them already; otherwise they are executed again (same model, same scenes: the same outcomes).

    Keys: teacher, skill, threshold (log tau; None for the judge), rounds (per round: spent, kept,
    kept_successful, precision of the kept, judge (:func:`judge_counts` on the round's practice),
    n_states, success: the default plan's success on the Table-3 scenes after the round), spent,
    kept, precision (None when nothing was kept), judge (over all practice), before / after /
    by_round (per Table-3 trial: trial, pose, success, log_likelihood, cause), fresh_before /
    fresh_after (the same on ``n_fresh`` new scenes), seconds.
    """
    t0 = time.perf_counter()
    code = SKILL_CODES[skill]
    model = learn_skill(demos, restarts, derived_seed(seed, teacher_index, code, 99))
    res = improve_skill(model, skill, demos, teacher_index, seed, rounds, per_round, threshold, restarts,
                        scale, weight, keep_best)
    # Everything below reads the predicate: the improvement is over.
    truth = audit(res)
    first = [dict(r) for r in before] if before is not None else \
        _trials(model, skill, teacher_index, seed, n_trials, TRIAL_SEED)
    # The default plan on the Table-3 scenes after each round; a round that kept nothing left the skill
    # as it was, and the same skill on the same scenes gives the same executions.
    evaluated: list[list[dict]] = []
    for r, current in enumerate(res.by_round):
        previous = model if r == 0 else res.by_round[r - 1]
        evaluated.append((first if r == 0 else evaluated[-1]) if current is previous else
                         _trials(current, skill, teacher_index, seed, n_trials, TRIAL_SEED))
    per_round_rows = []
    for r in range(rounds):
        ps = [p for p in res.practice if p.round == r]
        good = [truth.get(p.index, False) for p in ps if p.kept]
        per_round_rows.append({"round": r, "spent": len(ps), "kept": len(good),
                               "kept_successful": int(sum(good)),
                               "precision": sum(good) / len(good) if good else None,
                               "judge": judge_counts(ps, truth), "n_states": res.n_states[r + 1],
                               "success": _share(evaluated[r])})
    good = [truth.get(p.index, False) for p in res.practice if p.kept]
    out = {
        "teacher": teacher, "skill": skill, "threshold": None if res.threshold is None
        else json_float(res.threshold),
        "settings": {"rounds": rounds, "per_round": per_round,
                     "threshold_rule": threshold if isinstance(threshold, str) else "fixed", "scale": scale,
                     "weight": weight, "keep_best": keep_best, "restarts": restarts},
        "rounds": per_round_rows, "spent": res.spent, "kept": len(good), "kept_successful": int(sum(good)),
        "precision": sum(good) / len(good) if good else None, "judge": judge_counts(res.practice, truth),
        "practice": [{"round": p.round, "index": p.index, "pose": p.pose, "kept": p.kept, "why": p.why,
                      "log_likelihood": json_float(p.log_likelihood), "judged": p.judged,
                      "margin": None if p.margin is None else json_float(p.margin),
                      "success": truth.get(p.index)} for p in res.practice],
        "n_states": res.n_states, "improve_seconds": res.seconds,
        "before": first, "by_round": evaluated, "after": evaluated[-1] if evaluated else first,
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
               precision=good / kept if kept else None,
               judge=_pooled([b["judge"] for b in batches if "judge" in b]))
    n_rounds = max((len(b.get("by_round", [])) for b in batches), default=0)
    out["by_round"] = []
    for r in range(n_rounds):
        rows = [t for b in batches if len(b.get("by_round", [])) > r for t in b["by_round"][r]]
        out["by_round"].append({"round": r, "success": _share(rows), "trials": len(rows),
                                "judge": _pooled([b["rounds"][r]["judge"] for b in batches
                                                  if len(b["rounds"]) > r and "judge" in b["rounds"][r]])})
    return out


def _pooled(counts: Sequence[dict]) -> dict:
    """:func:`judge_counts` blocks added up (precision and recall of the pooled counts)."""
    keys = ("executions", "accepted", "accepted_successful", "successes")
    total = {k: int(sum(c[k] for c in counts)) for k in keys}
    hits = total["accepted_successful"]
    return {**total, "precision": hits / total["accepted"] if total["accepted"] else None,
            "recall": hits / total["successes"] if total["successes"] else None}


def improvement_stats(batches: Sequence[dict]) -> dict:
    """Per skill, per teacher (within skill) and overall: success before/after, executions spent, precision.

    Returns a JSON-serialisable dict: ``{"overall": {...}, "skills": {skill: {"overall": {...},
    "teachers": {teacher: {...}}}}, "teachers": {teacher: {...} over their skills}, "settings": ...}``;
    each block has before/after (and fresh_before/fresh_after) {successes, trials, rate}, spent, kept,
    kept_successful, precision (of the kept), judge (the judge's precision and recall on all practice
    executions, :func:`judge_counts` pooled), by_round (per round: the default plan's success on the
    Table-3 scenes after it, and the judge's counts on that round's practice); rates are fractions
    (None for no trials).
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
