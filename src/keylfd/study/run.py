"""The whole study end to end: collect -> cross-validation -> robot trials -> results -> report.

Work is split into independent units mapped over one backend (worker
processes or Ray, :mod:`keylfd.study.parallel`; each unit builds its own
worlds): one teaching session per teacher, the cross-validation folds, one
batch of robot trials per (teacher, skill) and, with ``beyond``, the
experiments of :mod:`keylfd.study.beyond.experiments`.  Every seed derives from (seed,
teacher, skill, pose, demonstration / trial) via SeedSequence, so results do
not depend on the backend, the number of workers or the order they finish in.
"""

from __future__ import annotations

import logging
import os
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path
from collections.abc import Sequence
from typing import Any

import numpy as np

from keylfd.data.container import atomic_write
from keylfd.data.demonstration import DemoSet
from keylfd.errors import DataError, InvalidChoiceError
from keylfd.ridge import resolve_ridge
from keylfd.study.beyond.experiments import BeyondConfig, run_beyond, split_timings
from keylfd.study.collect.protocol import TeacherLog, collect_teacher
from keylfd.study.collect.teachers import PROFILES, TeacherProfile, teachers
from keylfd.study.crossval.analysis import cross_validate, teacher_calibrations
from keylfd.study.parallel import Backend, ProcessBackend, map_tasks, quiet_worker
from keylfd.study.profile import Profile
from keylfd.study.report.summary import build_summary
from keylfd.study.results import assemble_results
from keylfd.study.trials.benchmark import BenchmarkRun, run_benchmark
from keylfd.study.trials.judges import add_judge_results
from keylfd.study.trials.planner_results import add_beyond_figures, add_planner_results
from keylfd.study.trials.trial import TrialBatch, run_trials
from keylfd.teach.store import Store

log = logging.getLogger(__name__)

#: The paper's two evaluation skills (touch is the practice skill of every session).
STUDY_SKILLS: tuple[str, ...] = ("close_box", "pour")


@dataclass(frozen=True)
class StudyConfig:
    """Settings of one study run (recorded in results.json)."""

    n_teachers: int = 8
    n_trials: int = 5
    seed: int = 0
    restarts: int = 10
    skills: tuple[str, ...] = STUDY_SKILLS
    practice: bool = True
    #: The goal models' ridge: "auto" (chosen from the demonstrations, :mod:`keylfd.ridge`) or a number.
    goal_ridge: float | str = "auto"
    #: Run the monitoring benchmark (:mod:`keylfd.study.trials.benchmark`).
    benchmark: bool = True

    def __post_init__(self) -> None:
        resolve_ridge(self.goal_ridge, [])  # validates the setting
        teachers(self.n_teachers)  # validates the number
        if self.n_teachers < 2:
            raise InvalidChoiceError("number of teachers", self.n_teachers, range(2, len(PROFILES) + 1))
        if self.n_trials < 1 or self.restarts < 1:
            raise DataError(f"study: trials and restarts must be >= 1, got {self.n_trials}, {self.restarts}")
        for s in self.skills:
            if s not in STUDY_SKILLS:
                raise InvalidChoiceError("study skill", s, STUDY_SKILLS)

    def as_dict(self) -> dict[str, Any]:
        d = asdict(self)
        d["skills"] = list(self.skills)
        return d


def quick_config(seed: int = 0) -> StudyConfig:
    """The reduced study for tests: 2 teachers, close_box, 2 trials, 2 restarts, no practice, no benchmark."""
    return StudyConfig(n_teachers=2, n_trials=2, seed=seed, restarts=2, skills=("close_box",), practice=False,
                       benchmark=False)


@dataclass
class StudyRun:
    """A finished study: the results dict, the demonstrations and what the run measured (not in results)."""

    results: dict[str, Any]
    demoset: DemoSet
    logs: list[TeacherLog] = field(default_factory=list)
    batches: list[TrialBatch] = field(default_factory=list)
    seconds: dict[str, float] = field(default_factory=dict)
    beyond_timings: dict[str, Any] = field(default_factory=dict)
    #: Per-phase wall time and HMM fits (:class:`keylfd.study.profile.Profile`).
    profile: Profile = field(default_factory=Profile)


def _collect(args: tuple) -> TeacherLog:
    quiet_worker()
    return collect_teacher(*args)


def _trials(args: tuple) -> TrialBatch:
    quiet_worker()
    teacher, index, skill, demos, n_trials, seed, restarts, goal_ridge = args
    return run_trials(teacher, skill, demos, n_trials, seed, index, restarts, goal_ridge=goal_ridge)


def save_observations(path: Path, batches: Sequence[TrialBatch]) -> None:
    """The goal vectors every trial's monitor saw, keyed ``teacher/skill/trial`` (to re-score, not re-run)."""
    arrays = {f"{b.teacher}/{b.skill}/{e.trial}": np.asarray(o, dtype=np.float64)
              for b in batches for e, o in zip(b.executions, b.observations)}
    _save_npz(path, arrays)


def _save_npz(path: Path, arrays: dict[str, np.ndarray]) -> None:
    atomic_write(path, lambda fh: np.savez_compressed(fh, **arrays))


def save_benchmark_observations(path: Path, runs: Sequence[BenchmarkRun]) -> None:
    """The benchmark executions' observations, keyed ``skill/pose/index/variant/success`` (for re-scoring)."""
    _save_npz(path, {f"{r.skill}/{r.pose}/{r.index}/{r.variant}/{int(r.success)}": np.asarray(r.observations)
                     for r in runs})


