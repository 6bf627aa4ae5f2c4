"""Report tables of the planners: execution success per planner and teacher, and why executions failed."""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

from keylfd.study.causes import CAUSES
from keylfd.study.report_tables import TextTable, pct


def planner_table(results: Mapping[str, Any], skill: str) -> TextTable | None:
    """Execution success (%) of every planner on Table 3's scenes, per teacher (None without the block)."""
    blocks = results["skills"][skill].get("execution_by_planner")
    if not blocks:
        return None
    names = list(blocks)
    teachers = sorted({t for b in blocks.values() for t in b["per_teacher"]})
    rows = [(t, *(pct(blocks[n]["per_teacher"].get(t, {}).get("rate")) for n in names)) for t in teachers]
    rows.append(("All", *(pct(blocks[n]["overall"]["rate"]) for n in names)))
    default = results["skills"][skill].get("default_planner")
    header = ("teacher", *(f"{n} (default)" if n == default else n for n in names))
    return TextTable(f"Table 3 execution success (%) by planner (alg1 = the paper's Alg. 1): {skill}", header,
                     tuple(rows))


def cause_text_table(results: Mapping[str, Any], skill: str, planner: str) -> TextTable | None:
    """Failed executions per cause (columns) and teacher (rows) of one planner (None without the block)."""
    table = results["skills"][skill].get("failure_causes", {}).get(planner)
    if table is None:
        return None
    used = [c for c in CAUSES if c in table["overall"]]
    rows = [(t, *(str(per.get(c, 0)) for c in used)) for t, per in table["per_teacher"].items()]
    rows.append(("All", *(str(table["overall"][c]) for c in used)))
    return TextTable(f"Why executions failed ({planner}; first cause by precedence): {skill}", ("teacher", *used),
                     tuple(rows))


def planner_tables(results: Mapping[str, Any], skill: str) -> list[TextTable]:
    """The planner table and the cause tables of Alg. 1 and the default planner, where present."""
    entry = results["skills"][skill]
    names = dict.fromkeys(["alg1", entry.get("default_planner", "alg1")])
    found = [planner_table(results, skill)] + [cause_text_table(results, skill, n) for n in names]
    return [t for t in found if t is not None]
