"""Self-improvement in the report: the section and the before/after plot.

Input: the statistics of :func:`keylfd.study.beyond.improve_trials.improvement_stats`
(``results["beyond"]["improvement"]``).
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np


def _pct(block: dict | None) -> str:
    if not block or block.get("rate") is None:
        return "-"
    return f"{100 * block['rate']:.1f}% ({block['successes']}/{block['trials']})"


def _prec(s: dict) -> str:
    if s["precision"] is None:
        return "-"
    return f"{100 * s['precision']:.0f}% ({s['kept_successful']}/{s['kept']})"


def markdown(stats: dict) -> str:
    """The report section: per skill and teacher, success before/after, executions spent, kept, precision."""
    st = stats.get("settings", {})
    rule = st.get("threshold_rule", "?")
    by = "the goal judge accepts (the largest judge margins)" if rule == "judge" else \
        f"log tau rule `{rule}` accepts (the highest goal log-likelihoods)"
    lines = ["## Self-improvement (the goal judge as the objective)", "",
             f"Settings: {st.get('rounds', '?')} rounds x {st.get('per_round', '?')} practice executions "
             f"drawn from the action model; kept: at most {st.get('keep_best', '?')} per round that {by}, "
             f"each kept execution weighted x{st.get('weight', '?')} in the refit. The physics predicate "
             "is read only after practice: for the evaluation trials and to audit every practice execution "
             "on the world it left (precision = kept executions the physics calls successful; judge "
             "precision / recall = of the practice executions the judge accepted, those physics calls "
             "successful / of the successful ones, those the judge accepted).", ""]
    fresh = "fresh_before" in stats["overall"]
    head = "| skill | teacher | before | after |" + (" fresh before | fresh after |" if fresh else "") + \
        " spent | kept | precision |"
    lines += [head, "|" + "---|" * (head.count("|") - 1)]
    for skill, block in stats["skills"].items():
        for name, s in [*block["teachers"].items(), ("all", block["overall"])]:
            row = f"| {skill} | {name} | {_pct(s.get('before'))} | {_pct(s.get('after'))} |"
            if fresh:
                row += f" {_pct(s.get('fresh_before'))} | {_pct(s.get('fresh_after'))} |"
            lines.append(row + f" {s['spent']} | {s['kept']} | {_prec(s)} |")
    o = stats["overall"]
    lines += ["", f"Average execution success: {_pct(o.get('before'))} before, {_pct(o.get('after'))} after "
              f"self-improvement (paper's action models: 66.25% without it); {o['spent']} practice "
              f"executions, precision on the kept ones {_prec(o)}.", ""]
    lines += _rounds_table(stats)
    return "\n".join(lines)


def _share(value: float | None) -> str:
    return "-" if value is None else f"{100 * value:.0f}%"


def _rounds_table(stats: dict) -> list[str]:
    """Per skill and round: the default plan's success after the round, the judge's precision and recall."""
    lines = ["Per round (round 0: after the first practice round; *before*: Table 3, default planner):", "",
             "| skill | round | success after | judge precision | judge recall | accepted / practice |",
             "|---|---|---|---|---|---|"]
    for skill, block in stats["skills"].items():
        o = block["overall"]
        lines.append(f"| {skill} | before | {_pct(o.get('before'))} | | | |")
        for r in o.get("by_round", []):
            j = r["judge"]
            hits = "" if r["success"] is None else f" ({round(r['success'] * r['trials'])}/{r['trials']})"
            lines.append(f"| {skill} | {r['round']} | {_share(r['success'])}{hits} | "
                         f"{_share(j['precision'])} | "
                         f"{_share(j['recall'])} | {j['accepted']} / {j['executions']} |")
    return lines + [""]


def plot_before_after(stats: dict, path: str | os.PathLike) -> Path:
    """Per skill, per teacher bars of execution success before and after self-improvement (PNG)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    skills = list(stats["skills"])
    fig, axes = plt.subplots(1, len(skills), figsize=(5 * len(skills), 3.5), squeeze=False)
    for ax, skill in zip(axes[0], skills):
        teachers = stats["skills"][skill]["teachers"]
        names = list(teachers)
        x = np.arange(len(names))
        for off, key, label in ((-0.2, "before", "before"), (0.2, "after", "after")):
            ax.bar(x + off, [100 * (teachers[n][key]["rate"] or 0.0) for n in names], 0.4, label=label)
        ax.set_xticks(x, names)
        ax.set_ylim(0, 120)
        ax.set_ylabel("execution success (%)")
        ax.set_title(skill)
        ax.legend(loc="upper center", ncols=2, frameon=False)
    fig.tight_layout()
    path = Path(path)
    fig.savefig(path, dpi=100)
    plt.close(fig)
    return path
