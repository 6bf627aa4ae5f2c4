"""Self-improvement statistics: success before/after, executions spent, the goal model's precision.

Input: the JSON records of :func:`keylfd.study.beyond.improve.improvement_batch`, one per teacher x skill.
"""

from __future__ import annotations

from collections.abc import Sequence

from keylfd.errors import DataError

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