def read_sessions(out_dir: str | os.PathLike,
                  teachers: Sequence[str] | None = None) -> tuple[list[str], DemoSet]:
    """(teachers, their demonstrations) of a study's ``out_dir/sessions/<teacher>.sqlite`` stores.

    ``teachers`` None: every store, in study order (T1, T2, ..., by number), as benchmarks that
    re-run a finished study's teachers need, each at its index among them.
    """
    sessions = Path(out_dir) / "sessions"
    if teachers is None:
        teachers = [p.stem for p in sorted(sessions.glob("*.sqlite"),
                                           key=lambda p: int(p.stem.lstrip("T") or 0))]
    demos = []
    for t in teachers:
        with Store(sessions / f"{t}.sqlite", recover=False) as store:
            demos.extend(store.to_demoset(teacher=t))
    return list(teachers), DemoSet(demos)


def run_study(config: StudyConfig, out_dir: str | os.PathLike, jobs: int | None = None,
              progress: bool = True, profiles: Sequence[TeacherProfile] | None = None,
              backend: Backend | None = None, beyond: BeyondConfig | None = None,
              profile: Profile | None = None) -> StudyRun:
    """Run the study; session stores go to ``out_dir/sessions/<teacher>.sqlite``.

    ``profiles`` replaces the first ``config.n_teachers`` standard teachers (e.g. a test's own).
    ``beyond`` also runs :func:`keylfd.study.beyond.experiments.run_beyond` (``results["beyond"]``).
    The report itself is written by the caller (:func:`keylfd.study.report.write.write_report`).
    ``profile`` receives the phases (``StudyRun.profile``; a caller may time its own phases in it too).
    """
    quiet_worker()
    backend = backend or ProcessBackend()
    jobs = backend.workers(jobs or None)
    out = Path(out_dir)
    (out / "sessions").mkdir(parents=True, exist_ok=True)
    profiles = tuple(profiles) if profiles is not None else teachers(config.n_teachers)
    if len({p.name for p in profiles}) != len(profiles) or len(profiles) < 2:
        raise DataError("study: needs at least 2 teachers with distinct names, got "
                        f"{[p.name for p in profiles]}")
    seconds: dict[str, float] = {}
    profile = profile if profile is not None else Profile()
    t0 = time.perf_counter()
    items = []
    for i, p in enumerate(profiles):
        path = out / "sessions" / f"{p.name}.sqlite"
        for suffix in ("", "-wal", "-shm"):
            Path(str(path) + suffix).unlink(missing_ok=True)
        items.append((p, i, str(path), config.skills, config.seed, config.practice))
    with profile.phase("collect"):
        logs = map_tasks(_collect, items, jobs, "demonstrations (teachers)", progress, backend)
    seconds["collect"] = time.perf_counter() - t0
    _, everything = read_sessions(out, [p.name for p in profiles])
    demoset = DemoSet([d for d in everything if d.skill in config.skills])
    t1 = time.perf_counter()
    with profile.phase("cross_validation"):
        cv = cross_validate(demoset, skills=config.skills, restarts=config.restarts, seed=config.seed,
                            n_jobs=jobs, progress=progress, backend=backend, goal_ridge=config.goal_ridge)
    with profile.phase("calibration"):
        calibrations = teacher_calibrations(demoset, "all", skills=config.skills, restarts=config.restarts,
                                            seed=config.seed, n_jobs=jobs, progress=progress, backend=backend,
                                            goal_ridge=config.goal_ridge)
    seconds["cross_validation"] = time.perf_counter() - t1
    t2 = time.perf_counter()
    work = [(p.name, i, skill, demoset.filter(teacher=p.name, skill=skill), config.n_trials, config.seed,
             config.restarts, config.goal_ridge) for skill in config.skills for i, p in enumerate(profiles)]
    with profile.phase("trials"):
        batches = map_tasks(_trials, work, jobs, "robot trials (teacher x skill)", progress, backend)
    seconds["trials"] = time.perf_counter() - t2
    executions = [e for b in batches for e in b.executions]
    save_observations(out / "observations.npz", batches)
    dropped = [d for lg in logs for d in lg.dropped]
    finished = [{**d, "teacher": lg.teacher} for lg in logs for d in lg.demos]
    results = assemble_results(cv, executions, calibrations=calibrations, dropped=dropped, seed=config.seed,
                               config=config.as_dict(), demonstrations=finished)
    add_planner_results(results, batches)
    add_judge_results(results, batches)
    if config.benchmark:
        t4 = time.perf_counter()
        with profile.phase("benchmark"):
            scored, runs = run_benchmark(config.skills, config.seed, {(b.teacher, b.skill): b.model
                                                                      for b in batches},
                                         {(t, s): c.threshold for s, per in calibrations.items()
                                          for t, c in per.items()},
                                         jobs, progress, backend)
        save_benchmark_observations(out / "benchmark_observations.npz", runs)
        for skill, entry in scored.items():
            results["skills"][skill]["monitoring_benchmark"] = entry
        seconds["benchmark"] = time.perf_counter() - t4
    beyond_timings: dict[str, Any] = {}
    if beyond is not None:
        t3 = time.perf_counter()
        extra = run_beyond(results, demoset, [p.name for p in profiles], beyond, jobs, progress, backend,
                           profile)
        results["beyond"], beyond_timings = split_timings(extra)
        add_beyond_figures(results)
        seconds["beyond"] = time.perf_counter() - t3
    results["summary"] = build_summary(results)
    seconds["total"] = time.perf_counter() - t0
    return StudyRun(results, demoset, logs, batches, seconds, beyond_timings, profile)
