"""The monitoring benchmark in the report: one line per skill and a figure.

The figure (``benchmark.png``) has two rows per skill: the per-teacher ROC AUC of
the goal judge's margin and of the paper monitor's log-likelihood (success against
failure, 0.5 = chance), and the judge's margin of every benchmark execution under
every teacher's judge, successes and failures apart (>= 0: accepted).
"""

from __future__ import annotations

import os
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np

from keylfd.study.report.plots import RULE_STYLES, _empty, _save, plt

FIGURE = "benchmark.png"
CAPTION = ("Monitoring benchmark: per-teacher ROC AUC of the goal judge and of the paper's monitor (top), "
           "and the judge's margin on the benchmark's expert and failure executions, labelled by physics "
           "(bottom; accepted above 0).")


def has_benchmark(results: Mapping[str, Any]) -> bool:
    return any("monitoring_benchmark" in e for e in results["skills"].values())


def benchmark_lines(results: Mapping[str, Any]) -> list[str]:
    """One sentence per skill: counts, median AUCs of the judge and of the paper's monitor, accuracies."""
    out = []
    for skill, entry in results["skills"].items():
        b = entry.get("monitoring_benchmark")
        if b is None:
            continue
        aucs = ", ".join(f"{t} {_auc(v['auc'])} (paper {_auc(v['paper_monitor']['auc'])})"
                         for t, v in b["per_teacher"].items())
        variants = ", ".join(f"{v} {c['successes']}/{c['executions']}" for v, c in b["per_variant"].items())
        acc = b["accuracy"]
        out.append(f"{skill}: {b['n_executions']} executions ({b['n_success']} successes, {b['n_failure']} "
                   f"failures by physics; successes per variant: {variants}); median per-teacher AUC of the "
                   f"goal judge {_auc(b['median_auc'])}, of the paper's monitor "
                   f"{_auc(b['paper_monitor']['median_auc'])} ({aucs}); accuracy {_pct(acc['calibrated'])} "
                   f"(judge) / {_pct(acc['paper'])} (paper's monitor, τp).")
    return out


def _auc(v: float | None) -> str:
    return "n/a" if v is None else f"{v:.2f}"


def _pct(v: float | None) -> str:
    return "n/a" if v is None else f"{100 * v:.1f} %"


def plot_benchmark(results: Mapping[str, Any], path: str | os.PathLike) -> Path:
    """Per-teacher AUC bars (judge, paper) and the judge's margin strip, one column per skill."""
    skills = [s for s, e in results["skills"].items() if "monitoring_benchmark" in e]
    fig, axes = plt.subplots(2, max(1, len(skills)), figsize=(5.5 * max(1, len(skills)), 7), squeeze=False)
    if not skills:
        _empty(axes[0][0], "no monitoring benchmark")
        _empty(axes[1][0], "")
    for col, skill in enumerate(skills):
        b = results["skills"][skill]["monitoring_benchmark"]
        names = list(b["per_teacher"])
        ax = axes[0][col]
        for offset, colour, label, aucs in (
                (-0.2, RULE_STYLES["calibrated"][0], "goal judge",
                 [b["per_teacher"][t]["auc"] for t in names]),
                (0.2, RULE_STYLES["paper"][0], "paper's monitor",
                 [b["per_teacher"][t]["paper_monitor"]["auc"] for t in names])):
            ax.bar(np.arange(len(names)) + offset, [np.nan if a is None else a for a in aucs], width=0.4,
                   color=colour, label=label)
        ax.axhline(0.5, color="grey", linestyle=":", label="chance")
        ax.axhline(0.95, color="#e76f51", linestyle="--", label="target 0.95")
        ax.set_ylim(0, 1.02)
        ax.set_xticks(range(len(names)), names)
        ax.set_ylabel("ROC AUC")
        ax.set_title(f"{skill}: benchmark AUC per teacher (judge median {_auc(b['median_auc'])})")
        ax.legend(fontsize=7)
        ax = axes[1][col]
        values = [v for e in b["executions"] for v in e.get("judge_margin", {}).values() if v is not None]
        floor = (min(values) if values else -1.0) * 1.5 - 1.0  # where -inf (never observed) is drawn
        rng = np.random.default_rng(0)  # jitter only, fixed for reproducible figures
        for ok, marker, colour, label in ((True, "o", "#2a9d8f", "physics success"),
                                          (False, "x", "#e63946", "physics failure")):
            pts = [(k + (-0.18 if ok else 0.18) + rng.uniform(-0.08, 0.08), floor if v is None else v)
                   for e in b["executions"] if e["success"] == ok
                   for k, v in ((names.index(t), v) for t, v in e.get("judge_margin", {}).items())]
            if pts:
                x, y = zip(*pts)
                ax.scatter(x, y, marker=marker, color=colour, label=label, s=14, zorder=3)
        ax.axhline(0.0, color=RULE_STYLES["calibrated"][0], linestyle=RULE_STYLES["calibrated"][1],
                   label="judge accepts above")
        ax.set_yscale("symlog", linthresh=10.0)
        ax.set_xticks(range(len(names)), names)
        ax.set_ylabel("judge margin, nats per keyframe (symlog)")
        ax.set_title(f"{skill}: benchmark executions under each teacher's judge")
        ax.legend(fontsize=7)
    return _save(fig, path)
