"""The headline block ``results["summary"]``: per skill, the figures a reader looks for first, as fractions.

``summary.<skill>`` holds

- ``execution``: Table 3's execution success rate;
- ``monitoring.{paper,calibrated,baseline}``: Table 3's monitoring accuracy with the paper's monitor
  (tau_p) and with the goal judge (tau_c, :mod:`keylfd.monitoring.judge`), and the class-balance
  baseline (always answering the majority outcome);
- ``monitoring_benchmark.{median_auc,paper,calibrated}``: the monitoring benchmark
  (:mod:`keylfd.study.trials.benchmark`), when it ran: the judge's median per-teacher AUC, the paper
  monitor's and the judge's pooled accuracy; ``monitoring_benchmark.paper_monitor.median_auc`` the
  paper monitor's median AUC;
- ``table2a_all.{paper,calibrated}`` / ``table2b_all.{paper,calibrated}``: Table 2's All-column averages
  (1-vs-rest and within-teacher leave-one-out, goal models from all demonstrations; calibrated: held-out
  demonstrations the fold's goal judge accepts);
- ``judge.features``: per teacher, the names of the features their goal judge watches;
- ``execution_planner.<name>``: Table 3's scenes executed with each of the study's planners
  (:mod:`keylfd.execution.planning`; ``alg1`` is the paper's, and ``execution``);
- with ``--improve``: ``early_stop.{caught_before_end,false_alarms}``, the fraction of failed Table-3
  executions alarmed before their last keyframe by the goal judge's early stop and of successful ones
  alarmed at all; ``retry`` (success within the tries, the robot deciding from its own goal judge),
  ``retry_by_tries`` (within 1, 2, ... tries), ``retry_precision`` (of the tries the judge accepted,
  those physics calls successful) and ``improvement.{before,after}`` (the default planner's success
  before and after self-improvement).

A figure that was not measured is None.  New headline figures are added to :func:`skill_summary`.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

from keylfd.study.crossval.thresholds import RULES


def _get(d: Any, *keys: str) -> Any:
    for k in keys:
        if not isinstance(d, Mapping) or k not in d:
            return None
        d = d[k]
    return d


def skill_summary(results: Mapping[str, Any], skill: str) -> dict[str, Any]:
    """The headline figures of one skill (module docstring)."""
    entry = results["skills"][skill]
    overall = _get(entry, "monitoring", "paper", "overall") or {}
    out: dict[str, Any] = {
        "execution": _get(entry, "execution", "overall", "rate"),
        "monitoring": {**{r: _get(entry, "monitoring", r, "overall", "accuracy") for r in RULES},
                       "baseline": overall.get("baseline")},
    }
    bench = entry.get("monitoring_benchmark")
    out["monitoring_benchmark"] = {"median_auc": _get(bench, "median_auc"),
                                   **{r: _get(bench, "accuracy", r) for r in RULES},
                                   "paper_monitor": {
                                       "median_auc": _get(bench, "paper_monitor", "median_auc")}}
    for analysis in ("table2a", "table2b"):
        out[f"{analysis}_all"] = {r: _get(entry, analysis, "all", "average", r) for r in RULES}
    out["execution_planner"] = dict(entry.get("execution_planner") or {})
    out["judge"] = {"features": {t: list(j["features"])
                                 for t, j in (_get(entry, "judge", "per_teacher") or {}).items()}}
    early = _get(results, "beyond", "early_stop", skill, "overall")
    if early is not None:
        out["early_stop"] = {"caught_before_end": early.get("detected_early_rate"),
                             "false_alarms": early.get("false_alarm_rate")}
    planned = entry.get("planned_beyond")
    if planned is not None:
        out["retry"] = planned.get("retry")
        out["retry_by_tries"] = planned.get("retry_by_tries")
        out["retry_precision"] = (planned.get("retry_judge") or {}).get("precision")
        out["improvement"] = dict(planned.get("improvement") or {})
    return out


def build_summary(results: Mapping[str, Any]) -> dict[str, Any]:
    """``{skill: skill_summary}`` for every skill of ``results``."""
    return {skill: skill_summary(results, skill) for skill in results["skills"]}


def summary_lines(summary: Mapping[str, Any]) -> list[str]:
    """One sentence per skill with the headline figures in %, for the report's opening."""
    def pct(v: Any) -> str:
        return "n/a" if v is None else f"{100 * v:.1f} %"

    lines = []
    for skill, s in summary.items():
        b, m = s["monitoring_benchmark"], s["monitoring"]
        auc = "n/a" if b["median_auc"] is None else f"{b['median_auc']:.2f}"
        text = (f"{skill}: execution {pct(s['execution'])}; Table 3 monitoring {pct(m['paper'])} (τp) / "
                f"{pct(m['calibrated'])} (τc), baseline {pct(m['baseline'])}; monitoring benchmark median "
                f"AUC {auc}, accuracy {pct(b['paper'])} (τp) / {pct(b['calibrated'])} (τc); Table 2 All "
                f"1-vs-rest {pct(s['table2a_all']['paper'])} / {pct(s['table2a_all']['calibrated'])}, "
                f"within-teacher {pct(s['table2b_all']['paper'])} / {pct(s['table2b_all']['calibrated'])}")
        if s.get("execution_planner"):
            text += "; execution by planner " + ", ".join(f"{n} {pct(r)}"
                                                          for n, r in s["execution_planner"].items())
        if "early_stop" in s:
            text += (f"; early stop caught {pct(s['early_stop']['caught_before_end'])} of failures before "
                     f"the end, false alarms on {pct(s['early_stop']['false_alarms'])} of successes")
        if "retry" in s:
            by = s.get("retry_by_tries") or []
            text += (f"; retry {pct(s['retry'])} within the tries ("
                     + ", ".join(f"{pct(v)} within {k}" for k, v in enumerate(by, 1))
                     + f"; the judge's 'accepted' right for {pct(s.get('retry_precision'))} of the tries)")
        if "improvement" in s:
            text += (f"; self-improvement {pct(s['improvement'].get('before'))} → "
                     f"{pct(s['improvement'].get('after'))}")
        lines.append(text + ".")
    return lines
