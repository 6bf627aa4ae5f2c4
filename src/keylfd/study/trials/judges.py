"""What each teacher's goal judge watches, into the results dict (issue 19: the report shows it).

Adds ``results["skills"][skill]["judge"]`` = ``{"per_teacher": {t: {"features": [names], "indices",
"effects", "end", "course", "n_states", "progress"}}}`` (``progress``: early stop's thresholds on the
judge's running course score, :class:`keylfd.monitoring.monitor.ProgressThreshold` as a dict) from the
skills the robot trials learned (:class:`keylfd.study.trials.trial.TrialBatch` ``model``); a teacher whose
skill has no judge is left out.
"""

from __future__ import annotations

from collections.abc import Iterable, MutableMapping
from typing import Any

from keylfd.monitoring.monitor import json_score
from keylfd.perception.features import FEATURE_NAMES
from keylfd.study.trials.trial import TrialBatch


def judge_block(judge: Any) -> dict[str, Any]:
    """One judge's chosen features (names and indices), their effect sizes and both thresholds."""
    return {"features": judge.features.names(FEATURE_NAMES), "indices": list(judge.features.indices),
            "effects": [json_score(e) for e in judge.features.effects], "end": float(judge.end),
            "course": float(judge.course), "n_states": int(judge.model.n_states),
            "progress": None if judge.progress is None else judge.progress.as_dict()}


def add_judge_results(results: MutableMapping[str, Any], batches: Iterable[TrialBatch]) -> None:
    """Add the block of the module docstring to ``results`` in place."""
    for b in batches:
        entry = results["skills"].get(b.skill)
        judge = None if b.model is None else b.model.judge
        if entry is None or judge is None:
            continue
        entry.setdefault("judge", {"per_teacher": {}})["per_teacher"][b.teacher] = judge_block(judge)
    for entry in results["skills"].values():
        if "judge" in entry:
            entry["judge"]["per_teacher"] = dict(sorted(entry["judge"]["per_teacher"].items()))
