"""``keylfd study``: the whole simulated user study, printed beside the paper's Tables 2 and 3.

``keylfd study [--teachers 8] [--trials 5] [--seed S] [--restarts 10] [--quick] [--out report/] [--jobs N]
[--ray auto|ADDRESS] [--goal-ridge auto|RIDGE] [--no-benchmark]``

Writes ``OUT/results.json`` (same seed -> same bytes), the CSV tables, figures,
``report.md`` / ``report.html``, the teachers' session stores under
``OUT/sessions/`` and ``OUT/timings.json`` (wall-clock figures of this run, kept out of
results.json so that it stays reproducible: ``seconds`` per step, ``profile`` per phase with its
HMM fit counts (:mod:`keylfd.study.profile`), ``trials_by_planner``, per demonstration and trial).
"""

from __future__ import annotations

import argparse
import dataclasses
import json
from pathlib import Path

from keylfd.ranges import int_arg, seed_arg


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("study",
                       help="run the simulated user study (teachers, cross-validation, robot trials)",
                       description="Simulated naive teachers demonstrate close_box and pour; "
                                   "cross-validation (Table 2), robot trials and goal monitoring (Table 3); "
                                   "report beside the paper.")
    p.add_argument("--teachers", type=int_arg(2, 8), default=8,
                   help="number of simulated teachers, 2..8 (default 8)")
    p.add_argument("--trials", type=int_arg(1, 100), default=5,
                   help="robot trials per teacher and skill, 1..100 (default 5)")
    p.add_argument("--seed", type=seed_arg, default=0, help="root seed, 0..2**32-1 (default 0)")
    p.add_argument("--restarts", type=int_arg(1, 1000), default=10,
                   help="Baum-Welch restarts per number of states, 1..1000 (default 10)")
    p.add_argument("--quick", action="store_true",
                   help="reduced study: 2 teachers, close_box, 2 trials, 2 restarts, no practice")
    p.add_argument("--out", default="report", help="output directory (default report/)")
    p.add_argument("--jobs", type=int_arg(1, 1024), default=None,
                   help="worker processes, or Ray tasks in flight, 1..1024 (default: all cores / the "
                        "cluster's CPUs)")
    p.add_argument("--no-progress", action="store_true", help="no progress bars")
    p.add_argument("--ray", metavar="auto|ADDRESS", default=None,
                   help="run the same tasks on Ray (needs keylfd[ray]): 'auto' = the cluster in RAY_ADDRESS, "
                        "else a private local instance on 127.0.0.1; ADDRESS = a running cluster (HOST:PORT "
                        "or ray://...) whose nodes share the --out directory. Same seed, same results as "
                        "worker processes")
    p.add_argument("--goal-ridge", default="auto", metavar="auto|RIDGE",
                   help="the goal models' reg_covar: 'auto' = chosen from each training set by held-out "
                        "likelihood (default), or a number (e.g. 0.001, the old fixed ridge)")
    p.add_argument("--no-benchmark", action="store_true", help="skip the monitoring benchmark")
    p.add_argument("--improve", action="store_true",
                   help="also run what goes beyond the paper on the same teachers and scenes: early stop, "
                        "retry, self-improvement with the goal judge as the objective, pre-condition check")
    p.add_argument("--rounds", type=int_arg(1, 100), default=3,
                   help="self-improvement rounds with --improve, 1..100 (default 3)")
    p.add_argument("--tries", type=int_arg(1, 100), default=3,
                   help="plans per retry episode with --improve, 1..100 (default 3)")
    p.set_defaults(func=cmd_study)


def goal_ridge_arg(text: str) -> float | str:
    """``--goal-ridge``: "auto" or a number (checked by :class:`keylfd.study.run.StudyConfig`)."""
    if text == "auto":
        return text
    try:
        return float(text)
    except ValueError:
        from keylfd.errors import DataError

        raise DataError(f"--goal-ridge: expected 'auto' or a number > 0, got {text!r}") from None


