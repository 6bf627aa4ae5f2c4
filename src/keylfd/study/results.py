"""What the pipeline hands the report: the ``results`` dict and the scene overlays (:class:`SceneOverlay`).

The ``results`` dict is built in one place (:func:`assemble_results`) and checked by
:func:`results_schema_check`; the overlays are figures, not part of results.json.

Layout (every accuracy / rate in [0, 1]; ``null`` for a log-likelihood means -inf)::

    {"format": "keylfd.study.results", "version": 1,
     "meta": {"seed", "config", "versions": {python, keylfd, numpy, scipy},
              "threshold_rules": {"paper": {"goal": -500, "action": -1000}, "calibrated": {rule},
                                  "judge": {the goal judge's rule}},
              "skills": [...], "teachers": [...], "paper_participants": {teacher: 1..8}},
     "skills": {skill: {
         "execution":  {"per_teacher": {t: {"successes", "trials", "rate"}}, "overall": {...}},
         "monitoring": {"paper" | "calibrated": {"per_teacher": {t: {"tp", "tn", "fp", "fn", "accuracy",
                                                                     "baseline", "threshold"}},
                                                 "overall": {"tp", "tn", "fp", "fn", "accuracy",
                                                 "baseline"}}},
         "executions": [{teacher, skill, trial, pose, success, log_likelihood, running, quantities, judged}],
         "calibrations": {t: {"threshold", "scores", "n_folds", "fallback"}},
         "aggregate":  {"all" | "reduced" | "action": VARIANT},
         "table2a":    {"all" | "reduced": VARIANT},
         "table2b":    {"all" | "reduced": VARIANT},
         "dropped":    [{"teacher", "skill", "reason", "kind", "index"}],
         "demonstrations": {"successful", "failed_kept", "redone",
                            "per_teacher": {t: {"successful", "failed_kept", "redone"}},
                            "by_kind": {kind: {"successful", "failed_kept", "redone"}}}}}}

    ``demonstrations`` counts the finished demonstrations by their physics outcome:
    kept and successful, kept although failed (the teacher did not see it fail, or
    had redone it enough), and redone (the teacher saw it fail and did it again).

    VARIANT = {"per_teacher": {t: {"paper", "calibrated", "n_test", ...}},
               "average": {"paper", "calibrated"}, "folds": [...], "skipped": [...]}
"""

from __future__ import annotations

import json
import os
import platform
from collections.abc import Callable, Iterable, Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np
import scipy

from keylfd import __version__
from keylfd.execution import poses
from keylfd.errors import DataError, FormatError
from keylfd.monitoring.judge import JudgeRule
from keylfd.monitoring.monitor import GOAL_THRESHOLD
from keylfd.study.crossval.analysis import ANALYSES, ANALYSIS_VARIANTS
from keylfd.study.trials.monitoring import Execution, Thresholds, confusion, monitoring_stats
from keylfd.study.paper import paper_participants
from keylfd.study.crossval.thresholds import JUDGE, PAPER_THRESHOLDS, RULES, Calibration, CalibrationRule

RESULTS_FORMAT = "keylfd.study.results"
RESULTS_VERSION = 1


@dataclass(frozen=True)
class Dropped:
    """A demonstration left out of the study, and why (e.g. the object fully occluded at a keyframe)."""

    teacher: str
    skill: str
    reason: str
    kind: str | None = None
    index: int | None = None

    def as_dict(self) -> dict[str, object]:
        return {"teacher": self.teacher, "skill": self.skill, "reason": self.reason, "kind": self.kind,
                "index": self.index}


def _dropped(entry: Dropped | Mapping[str, Any]) -> dict[str, object]:
    if isinstance(entry, Dropped):
        return entry.as_dict()
    missing = [k for k in ("teacher", "skill", "reason") if k not in entry]
    if missing:
        raise DataError(f"dropped: entry {dict(entry)!r} lacks {', '.join(missing)}")
    return Dropped(str(entry["teacher"]), str(entry["skill"]), str(entry["reason"]), entry.get("kind"),
                   entry.get("index")).as_dict()


_DEMO_COUNTS = ("successful", "failed_kept", "redone")


def demonstration_counts(demos: Iterable[Mapping[str, Any]], skill: str) -> dict[str, Any]:
    """``skills.<skill>.demonstrations`` from entries with teacher, skill, kind, success, kept."""
    def count(rows: list[Mapping[str, Any]]) -> dict[str, int]:
        return {"successful": sum(1 for d in rows if d["kept"] and d["success"]),
                "failed_kept": sum(1 for d in rows if d["kept"] and not d["success"]),
                "redone": sum(1 for d in rows if not d["kept"])}

    mine = [d for d in demos if d["skill"] == skill]
    for d in mine:
        missing = [k for k in ("teacher", "kind", "success", "kept") if k not in d]
        if missing:
            raise DataError(f"demonstrations: entry {dict(d)!r} lacks {', '.join(missing)}")
    out: dict[str, Any] = count(mine)
    out["per_teacher"] = {t: count([d for d in mine if d["teacher"] == t])
                          for t in sorted({d["teacher"] for d in mine})}
    out["by_kind"] = {k: count([d for d in mine if d["kind"] == k])
                      for k in sorted({d["kind"] for d in mine})}
    return out


