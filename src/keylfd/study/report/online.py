"""The report's sections and figures of early stop and retry: markdown tables and PNGs (Agg).

Inputs: the statistics of :mod:`keylfd.study.beyond.online` and :mod:`keylfd.study.beyond.retry`.
"""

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

from keylfd.study.report.plots import _empty, _save  # noqa: E402
from keylfd.study.report.tables import pct  # noqa: E402

_SUCCESS, _FAILURE = "#2a9d8f", "#e76f51"


def _num(value: float | None, digits: int = 1) -> str:
    return "–" if value is None else f"{value:.{digits}f}"


def _early_row(name: str, g: Mapping[str, Any], rules: list[str]) -> str:
    lead = g["keyframes_before_end"]
    cells = [name, str(g["n"]), f"{g['failures_detected_early']} / {g['failures']}",
             f"{_num(lead['mean'])} / {_num(lead['median'])}", f"{g['false_alarms']} / {g['successes']}",
             pct(g["false_alarm_rate"])]
    for r in rules:
        acc = g["accuracy"].get(r, {})
        cells += [pct(acc.get("end")), pct(acc.get("online"))]
    return "| " + " | ".join(cells) + " |"


def early_markdown(early: Mapping[str, Any]) -> str:
    """The early-stop section: per skill, a table per teacher and overall."""
    lines = ["## Online monitoring with early stop", "",
             "After each observed action keyframe k the goal judge's running course score r_k (the "
             "forward log-likelihood in the features the judge watches) is compared with the judge's "
             "progress threshold tau_k, learned with the skill from held-out running scores of the "
             "teacher's demonstrations; an alarm stops the arm.  Replayed on the Table-3 executions (the "
             "decision after keyframe k depends on observations up to k only).  *Detected early*: physics "
             "failures alarmed before the last observation; *lead*: observations still to come at the "
             "alarm (mean / median); *false alarms*: alarms on physics successes; accuracy *end* is a "
             "rule's end-of-execution decision (`judge`: the goal judge; `paper`, `calibrated`: the 43-D "
             "log tau rules), *online* is 'no alarm and the end verdict accepts'.", ""]
    for skill, entry in early.items():
        rules = sorted(entry["overall"]["accuracy"])
        head = ["teacher", "n", "failures detected early", "lead (mean / median)", "false alarms / successes",
                "false-alarm rate"] + [f"{h} {r}" for r in rules for h in ("end", "online")]
        lines += [f"### {skill}", "", "| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
        lines += [_early_row(t, g, rules) for t, g in entry["per_teacher"].items()]
        lines += [_early_row("**All**", entry["overall"], rules), ""]
        dist = entry["overall"]["keyframes_before_end"]["distribution"]
        if dist:
            lines += ["Keyframes before the end at detection: " +
                      ", ".join(f"{k}: {v}" for k, v in dist.items()), ""]
        if entry.get("unwatched"):
            lines += ["Without early stop (their judge has no progress thresholds, too few held-out "
                      "scores; left out above): " + ", ".join(entry["unwatched"]), ""]
    return "\n".join(lines)


def _retry_row(name: str, g: Mapping[str, Any], tries: int) -> str:
    by = list(g.get("success_by_tries") or [])
    judge = g.get("judge") or {}
    return "| " + " | ".join([name, str(g["episodes"]), pct(g["one_try_table3"]), pct(g["first_try_online"]),
                              *(pct(by[i] if i < len(by) else None) for i in range(tries)),
                              pct(g["any_try_succeeded"]), _num(g["mean_tries"], 2), str(g["stopped_early"]),
                              pct(judge.get("precision")), pct(judge.get("recall"))]) + " |"


def retry_markdown(retry: Mapping[str, Any], tries: int | None = None) -> str:
    """The retry section: success in one try against within k tries, per skill and teacher."""
    n = tries if tries is not None else max(
        (len(e["overall"].get("success_by_tries") or []) for e in retry.values()), default=1)
    lines = ["## Retry on failure", "",
             "After a failure the robot's own goal judge reports (an early-stop alarm, or its end verdict), "
             "the scene is reset as a person would and the next plan is tried (the default planner's path "
             "first, then the other planners' complete paths, then keyframes drawn from the action model's "
             f"state Gaussians), at most {n} tries, until the judge accepts.  *1 try*: the Table-3 result of "
             "the same scene with the default planner; *try 1 online*: try 1 as executed with early stop; "
             "*within j*: physics success of the try the robot would have stopped at with j tries allowed; "
             "*any*: some try succeeded; *judge precision*: tries the judge accepted that physics calls "
             "successful, *recall*: successful tries the judge accepted.", ""]
    head = ["teacher", "episodes", "1 try", "try 1 online", *(f"within {j}" for j in range(1, n + 1)),
            "any try", "mean tries", "try 1 stopped early", "judge precision", "judge recall"]
    for skill, entry in retry.items():
        lines += [f"### {skill}", "", "| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
        lines += [_retry_row(t, g, n) for t, g in entry["per_teacher"].items()]
        lines += [_retry_row("**All**", entry["overall"], n), ""]
    return "\n".join(lines)


def markdown(early: Mapping[str, Any] | None, retry: Mapping[str, Any] | None,
             tries: int | None = None) -> str:
    """Both sections (either may be None)."""
    parts = [early_markdown(early)] if early else []
    if retry:
        parts.append(retry_markdown(retry, tries))
    return "\n".join(parts)


def plot_early(early: Mapping[str, Any], path: str | os.PathLike) -> Path:
    """Per skill: r_k - tau_k of every execution against the observation index (below 0: alarm), symlog."""
    skills = list(early)
    fig, axes = plt.subplots(1, max(1, len(skills)), figsize=(5.5 * max(1, len(skills)), 4), squeeze=False)
    for ax, skill in zip(axes[0], skills):
        drawn = False
        for e in early[skill]["executions"]:
            pairs = [(k, r - t) for k, (r, t) in enumerate(zip(e["running"], e["progress"]))
                     if r is not None and t is not None]
            if not pairs:
                continue
            k, m = np.array(pairs).T
            ax.plot(k, m, "-o", ms=3, lw=1, alpha=0.7, color=_SUCCESS if e["success"] else _FAILURE)
            drawn = True
        if not drawn:
            _empty(ax, "no observed executions")
            continue
        ax.axhline(0.0, color="black", lw=1, ls="--")
        ax.set_yscale("symlog", linthresh=100.0)
        ax.xaxis.set_major_locator(matplotlib.ticker.MaxNLocator(integer=True))
        ax.set_xlabel("observation keyframe k")
        ax.set_ylabel("r_k - tau_k (judge's running log-likelihood)")
        ax.set_title(f"{skill}: judge's running score over its threshold")
        ax.plot([], [], color=_SUCCESS, label="physics success")
        ax.plot([], [], color=_FAILURE, label="physics failure")
        ax.legend(loc="lower left", fontsize=8)
    if not skills:
        _empty(axes[0][0], "no executions")
    return _save(fig, path)


def plot_retry(retry: Mapping[str, Any], path: str | os.PathLike) -> Path:
    """Per skill: execution success in one try (Table 3) and within k tries, per teacher."""
    skills = list(retry)
    fig, axes = plt.subplots(1, max(1, len(skills)), figsize=(5 * max(1, len(skills)), 3.5), squeeze=False)
    for ax, skill in zip(axes[0], skills):
        rows = dict(retry[skill]["per_teacher"])
        rows["All"] = retry[skill]["overall"]
        x = np.arange(len(rows))
        one = [100 * (g["one_try_table3"] if g["one_try_table3"] is not None else np.nan)
               for g in rows.values()]
        k = [100 * (g["success_within_k"] or 0.0) for g in rows.values()]
        ax.bar(x - 0.2, one, 0.4, label="1 try (Table 3)", color="#8ab17d")
        ax.bar(x + 0.2, k, 0.4, label="within k tries", color="#264653")
        ax.set_xticks(x, list(rows))
        ax.set_ylim(0, 105)
        ax.set_ylabel("execution success (%)")
        ax.set_title(f"{skill}: retry on monitored failure")
        ax.legend(fontsize=8)
    if not skills:
        _empty(axes[0][0], "no retry episodes")
    return _save(fig, path)
