"""Figures of the study report (matplotlib, Agg backend), each written to a PNG from the results dict."""

from __future__ import annotations

import os
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import matplotlib.ticker  # noqa: E402
import numpy as np  # noqa: E402

from keylfd.errors import DataError  # noqa: E402
from keylfd.study.results import SceneOverlay  # noqa: E402

OUTCOME_COLOURS = {"tp": "#2a9d8f", "tn": "#8ab17d", "fp": "#e76f51", "fn": "#f4a261"}
RULE_STYLES = {"paper": ("#264653", "--"), "calibrated": ("#9b5de5", "-")}


def _save(fig, path: str | os.PathLike) -> Path:
    path = Path(path)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def _empty(ax, text: str) -> None:
    ax.text(0.5, 0.5, text, ha="center", va="center", transform=ax.transAxes)
    ax.set_xticks([])
    ax.set_yticks([])


def plot_execution(results: Mapping[str, Any], path: str | os.PathLike) -> Path:
    """Per-teacher execution success rate, one panel per skill, bars labelled successes/trials."""
    skills = list(results["skills"])
    fig, axes = plt.subplots(1, max(1, len(skills)), figsize=(4.5 * max(1, len(skills)), 3.4), squeeze=False)
    for ax, skill in zip(axes[0], skills):
        per = results["skills"][skill]["execution"]["per_teacher"]
        if not per:
            _empty(ax, f"{skill}: no executions")
            continue
        names = list(per)
        rates = [per[t]["rate"] for t in names]
        bars = ax.bar(names, rates, color="#457b9d")
        for bar, t in zip(bars, names):
            ax.text(bar.get_x() + bar.get_width() / 2, bar.get_height() + 0.02,
                    f"{per[t]['successes']}/{per[t]['trials']}", ha="center", fontsize=8)
        ax.set_ylim(0, 1.15)
        ax.set_title(f"{skill}: execution success")
        ax.set_ylabel("success rate")
        ax.tick_params(axis="x", rotation=45)
    return _save(fig, path)


def plot_monitoring(results: Mapping[str, Any], path: str | os.PathLike) -> Path:
    """Stacked TP/TN/FP/FN counts per teacher, one panel per skill and threshold rule."""
    skills = list(results["skills"])
    rules = ("paper", "calibrated")
    fig, axes = plt.subplots(len(rules), max(1, len(skills)), figsize=(4.5 * max(1, len(skills)), 6.4),
                             squeeze=False)
    for j, skill in enumerate(skills):
        for i, rule in enumerate(rules):
            ax = axes[i][j]
            per = results["skills"][skill]["monitoring"][rule]["per_teacher"]
            if not per:
                _empty(ax, f"{skill}: no executions")
                continue
            names = list(per)
            bottom = np.zeros(len(names))
            for key, colour in OUTCOME_COLOURS.items():
                counts = np.array([per[t][key] for t in names], dtype=float)
                ax.bar(names, counts, bottom=bottom, color=colour, label=key.upper())
                bottom += counts
            overall = results["skills"][skill]["monitoring"][rule]["overall"]
            ax.set_ylim(0, bottom.max() * 1.25 + 0.5)
            ax.set_title(f"{skill}, {rule} threshold: accuracy {_pct(overall['accuracy'])}")
            ax.set_ylabel("executions")
            ax.tick_params(axis="x", rotation=45)
            ax.legend(fontsize=7, ncol=4, loc="upper center")
    return _save(fig, path)


def plot_loglik(results: Mapping[str, Any], path: str | os.PathLike) -> Path:
    """Goal log-likelihood of successful vs failed executions per teacher, with both thresholds."""
    skills = list(results["skills"])
    fig, axes = plt.subplots(1, max(1, len(skills)), figsize=(5 * max(1, len(skills)), 3.8), squeeze=False)
    for ax, skill in zip(axes[0], skills):
        entry = results["skills"][skill]
        execs = entry["executions"]
        if not execs:
            _empty(ax, f"{skill}: no executions")
            continue
        names = sorted({e["teacher"] for e in execs})
        finite = [e["log_likelihood"] for e in execs if e["log_likelihood"] is not None]
        floor = (min(finite) if finite else -1.0) * 1.5 - 1.0  # where -inf (zero probability) is drawn
        rng = np.random.default_rng(0)  # jitter only, fixed for reproducible figures
        for ok, marker, colour, label in ((True, "o", "#2a9d8f", "physics success"),
                                          (False, "x", "#e63946", "physics failure")):
            pts = [(names.index(e["teacher"]) + rng.uniform(-0.15, 0.15),
                    floor if e["log_likelihood"] is None else e["log_likelihood"])
                   for e in execs if e["success"] == ok]
            if pts:
                x, y = zip(*pts)
                ax.scatter(x, y, marker=marker, color=colour, label=label, zorder=3)
        for rule, (colour, style) in RULE_STYLES.items():
            per = entry["monitoring"][rule]["per_teacher"]
            for k, t in enumerate(names):
                if isinstance(per[t]["threshold"], str):  # the goal judge: no log tau on this axis
                    continue
                ax.hlines(per[t]["threshold"], k - 0.4, k + 0.4, colors=colour, linestyles=style,
                          label=f"{rule} log τ" if k == 0 else None)
        ax.set_yscale("symlog", linthresh=100.0)
        ax.set_xticks(range(len(names)), names, rotation=45)
        ax.set_title(f"{skill}: goal log-likelihood of executions")
        ax.set_ylabel("log P(Q; M_G) (symlog)")
        ax.legend(fontsize=7)
    return _save(fig, path)


