"""The monitoring benchmark in the report: one line per skill and a figure.

The figure (``benchmark.png``) has two rows per skill: the per-teacher ROC AUC
of the goal log-likelihood (success against failure, 0.5 = chance), and the
log-likelihood strip of every benchmark execution under every teacher's goal
model, successes and failures apart, with the paper's log tau and the
teacher's calibrated one.
"""

from __future__ import annotations

import os
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np

from keylfd.study.report.plots import RULE_STYLES, _empty, _save, plt

FIGURE = "benchmark.png"
CAPTION = ("Monitoring benchmark: per-teacher ROC AUC (top) and goal log-likelihood of the benchmark's "
           "expert and failure executions, labelled by physics, with both thresholds (bottom).")


def has_benchmark(results: Mapping[str, Any]) -> bool:
    return any("monitoring_benchmark" in e for e in results["skills"].values())


def benchmark_lines(results: Mapping[str, Any]) -> list[str]:
    """One sentence per skill: counts, median AUC, accuracies with both thresholds."""
    out = []
    for skill, entry in results["skills"].items():
        b = entry.get("monitoring_benchmark")
        if b is None:
            continue
        aucs = ", ".join(f"{t} {_auc(v['auc'])} (per keyframe {_auc(v.get('auc_per_keyframe'))})"
                         for t, v in b["per_teacher"].items())
        variants = ", ".join(f"{v} {c['successes']}/{c['executions']}" for v, c in b["per_variant"].items())
        acc = b["accuracy"]
        med = _auc(b["median_auc"])
        out.append(f"{skill}: {b['n_executions']} executions ({b['n_success']} successes, {b['n_failure']} "
                   f"failures by physics; successes per variant: {variants}); median per-teacher AUC {med} "
                   f"({aucs}); accuracy {_pct(acc['paper'])} (τp) / {_pct(acc['calibrated'])} (τc).")
    return out


def _auc(v: float | None) -> str:
    return "n/a" if v is None else f"{v:.2f}"


def _pct(v: float | None) -> str:
    return "n/a" if v is None else f"{100 * v:.1f} %"


def plot_benchmark(results: Mapping[str, Any], path: str | os.PathLike) -> Path:
    """Per-teacher AUC bars and the log-likelihood strip, one column per skill."""
    skills = [s for s, e in results["skills"].items() if "monitoring_benchmark" in e]
    fig, axes = plt.subplots(2, max(1, len(skills)), figsize=(5.5 * max(1, len(skills)), 7), squeeze=False)
    if not skills:
        _empty(axes[0][0], "no monitoring benchmark")
        _empty(axes[1][0], "")
    for col, skill in enumerate(skills):
        b = results["skills"][skill]["monitoring_benchmark"]
        names = list(b["per_teacher"])
        ax = axes[0][col]
        aucs = [b["per_teacher"][t]["auc"] for t in names]
        ax.bar(range(len(names)), [np.nan if a is None else a for a in aucs], color="#2a9d8f")
        ax.axhline(0.5, color="grey", linestyle=":", label="chance")
        ax.axhline(0.95, color="#e76f51", linestyle="--", label="target 0.95")
        ax.set_ylim(0, 1.02)
        ax.set_xticks(range(len(names)), names)
        ax.set_ylabel("ROC AUC")
        ax.set_title(f"{skill}: benchmark AUC per teacher (median {_auc(b['median_auc'])})")
        ax.legend(fontsize=7)
        ax = axes[1][col]
        values = [v for e in b["executions"] for v in e["log_likelihood"].values() if v is not None]
        floor = (min(values) if values else -1.0) * 1.5 - 1.0  # where -inf (never observed) is drawn
        rng = np.random.default_rng(0)  # jitter only, fixed for reproducible figures
        for ok, marker, colour, label in ((True, "o", "#2a9d8f", "physics success"),
                                          (False, "x", "#e63946", "physics failure")):
            pts = [(k + (-0.18 if ok else 0.18) + rng.uniform(-0.08, 0.08), floor if v is None else v)
                   for e in b["executions"] if e["success"] == ok
                   for k, v in ((names.index(t), v) for t, v in e["log_likelihood"].items())]
            if pts:
                x, y = zip(*pts)
                ax.scatter(x, y, marker=marker, color=colour, label=label, s=14, zorder=3)
        for rule, (colour, style) in RULE_STYLES.items():
            for k, t in enumerate(names):
                ax.hlines(b["per_teacher"][t]["thresholds"][rule], k - 0.4, k + 0.4, colors=colour,
                          linestyles=style, label=f"{rule} log τ" if k == 0 else None)
        ax.set_yscale("symlog", linthresh=100.0)
        ax.set_xticks(range(len(names)), names)
        ax.set_ylabel("log P(Q; M_G) (symlog)")
        ax.set_title(f"{skill}: benchmark log-likelihoods per goal model")
        ax.legend(fontsize=7)
    return _save(fig, path)
