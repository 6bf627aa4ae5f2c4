"""Tables 2 and 3, the aggregate analysis, planners and failure causes: rows of strings beside the paper.

One builder feeds the terminal (rich), report.md and report.html, so the three
never disagree.  Ours are given under both threshold rules (τp = the paper's
fixed log τ, τc = calibrated); "paper" columns are the published numbers of the participant
paired with our teacher (:func:`keylfd.study.paper.paper_participants`).
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

from keylfd.study import paper
from keylfd.study.trials.monitoring import CAUSES

Row = tuple[str, ...]
LEGEND = ("τp: the paper's fixed log τ (-500 goal, -1000 action); τc: calibrated from each fold's training "
          "set; paper: the published number of the participant paired with our teacher (layout only; compare "
          "averages).")


@dataclass(frozen=True)
class TextTable:
    title: str
    header: Row
    rows: tuple[Row, ...]


def pct(value: float | None) -> str:
    return "–" if value is None else f"{100 * value:.1f}"


def _paper_pct(value: float | None) -> str:
    return "–" if value is None else f"{value:.1f}"


def _participant(results: Mapping[str, Any], teacher: str) -> int | None:
    return results["meta"].get("paper_participants", {}).get(teacher)


def table2(results: Mapping[str, Any], skill: str, table: str) -> TextTable:
    """Table 2(a) (``table="table2a"``) or 2(b) (``"table2b"``) for one skill."""
    entry = results["skills"][skill][table]
    ps = paper.paper_skill(skill)
    published = (paper.TABLE2A if table == "table2a" else paper.TABLE2B).get(ps or "", {})
    averages = (paper.TABLE2A_AVG if table == "table2a" else paper.TABLE2B_AVG).get(ps or "", {})
    teachers = sorted(set(entry["all"]["per_teacher"]) | set(entry["reduced"]["per_teacher"]))
    rows = []
    for t in teachers:
        row = [t]
        for variant in ("all", "reduced"):
            per = entry[variant]["per_teacher"].get(t, {})
            pid = _participant(results, t)
            row += [pct(per.get("paper")), pct(per.get("calibrated")),
                    _paper_pct(published.get(variant, {}).get(pid) if pid else None)]
        rows.append(tuple(row))
    avg = ["Avg."]
    for variant in ("all", "reduced"):
        a = entry[variant]["average"]
        avg += [pct(a["paper"]), pct(a["calibrated"]), _paper_pct(averages.get(variant))]
    rows.append(tuple(avg))
    name = "Table 2(a) 1-vs-rest" if table == "table2a" else "Table 2(b) within-teacher leave-one-out"
    header = ("teacher", "All τp", "All τc", "All paper", "Red. τp", "Red. τc", "Red. paper")
    return TextTable(f"{name}: {skill} (goal recognition accuracy, %)", header, tuple(rows))


def aggregate_table(results: Mapping[str, Any], skill: str) -> TextTable:
    """Sec. 6.1.1 leave-one-teacher-out: per-teacher accuracy of the goal (All, Reduced) and action models."""
    entry = results["skills"][skill]["aggregate"]
    ps = paper.paper_skill(skill)
    teachers = sorted({t for v in entry.values() for t in v["per_teacher"]})
    rows = []
    for t in teachers:
        row = [t]
        for variant in ("all", "reduced", "action"):
            per = entry[variant]["per_teacher"].get(t, {})
            row += [pct(per.get("paper")), pct(per.get("calibrated"))]
        rows.append(tuple(row))
    avg = ["Avg."]
    for variant in ("all", "reduced", "action"):
        avg += [pct(entry[variant]["average"]["paper"]), pct(entry[variant]["average"]["calibrated"])]
    rows.append(tuple(avg))
    pub = paper.AGGREGATE.get(ps or "")
    if pub:
        rows.append(("Avg. (paper)", _paper_pct(pub["all"]), "", _paper_pct(pub["reduced"]), "",
                     _paper_pct(pub["action"]), ""))
    header = ("teacher", "goal All τp", "goal All τc", "goal Red. τp", "goal Red. τc", "action τp",
              "action τc")
    return TextTable(f"Aggregate leave-one-teacher-out: {skill} (recognition accuracy, %)", header,
                     tuple(rows))


def _pn(row: Mapping[str, Any] | None, a: str, b: str) -> str:
    return "–" if not row else f"{int(row[a])} : {int(row[b])}"


def table3(results: Mapping[str, Any], skill: str) -> TextTable:
    """Table 3 for one skill: execution success and monitoring TP:TN, FP:FN, both rules and the paper."""
    entry = results["skills"][skill]
    ps = paper.paper_skill(skill)
    published = paper.TABLE3.get(ps or "", {})
    execution = entry["execution"]["per_teacher"]
    mon = entry["monitoring"]
    rows = []
    for t in sorted(execution):
        pid = _participant(results, t)
        pub = published.get(pid) if pid else None
        rows.append((t, pct(execution[t]["rate"]), "–" if not pub else f"{pub['execution']:.0f}",
                     _pn(mon["paper"]["per_teacher"].get(t), "tp", "tn"),
                     _pn(mon["paper"]["per_teacher"].get(t), "fp", "fn"),
                     _pn(mon["calibrated"]["per_teacher"].get(t), "tp", "tn"),
                     _pn(mon["calibrated"]["per_teacher"].get(t), "fp", "fn"),
                     _pn(pub, "tp", "tn"), _pn(pub, "fp", "fn")))
    overall = entry["execution"]["overall"]
    pub_all = paper.TABLE3_OVERALL.get(ps or "")
    rows.append(("All", pct(overall["rate"]), "–" if not pub_all else f"{pub_all['execution']:.1f}",
                 f"{pct(mon['paper']['overall']['accuracy'])}%", "",
                 f"{pct(mon['calibrated']['overall']['accuracy'])}%", "",
                 "–" if not pub_all else f"{pub_all['monitoring']:.1f}%", ""))
    header = ("teacher", "exec. %", "exec. paper", "True P:N τp", "False P:N τp", "True P:N τc",
              "False P:N τc", "True P:N paper", "False P:N paper")
    return TextTable(f"Table 3 execution success and monitoring (last row: accuracy): {skill}", header,
                     tuple(rows))


def demonstrations_table(results: Mapping[str, Any], skill: str) -> TextTable | None:
    """Per teacher: finished demonstrations kept and successful, kept although failed, redone; dropped."""
    entry = results["skills"][skill]
    demos = entry.get("demonstrations")
    if not demos or not demos["per_teacher"]:  # results written before outcomes were recorded, or none given
        return None
    dropped: dict[str, int] = {}
    for d in entry["dropped"]:
        dropped[d["teacher"]] = dropped.get(d["teacher"], 0) + 1
    keys = ("successful", "failed_kept", "redone")
    rows = [(t, *(str(per[k]) for k in keys), str(dropped.get(t, 0)))
            for t, per in sorted(demos["per_teacher"].items())]
    rows.append(("All", *(str(demos[k]) for k in keys), str(len(entry["dropped"]))))
    header = ("teacher", "successful", "failed, kept", "redone", "dropped")
    return TextTable(f"Demonstrations by physics outcome: {skill} (redone: the teacher saw it fail; "
                     "dropped: a keyframe unusable)", header, tuple(rows))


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
    return TextTable(f"Why executions failed ({planner}; first cause by precedence): {skill}",
                     ("teacher", *used), tuple(rows))


#: The stages of ``failure_causes_beyond`` (:func:`keylfd.study.trials.planner_results.beyond_causes`).
BEYOND_STAGES = (("one_try", "one try"), ("retry", "after retry"), ("practice", "after practice"))


def beyond_cause_table(results: Mapping[str, Any], skill: str) -> TextTable | None:
    """Failed executions per cause (rows) after one try, after retry and after practice (columns)."""
    stages = results["skills"][skill].get("failure_causes_beyond")
    if not stages:
        return None
    names = [(k, label) for k, label in BEYOND_STAGES if k in stages]
    used = [c for c in CAUSES if any(c in stages[k]["overall"] for k, _ in names)]
    rows = [(c, *(str(stages[k]["overall"].get(c, 0)) for k, _ in names)) for c in used]
    rows.append(("All", *(str(sum(stages[k]["overall"].values())) for k, _ in names)))
    return TextTable(f"Failures by cause on Table 3's scenes (default planner): which causes retry and "
                     f"practice remove: {skill}", ("cause", *(label for _, label in names)), tuple(rows))


def planner_tables(results: Mapping[str, Any], skill: str) -> list[TextTable]:
    """The planner table, the cause tables of Alg. 1 and the default planner, and the beyond causes."""
    entry = results["skills"][skill]
    names = dict.fromkeys(["alg1", entry.get("default_planner", "alg1")])
    found = [planner_table(results, skill)] + [cause_text_table(results, skill, n) for n in names]
    found.append(beyond_cause_table(results, skill))
    return [t for t in found if t is not None]


def all_tables(results: Mapping[str, Any]) -> list[TextTable]:
    out = []
    for skill in results["skills"]:
        demos = demonstrations_table(results, skill)
        out += [aggregate_table(results, skill), table2(results, skill, "table2a"),
                table2(results, skill, "table2b"), table3(results, skill), *planner_tables(results, skill)]
        out += [demos] if demos else []
    return out


def print_tables(results: Mapping[str, Any], console=None) -> None:
    """Print the aggregate analysis and Tables 2 and 3 with rich, beside the paper's numbers."""
    from rich.console import Console
    from rich.table import Table

    console = console or Console()
    for t in all_tables(results):
        table = Table(title=t.title, title_justify="left")
        for k, h in enumerate(t.header):
            table.add_column(h, justify="left" if k == 0 else "right", style="dim" if "paper" in h else None)
        for r in t.rows:
            table.add_row(*r)
        console.print(table)
    console.print(LEGEND)