def plot_running(results: Mapping[str, Any], path: str | os.PathLike) -> Path:
    """Running goal log-likelihood after each observed keyframe, all executions (colour: physics outcome)."""
    skills = list(results["skills"])
    fig, axes = plt.subplots(1, max(1, len(skills)), figsize=(5 * max(1, len(skills)), 3.6), squeeze=False)
    for ax, skill in zip(axes[0], skills):
        execs = [e for e in results["skills"][skill]["executions"] if e["running"]]
        if not execs:
            _empty(ax, f"{skill}: no running log-likelihoods")
            continue
        for e in execs:
            y = [np.nan if v is None else v for v in e["running"]]
            ax.plot(range(1, len(y) + 1), y, "-o", ms=3, lw=1, alpha=0.7,
                    color="#2a9d8f" if e["success"] else "#e63946")
        ax.plot([], [], color="#2a9d8f", label="physics success")
        ax.plot([], [], color="#e63946", label="physics failure")
        ax.set_yscale("symlog", linthresh=100.0)
        ax.xaxis.set_major_locator(matplotlib.ticker.MaxNLocator(integer=True))
        ax.set_xlabel("observation keyframe")
        ax.set_ylabel("running log-likelihood (symlog)")
        ax.set_title(f"{skill}: online monitoring")
        ax.legend(fontsize=7)
    return _save(fig, path)


def plot_cross_validation(results: Mapping[str, Any], path: str | os.PathLike) -> Path:
    """Table 2 as bars: per-teacher accuracy of 1-vs-rest and within-teacher LOO, All/Reduced, both rules."""
    skills = list(results["skills"])
    fig, axes = plt.subplots(2, max(1, len(skills)), figsize=(5 * max(1, len(skills)), 6.4), squeeze=False)
    for j, skill in enumerate(skills):
        for i, (table, title) in enumerate((("table2a", "1-vs-rest"), ("table2b", "within-teacher LOO"))):
            ax = axes[i][j]
            entry = results["skills"][skill][table]
            names = sorted(set(entry["all"]["per_teacher"]) | set(entry["reduced"]["per_teacher"]))
            if not names:
                _empty(ax, f"{skill}: no folds")
                continue
            width = 0.2
            for k, (variant, rule) in enumerate((("all", "paper"), ("all", "calibrated"),
                                                 ("reduced", "paper"), ("reduced", "calibrated"))):
                per = entry[variant]["per_teacher"]
                values = [per[t][rule] if t in per and per[t][rule] is not None else np.nan for t in names]
                ax.bar(np.arange(len(names)) + (k - 1.5) * width, values, width, label=f"{variant}, {rule}")
            ax.set_xticks(range(len(names)), names, rotation=45)
            ax.set_ylim(0, 1.3)  # head-room for the legend above the bars
            ax.set_title(f"{skill}: {title}")
            ax.set_ylabel("recognition accuracy")
            ax.legend(fontsize=7, ncol=4, loc="upper center")
    return _save(fig, path)


def plot_scene(overlay: SceneOverlay, path: str | os.PathLike) -> Path:
    """The action states of each label projected onto the camera image, joined in state order."""
    image = np.asarray(overlay.image)
    if image.ndim != 3 or image.shape[2] != 3:
        raise DataError(f"SceneOverlay.image: expected shape (H, W, 3), got {image.shape}")
    h, w = image.shape[:2]
    fig, ax = plt.subplots(figsize=(6.4, 6.4 * h / w))
    ax.imshow(image)
    for label, points in overlay.states.items():
        uv = overlay.pixels(points)
        line, = ax.plot(uv[:, 0], uv[:, 1], "-o", ms=5, lw=1.5, label=label)
        for k, (u, v) in enumerate(uv):
            if np.isfinite(u) and np.isfinite(v):
                ax.annotate(str(k), (u, v), textcoords="offset points", xytext=(4, 4), fontsize=7,
                            color=line.get_color())
    ax.set_xlim(0, w)
    ax.set_ylim(h, 0)
    ax.set_axis_off()
    ax.set_title(overlay.title)
    ax.legend(fontsize=7, loc="lower right")
    return _save(fig, path)


def _pct(value: float | None) -> str:
    return "n/a" if value is None else f"{100 * value:.1f}%"
