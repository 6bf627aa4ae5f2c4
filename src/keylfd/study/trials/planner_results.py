"""Table 3's execution success with every planner, and why each execution failed, into the results dict.

Adds to ``results["skills"][skill]``:

- ``execution_by_planner.<name>``: ``{"per_teacher": {t: {successes, trials, rate}}, "overall": {...},
  "executions": [Execution.as_dict() + failure_cause, failure_causes]}`` for every planner of
  :data:`keylfd.execution.planning.PLANNERS` (``alg1`` is the paper's Table 3, the same scenes as
  ``execution``);
- ``execution_planner.<name>``: the overall rate of each planner (a fraction; for the summary block);
- ``default_planner``: the planner the library (and the study's retry and self-improvement) use;
- ``failure_causes.<name>``: counts of failure causes per teacher and overall
(:mod:`keylfd.study.trials.causes`);
- ``failure_cause`` and ``failure_causes`` on every entry of ``executions`` (Table 3, Alg. 1);
- with ``--improve``, ``planned_beyond``: retry and self-improvement figures, and
  ``failure_causes_beyond``: the causes left after one try, retry and practice (:func:`add_beyond_figures`).
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping, MutableMapping
from typing import Any

from keylfd.execution.planning import DEFAULT_PLANNER
from keylfd.study.trials.causes import add_causes
from keylfd.study.trials.monitoring import Execution, _execution, cause_table
from keylfd.study.trials.trial import TrialBatch


def planner_block(executions: list[Execution]) -> dict[str, Any]:
    """Execution success per teacher and overall, with the executions and their failure causes."""
    teachers = sorted({e.teacher for e in executions})
    rows = [e.as_dict() for e in sorted(executions, key=lambda e: (e.teacher, e.trial))]
    if rows:
        add_causes(rows, rows[0]["skill"])
    return {"per_teacher": {t: _execution([e for e in executions if e.teacher == t]) for t in teachers},
            "overall": _execution(executions), "executions": rows}


def add_planner_results(results: MutableMapping[str, Any], batches: Iterable[TrialBatch]) -> None:
    """Add the blocks of the module docstring to ``results`` in place."""
    grouped: dict[str, dict[str, list[Execution]]] = {}
    for b in batches:
        for name, execs in b.by_planner.items():
            grouped.setdefault(b.skill, {}).setdefault(name, []).extend(execs)
    for skill, by_name in grouped.items():
        entry = results["skills"].get(skill)
        if entry is None:
            continue
        blocks = {name: planner_block(execs) for name, execs in by_name.items()}
        entry["execution_by_planner"] = blocks
        entry["execution_planner"] = {name: b["overall"]["rate"] for name, b in blocks.items()}
        entry["default_planner"] = DEFAULT_PLANNER
        entry["failure_causes"] = {name: cause_table(b["executions"]) for name, b in blocks.items()}
        add_causes(entry["executions"], skill)


def beyond_causes(results: Mapping[str, Any], skill: str) -> dict[str, Any] | None:
    """Failure causes of the default plan's one try, of the try retry stopped at, and after practice.

    ``{"one_try", "retry", "practice"}``, each a :func:`~keylfd.study.trials.monitoring.cause_table`
    over the Table-3 scenes: the default planner's execution (one try), the try each retry episode
    ended with, and the improved skill's default plan (``improvement_batches`` ``after``).  A stage
    without its rows (no ``quantities`` recorded) is left out.  None without ``results["beyond"]``.
    """
    beyond = results.get("beyond")
    entry = results["skills"][skill]
    if not beyond:
        return None
    stages: dict[str, list[dict[str, Any]]] = {}
    one = entry.get("execution_by_planner", {}).get(DEFAULT_PLANNER, {}).get("executions")
    if one is not None:
        stages["one_try"] = [dict(e) for e in one]
    mine = [b for b in beyond.get("retry_episodes", []) if b["skill"] == skill]
    stages["retry"] = [{"teacher": b["teacher"], "success": ep["tries"][-1]["success"],
                        "quantities": ep["tries"][-1].get("quantities", {})}
                       for b in mine for ep in b["episodes"]]
    practised = [b for b in beyond.get("improvement_batches", []) if b["skill"] == skill]
    stages["practice"] = [{"teacher": b["teacher"], "success": r["success"],
                           "quantities": r.get("quantities", {})} for b in practised for r in b["after"]]
    out = {}
    for name, rows in stages.items():
        if rows and all(r.get("quantities") for r in rows):
            add_causes(rows, skill)
            out[name] = cause_table(rows)
    return out


def add_beyond_figures(results: MutableMapping[str, Any]) -> None:
    """``skills.<skill>.planned_beyond`` from ``results["beyond"]`` (``keylfd study --improve``), in place.

    ``{"planner": the default planner retry and self-improvement start from, "tries": k,
    "retry": success within k tries (the try the robot's own judge stopped at; a fraction),
    "retry_by_tries": success within 1, 2, ..., k tries, "retry_judge": the judge's precision and
    recall over every try, "improvement": {"before", "after"}: the default planner's success on
    Table 3's scenes before and after self-improvement (fractions), "improvement_by_round": per
    round the default plan's success after it and the judge's precision / recall on its practice}``;
    and ``skills.<skill>.failure_causes_beyond`` (:func:`beyond_causes`).
    """
    beyond = results.get("beyond") or {}
    for skill, entry in results["skills"].items():
        retry = beyond.get("retry", {}).get(skill, {}).get("overall", {})
        imp = beyond.get("improvement", {}).get("skills", {}).get(skill, {}).get("overall", {})
        if not retry and not imp:
            continue
        entry["planned_beyond"] = {
            "planner": DEFAULT_PLANNER, "tries": beyond.get("settings", {}).get("tries"),
            "retry": retry.get("success_within_k"), "retry_by_tries": retry.get("success_by_tries"),
            "retry_judge": retry.get("judge"),
            "improvement": {"before": imp.get("before", {}).get("rate"),
                            "after": imp.get("after", {}).get("rate")},
            "improvement_by_round": imp.get("by_round"), "improvement_judge": imp.get("judge"),
        }
        causes = beyond_causes(results, skill)
        if causes:
            entry["failure_causes_beyond"] = causes
