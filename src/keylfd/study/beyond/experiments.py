"""Beyond the paper (Sec. 4.7, 7.2) on a finished study: early stop, retry, self-improvement, pre-condition.

``keylfd study --improve`` runs these after the paper's study, on the same
teachers, demonstrations and scenes; every gain comes from the learner:

- *early stop* (:mod:`keylfd.study.beyond.online`): each teacher's goal-judge progress
  thresholds (learned with the skill, recorded in the results) replayed on the judge's
  running course scores of the Table-3 executions (the decision after keyframe k needs
  only observations up to k); nothing is refitted;
- *retry* (:mod:`keylfd.study.beyond.retry`): each Table-3 scene again, with the judge's
  early stop and up to ``tries`` plans, the robot deciding from its own judge;
- *self-improvement* (:mod:`keylfd.study.beyond.improve`, run by
  :mod:`keylfd.study.beyond.improve_trials`): practice executions the goal judge accepts refit
  the action model; evaluated on the Table-3 scenes after every round;
- *pre-condition check* (:mod:`keylfd.study.beyond.precondition_trials`): valid scenes and
  scenes already in their goal state or without the object.

Work units are (teacher, skill) pairs mapped over the study's backend; every
seed derives from (seed, teacher, skill, ...), as in the rest of the study.
"""

from __future__ import annotations

import time
from collections.abc import Mapping, Sequence
from dataclasses import asdict, dataclass
from typing import Any

from keylfd.data.demonstration import DemoSet
from keylfd.errors import InvalidChoiceError
from keylfd.ranges import check_int
from keylfd.monitoring.monitor import GOAL_THRESHOLD
from keylfd.study.crossval.thresholds import JUDGE, json_float
from keylfd.execution.planning import DEFAULT_PLANNER
from keylfd.study.beyond import improve, online, retry
from keylfd.study.beyond import precondition_trials as precondition
from keylfd.study.beyond.improve_trials import improvement_batch, improvement_stats
from keylfd.study.parallel import Backend, map_tasks, quiet_worker
from keylfd.study.profile import Profile


@dataclass(frozen=True)
class BeyondConfig:
    """Settings of the beyond-the-paper experiments (recorded in results.json).

    Parameters
    ----------
    rounds, per_round : int
        Self-improvement rounds and practice executions per round.
    tries : int
        At most this many plans per retry episode.
    retry_rule : {"judge", "paper", "calibrated"}
        What tells the retrying robot it is done: the goal judge (default, with its early stop),
        or a log tau of the paper's monitor (no early stop then).
    judge : {"judge", "calibrated", "paper", "strict", "median"}
        What keeps a practice execution: the goal judge (default), or one of the paper's log
        tau rules (see :mod:`keylfd.study.beyond.improve`).
    """

    rounds: int = 3
    per_round: int = 6
    tries: int = 3
    retry_rule: str = "judge"
    judge: str = "judge"

    def __post_init__(self) -> None:
        for name in ("rounds", "per_round", "tries"):
            value = getattr(self, name)
            check_int(value, f"study --improve: {name}", 1)
        if self.retry_rule not in retry.THRESHOLD_RULES:
            raise InvalidChoiceError("retry threshold rule", self.retry_rule, retry.THRESHOLD_RULES)
        if self.judge not in improve.THRESHOLD_RULES:
            raise InvalidChoiceError("self-improvement judge rule", self.judge, improve.THRESHOLD_RULES)

    def as_dict(self) -> dict[str, Any]:
        return asdict(self)


def _retry(args: tuple) -> dict:
    quiet_worker()
    teacher, index, skill, demos, n_trials, seed, restarts, tries, rule, final, table3 = args
    return retry.retry_batch(teacher, index, skill, demos, n_trials, seed, restarts, tries, rule, final,
                             table3=table3)


def _improve(args: tuple) -> dict:
    quiet_worker()
    teacher, index, skill, demos, n_trials, seed, restarts, cfg, before = args
    return improvement_batch(teacher, index, skill, demos, n_trials, seed, restarts, rounds=cfg.rounds,
                             per_round=cfg.per_round, threshold=cfg.judge, before=before)


def _precondition(args: tuple) -> dict:
    quiet_worker()
    teacher, index, skill, demos, seed, restarts = args
    return precondition.precondition_trials(teacher, index, skill, demos, seed, restarts)


