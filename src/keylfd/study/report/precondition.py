"""The pre-condition check in the report: one table row per skill and rule, then notes.

Input: the statistics of :func:`keylfd.study.beyond.precondition_trials.precondition_stats`
(``results["beyond"]["precondition"]``).
"""

from __future__ import annotations

RULE_TEXT = {
    "start": "start score >= held-out min - margin, 43 features",
    "start_vs_goal": "also start-minus-goal log ratio >= the threshold separating held-out first and last "
                     "keyframes",
    "box_start": "as `start` on colour and box geometry only",
    "box_start_vs_goal": "as `start_vs_goal` on colour and box geometry only",
    "judge_start": "as `start` on the features the goal judge watches, against the judge's start states",
    "judge_start_vs_goal": "as `start_vs_goal` on the goal judge's features, against its start and end "
                           "states",
}


def _pct(a: dict) -> str:
    return "-" if a["accuracy"] is None else f"{100 * a['accuracy']:.0f}% ({a['correct']}/{a['n']})"


def markdown(stats: dict) -> str:
    """The report section: one table row per skill and rule, then notes."""
    rules = "; ".join(f"`{r}`: {RULE_TEXT.get(r, r)}" for r in stats["rules"])
    lines = ["## Pre-condition check", "",
             "One camera frame per scene, arm in its start pose.  Valid: the normal scene at poses 1-3; "
             "invalid: the scene already in its goal state at poses 1-3 (\"done\"; the physics predicate "
             f"says success there) and a bare table (\"absent\").  Rules: {rules}.", "",
             "| skill | rule | valid accepted | invalid rejected | done rejected | absent rejected | overall "
             "| per teacher |",
             "|---|---|---|---|---|---|---|---|"]
    notes = []
    for skill, s in stats["skills"].items():
        for rule, a in s["rules"].items():
            per = ", ".join(f"{t} {_pct(v)}" for t, v in a["per_teacher"].items())
            lines.append(f"| {skill} | {rule} | {_pct(a['valid'])} | {_pct(a['invalid'])} | "
                         f"{_pct(a['done'])} | {_pct(a['absent'])} | {_pct(a['overall'])} | {per} |")
        if not s["goal_holds_in_done"]:
            notes.append(f"Warning: in some {skill} \"done\" scene the physics predicate did not hold.")
        notes.extend(f"{skill} {t}: {e}" for t, e in s["errors"].items())
    return "\n".join(lines + ([""] + notes if notes else [])) + "\n"