def _empty_trials() -> dict[str, object]:
    return {"execution": {"per_teacher": {}, "overall": {"successes": 0, "trials": 0, "rate": None}},
            "monitoring": {rule: {"per_teacher": {}, "overall": confusion([], lambda e: 0.0)}
                           for rule in RULES},
            "executions": []}


def assemble_results(cv: Mapping[str, Mapping[str, Any]], executions: Iterable[Execution] = (), *,
                     calibrations: Mapping[str, Mapping[str, Calibration]] | None = None,
                     thresholds: Thresholds | None = None,
                     dropped: Iterable[Dropped | Mapping[str, Any]] = (), seed: int = 0,
                     config: Mapping[str, Any] | None = None, rule: CalibrationRule | None = None,
                     demonstrations: Iterable[Mapping[str, Any]] = ()) -> dict[str, Any]:
    """The study's results dict (layout in the module docstring).

    Parameters
    ----------
    cv : {skill: {analysis: summary}}
        From :func:`keylfd.study.crossval.analysis.cross_validate` (all three analyses).
    executions : iterable of Execution
        The robot trials (may be empty).
    calibrations : {skill: {teacher: Calibration}}, optional
        From :func:`keylfd.study.crossval.analysis.teacher_calibrations`: the calibrated
        threshold of each teacher's own goal model.  Gives the "calibrated"
        monitoring rule unless ``thresholds`` is given.
    thresholds : rule -> float or {(teacher, skill): float}, optional
        Must hold "paper" and "calibrated".  Default: paper -500, calibrated from ``calibrations``.
    dropped : iterable of Dropped or mappings with teacher, skill, reason
    seed : int
        The study's root seed.
    config : mapping, optional
        Settings to record (restarts, n_trials, ...); JSON-serialisable.
    demonstrations : iterable of mappings with teacher, skill, kind, success, kept
        Every finished demonstration (kept or redone), for ``skills.<skill>.demonstrations``.
    """
    calibrations = {s: dict(v) for s, v in (calibrations or {}).items()}
    execs = list(executions)
    if thresholds is None:  # tau_c of Table 3 is each teacher's goal judge (its own calibrated thresholds)
        thresholds = {"paper": GOAL_THRESHOLD, "calibrated": JUDGE}
    for r in RULES:
        if r not in thresholds:
            raise DataError(f"thresholds: rule {r!r} missing (expected {', '.join(RULES)})")
    trials = monitoring_stats(execs, thresholds) if execs else {}
    drops = [_dropped(d) for d in dropped]
    demo_rows = list(demonstrations)
    skills = sorted(set(cv) | set(trials))
    in_cv = {t for s in cv.values() for v in s.get("table2b", {}).values() for t in v["per_teacher"]}
    teachers = sorted(in_cv | {e.teacher for e in execs})
    out_skills: dict[str, Any] = {}
    for skill in skills:
        if skill not in cv or any(a not in cv[skill] for a in ANALYSES):
            raise DataError(f"cv: skill {skill!r} lacks the analyses {', '.join(ANALYSES)} "
                            "(run cross_validate with all of them)")
        entry = dict(trials.get(skill) or _empty_trials())
        entry["calibrations"] = {t: c.as_dict() for t, c in sorted(calibrations.get(skill, {}).items())}
        entry.update({a: cv[skill][a] for a in ANALYSES})
        entry["dropped"] = [d for d in drops if d["skill"] == skill]
        entry["demonstrations"] = demonstration_counts(demo_rows, skill)
        out_skills[skill] = entry
    versions = {"python": platform.python_version(), "keylfd": __version__, "numpy": np.__version__,
                "scipy": scipy.__version__}
    return {
        "format": RESULTS_FORMAT, "version": RESULTS_VERSION,
        "meta": {"seed": int(seed), "config": dict(config or {}), "versions": versions,
                 "threshold_rules": {"paper": dict(PAPER_THRESHOLDS),
                                     "calibrated": (rule or CalibrationRule()).as_dict(),
                                     "judge": JudgeRule().as_dict()},
                 "skills": skills, "teachers": teachers, "paper_participants": paper_participants(teachers)},
        "skills": out_skills,
    }


def _need(d: Any, key: str, path: str) -> Any:
    if not isinstance(d, Mapping) or key not in d:
        raise FormatError(f"results: missing key {path}.{key}" if path else f"results: missing key {key}")
    return d[key]