def cmd_study(args: argparse.Namespace) -> int:
    from rich.console import Console

    from keylfd.study.beyond.experiments import BeyondConfig
    from keylfd.study.trials.overlays import scene_overlays
    from keylfd.study.parallel import open_backend
    from keylfd.study.profile import Profile
    from keylfd.study.report.write import write_report
    from keylfd.study.run import StudyConfig, quick_config, run_study

    ridge = goal_ridge_arg(args.goal_ridge)
    if args.quick:
        config = dataclasses.replace(quick_config(args.seed), goal_ridge=ridge)
    else:
        config = StudyConfig(n_teachers=args.teachers, n_trials=args.trials, seed=args.seed,
                             restarts=args.restarts, goal_ridge=ridge, benchmark=not args.no_benchmark)
    beyond = BeyondConfig(rounds=args.rounds, tries=args.tries) if args.improve else None
    console = Console()
    profile = Profile()
    with open_backend(args.ray) as backend:
        run = run_study(config, args.out, jobs=args.jobs, progress=not args.no_progress, backend=backend,
                        beyond=beyond, profile=profile)
    with profile.phase("overlays"):
        # the trials' skills: the overlay draws the same action models (same demonstrations and seed)
        learned = {(b.teacher, b.skill): b.model for b in run.batches}
        overlays = scene_overlays(run.demoset, [lg.teacher for lg in run.logs], config.skills, config.seed,
                                  config.restarts, models=learned)
    with profile.phase("report"):
        write_report(run.results, args.out, scenes=overlays, show=True, console=console,
                     profile=profile.as_dict())
    timings = {"seconds": run.seconds, "profile": profile.as_dict(),
               "trials_by_planner": planner_seconds(run),
               "demonstrations": [{"teacher": lg.teacher, **t} for lg in run.logs for t in lg.timings],
               "trials": [{"teacher": b.teacher, "skill": b.skill, "learn_seconds": b.learn_seconds, **n}
                          for b in run.batches for n in b.notes], "beyond": run.beyond_timings}
    Path(args.out, "timings.json").write_text(json.dumps(timings, indent=1) + "\n")
    session_table(run.logs, console)
    n_drop = sum(len(e["dropped"]) for e in run.results["skills"].values())
    console.print(f"{len(run.demoset)} demonstrations kept, {n_drop} dropped; "
                  f"{sum(len(b.executions) for b in run.batches)} robot trials; {run.seconds['total']:.0f} s "
                  f"(collect {run.seconds['collect']:.0f}, cross-validation "
                  f"{run.seconds['cross_validation']:.0f}, trials {run.seconds['trials']:.0f}"
                  + (f", benchmark {run.seconds['benchmark']:.0f})" if "benchmark" in run.seconds else ")"))
    console.print(f"report written to {args.out}/")
    return 0


def planner_seconds(run) -> dict[str, float]:
    """Wall seconds of the robot trials per planner, summed over every trial (0 for an execution shared)."""
    out: dict[str, float] = {}
    for b in run.batches:
        for note in b.notes:
            for name, s in note.get("planner_seconds", {}).items():
                out[name] = out.get(name, 0.0) + s
    return {k: round(v, 3) for k, v in out.items()}


def session_table(logs, console) -> None:
    """A rich table of the demonstrations dropped (a keyframe unusable) or redone (seen to fail)."""
    from rich.table import Table

    rows = [(d.teacher, d.skill, d.kind or "", "dropped", d.reason)
            for lg in logs for d in (*lg.practice_dropped, *lg.dropped)]
    rows += [(lg.teacher, d["skill"], d["kind"], f"redone (pose {d['pose']})", f"the teacher saw {d['seen']}")
             for lg in logs for d in lg.demos if not d["kept"]]
    if not rows:
        console.print("No demonstration dropped or redone.")
        return
    table = Table(title="Demonstrations dropped or redone", title_justify="left")
    for h in ("teacher", "skill", "kind", "what", "why"):
        table.add_column(h, overflow="fold")
    for r in sorted(rows, key=lambda r: (r[0], r[1])):
        table.add_row(*r)
    console.print(table)