def run_beyond(results: Mapping[str, Any], demoset: DemoSet, teachers: Sequence[str], cfg: BeyondConfig,
               jobs: int | None = None, progress: bool = False,
               backend: Backend | None = None, profile: Profile | None = None) -> dict[str, Any]:
    """All four experiments on a finished study; a JSON-serialisable dict (``results["beyond"]``).

    Parameters
    ----------
    results : dict
        The study's results (its Table-3 executions, calibrations and config).
    demoset : DemoSet
        The demonstrations the study kept.
    teachers : sequence of str
        Teacher names in the study's order (a teacher's index seeds its work).
    profile : Profile or None
        Receives one phase per experiment (``beyond.<name>``).
    """
    conf = results["meta"]["config"]
    seed, restarts, n_trials = int(conf["seed"]), int(conf["restarts"]), int(conf["n_trials"])
    skills = list(results["skills"])
    executions, calibrated = online.executions_from_results(results)
    # Retry and self-improvement start from the default planner's plan: its Table-3 scenes are their "one
    # try".
    by_planner = all("execution_by_planner" in e for e in results["skills"].values())
    planned = online.executions_from_results(results, DEFAULT_PLANNER)[0] if by_planner else executions
    pairs = [(t, i, s, demoset.filter(teacher=t, skill=s)) for s in skills for i, t in enumerate(teachers)]
    seconds: dict[str, float] = {}
    profile = profile if profile is not None else Profile()

    t0 = time.perf_counter()
    with profile.phase("beyond.early_stop"):
        by_progress = online.judge_progress(results)
        # A teacher whose judge has no progress thresholds (too few held-out scores) has no early stop.
        watched = [e for e in executions if (e.teacher, e.skill) in by_progress and e.judge is not None]
        early = online.early_stop_stats(watched, by_progress,
                                        {"judge": JUDGE, "paper": GOAL_THRESHOLD, "calibrated": calibrated})
    for skill in early:
        early[skill]["unwatched"] = sorted({e.teacher for e in executions if e.skill == skill} -
                                           {e.teacher for e in watched if e.skill == skill})
    seconds["early_stop"] = time.perf_counter() - t0

    t0 = time.perf_counter()
    keys = [(t, s) for t, _, s, _ in pairs]
    final = {key: (None if cfg.retry_rule == "judge" else
                   GOAL_THRESHOLD if cfg.retry_rule == "paper" else calibrated[key]) for key in keys}
    mine = {key: [e for e in planned if (e.teacher, e.skill) == key] for key in keys}
    with profile.phase("beyond.retry"):
        episodes = map_tasks(_retry, [(t, i, s, d, n_trials, seed, restarts, cfg.tries, cfg.retry_rule,
                                       final[(t, s)], mine[(t, s)] if by_planner else [])
                                      for t, i, s, d in pairs], jobs,
                             "retry episodes (teacher x skill)", progress, backend)
    retried = retry.retry_stats(episodes, planned)
    seconds["retry"] = time.perf_counter() - t0

    t0 = time.perf_counter()
    table3 = {(e.teacher, e.skill): [] for e in planned}
    for e in planned:
        table3[(e.teacher, e.skill)].append({"trial": e.trial, "pose": e.pose, "success": e.success,
                                             "log_likelihood": json_float(e.log_likelihood),
                                             "quantities": {k: json_float(v)
                                                            for k, v in e.quantities.items()}})
    with profile.phase("beyond.improvement"):
        batches = map_tasks(_improve, [(t, i, s, d, n_trials, seed, restarts, cfg, table3.get((t, s)))
                                       for t, i, s, d in pairs], jobs, "self-improvement (teacher x skill)",
                            progress, backend)
    improvement = improvement_stats(batches)
    seconds["improvement"] = time.perf_counter() - t0

    t0 = time.perf_counter()
    with profile.phase("beyond.precondition"):
        records = map_tasks(_precondition, [(t, i, s, d, seed, restarts) for t, i, s, d in pairs], jobs,
                            "pre-condition scenes (teacher x skill)", progress, backend)
    pre = precondition.precondition_stats(records)
    seconds["precondition"] = time.perf_counter() - t0

    return {"settings": cfg.as_dict(), "early_stop": early, "retry": retried, "retry_episodes": episodes,
            "improvement": improvement, "improvement_batches": batches, "precondition": pre,
            "precondition_records": records, "_seconds": seconds}


def split_timings(value: Any) -> tuple[Any, dict[str, Any]]:
    """(value without any ``*seconds*`` keys, those keys by dotted path).

    Wall-clock figures stay out of results.json (same seed, same bytes).
    """
    timings: dict[str, Any] = {}

    def strip(v: Any, path: str) -> Any:
        if isinstance(v, Mapping):
            out = {}
            for k, x in v.items():
                if "seconds" in str(k):
                    timings[f"{path}{k}"] = x
                else:
                    out[k] = strip(x, f"{path}{k}.")
            return out
        if isinstance(v, list):
            return [strip(x, f"{path}{i}.") for i, x in enumerate(v)]
        return v

    return strip(value, ""), timings