def results_schema_check(results: Mapping[str, Any]) -> None:
    """Raise FormatError naming the first missing key (dotted path) of the layout above."""
    if _need(results, "format", "") != RESULTS_FORMAT:
        raise FormatError(f"results: format is {results['format']!r}, expected {RESULTS_FORMAT!r}")
    _need(results, "version", "")
    meta = _need(results, "meta", "")
    for key in ("seed", "config", "versions", "threshold_rules"):
        _need(meta, key, "meta")
    for key in RULES:
        _need(meta["threshold_rules"], key, "meta.threshold_rules")
    skills = _need(results, "skills", "")
    for skill, entry in skills.items():
        base = f"skills.{skill}"
        for key in ("execution", "monitoring", "aggregate", "table2a", "table2b", "dropped"):
            _need(entry, key, base)
        ex = entry["execution"]
        for t, row in _need(ex, "per_teacher", f"{base}.execution").items():
            for key in ("successes", "trials", "rate"):
                _need(row, key, f"{base}.execution.per_teacher.{t}")
        _need(ex, "overall", f"{base}.execution")
        for rule in RULES:
            m = _need(entry["monitoring"], rule, f"{base}.monitoring")
            for t, row in _need(m, "per_teacher", f"{base}.monitoring.{rule}").items():
                for key in ("tp", "tn", "fp", "fn", "accuracy"):
                    _need(row, key, f"{base}.monitoring.{rule}.per_teacher.{t}")
            _need(m, "overall", f"{base}.monitoring.{rule}")
        for analysis in ANALYSES:
            for variant in ANALYSIS_VARIANTS[analysis]:
                v = _need(entry[analysis], variant, f"{base}.{analysis}")
                where = f"{base}.{analysis}.{variant}"
                for t, row in _need(v, "per_teacher", where).items():
                    for key in (*RULES, "n_test"):
                        _need(row, key, f"{where}.per_teacher.{t}")
                avg = _need(v, "average", where)
                for key in RULES:
                    _need(avg, key, f"{where}.average")
        for key in (_DEMO_COUNTS if "demonstrations" in entry else ()):  # results written before it lack it
            _need(entry["demonstrations"], key, f"{base}.demonstrations")
        for k, d in enumerate(entry["dropped"]):
            for key in ("teacher", "reason"):
                _need(d, key, f"{base}.dropped.{k}")


def read_results(path: str | os.PathLike) -> dict[str, Any]:
    """Load a ``results.json`` of :func:`~keylfd.study.report.write.write_report` and check its layout."""
    try:
        with open(path, encoding="utf-8") as fh:
            results = json.load(fh)
    except FileNotFoundError:
        raise FormatError(f"{path}: no such file") from None
    except (json.JSONDecodeError, UnicodeDecodeError) as err:
        raise FormatError(f"{path}: not a JSON file ({err})") from None
    try:
        results_schema_check(results)
    except FormatError as err:
        raise FormatError(f"{path}: {err}") from None
    return results


@dataclass(frozen=True, eq=False)
class SceneOverlay:
    """The learned action states drawn over a camera image of the scene.

    Parameters
    ----------
    image : array, shape (H, W, 3), uint8
    states : mapping label -> array, shape (N, 3)
        Robot-frame positions (m) of the action model's states (e.g. one skill's
        means composed with the object pose), drawn in order and joined.
    intrinsics : array, shape (3, 3), optional
        Pinhole K, with ``camera_pose``.
    camera_pose : array, shape (7,), optional
        Camera-to-robot transform, x, y, z, qw, qx, qy, qz, OpenCV camera axes
        (x right, y down, z forward), as in :class:`keylfd.robot.Capture`.
    project : callable, optional
        Instead of K and the pose: robot-frame points (N, 3) -> pixels (N, 2).
    title : str
    """

    image: np.ndarray
    states: Mapping[str, np.ndarray]
    intrinsics: np.ndarray | None = None
    camera_pose: np.ndarray | None = None
    project: Callable[[np.ndarray], np.ndarray] | None = None
    title: str = "learned action states"

    def pixels(self, points: np.ndarray) -> np.ndarray:
        """Pixel coordinates (N, 2) of robot-frame points (N, 3); NaN behind the camera."""
        p = np.asarray(points, dtype=np.float64).reshape(-1, 3)
        if self.project is not None:
            return np.asarray(self.project(p), dtype=np.float64).reshape(-1, 2)
        if self.intrinsics is None or self.camera_pose is None:
            raise DataError("SceneOverlay: give either project or both intrinsics and camera_pose")
        world_to_cam = np.linalg.inv(poses.matrix_from_pose(self.camera_pose))
        pc = p @ world_to_cam[:3, :3].T + world_to_cam[:3, 3]
        uvw = pc @ np.asarray(self.intrinsics, dtype=np.float64).T
        with np.errstate(divide="ignore", invalid="ignore"):
            uv = uvw[:, :2] / uvw[:, 2:3]
        uv[pc[:, 2] <= 0] = np.nan
        return uv
