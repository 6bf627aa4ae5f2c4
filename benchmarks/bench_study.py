"""Benchmark of ``keylfd study``: the reduced and (with ``--default``) the default study, phase by phase.

Each study runs as a user runs it, ``keylfd study ... --no-progress`` in a fresh process, and its
``timings.json`` profile (:mod:`keylfd.study.profile`) is printed as a table: per phase the wall
seconds, the CPU seconds its worker tasks used (summed over workers: the work done, whatever else
the machine runs), the HMM selections run and those whose result was already known (content-keyed,
:mod:`keylfd.tally`), the selections that repeated a computation made before, single Baum-Welch
fits, the seconds inside goal-ridge searches, and the goal judges fitted, known already and the
seconds inside their fits.  The load average before and after is printed beside, since wall time on
a shared machine says little without it.  The default study takes about 6 minutes on 2 idle cores
(20 when this VM's cores are in their slow state).

    MUJOCO_GL=egl python benchmarks/bench_study.py [--default] [--seed 1] [--jobs N] [--out DIR]
"""

from __future__ import annotations

import argparse
import datetime
import json
import os
import platform
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from rich.console import Console
from rich.table import Table

#: The studies: name -> the ``keylfd study`` arguments.  "reduced" is the README's second-seed study.
STUDIES: dict[str, list[str]] = {"quick": ["--quick"], "reduced": ["--teachers", "4", "--trials", "3"],
                                 "default": []}


def run_study(name: str, seed: int, out: Path, jobs: int | None) -> tuple[dict, float]:
    """Run one study in a fresh process; (its timings.json, whole-process wall seconds)."""
    args = ["study", *STUDIES[name], "--seed", str(seed), "--out", str(out), "--no-progress"]
    if jobs is not None:
        args += ["--jobs", str(jobs)]
    t0 = time.perf_counter()
    subprocess.run([sys.executable, "-c", "import sys; from keylfd.cli import main; sys.exit(main())", *args],
                   check=True, stdout=subprocess.DEVNULL, env={**os.environ, "MUJOCO_GL": "egl"})
    return json.loads((out / "timings.json").read_text()), time.perf_counter() - t0


def _fits(p: dict, kind: str, field: str = "calls") -> float:
    return p["fits"].get(kind, {}).get(field, 0)


def print_profile(name: str, timings: dict, seconds: float, load: tuple[str, str], console: Console) -> None:
    table = Table(title=f"{name} study: {seconds:.0f} s whole process (load average {load[0]} before, "
                        f"{load[1]} after)", title_justify="left")
    for h in ("phase", "wall s", "task CPU s", "select_bic run", "known", "repeats", "Baum-Welch",
              "ridge searches", "ridge s", "goal judges"):
        table.add_column(h, justify="left" if h == "phase" else "right")
    for phase, p in timings["profile"]["phases"].items():
        table.add_row(phase, f"{p['seconds']:.1f}", f"{_fits(p, 'task_cpu', 'seconds'):.1f}",
                      str(_fits(p, "select_bic")), str(_fits(p, "select_bic_reused")),
                      str(_fits(p, "select_bic", "redundant")), str(_fits(p, "baum_welch")),
                      f"{_fits(p, 'choose_ridge')} (+{_fits(p, 'choose_ridge_reused')} known)",
                      f"{_fits(p, 'choose_ridge', 'seconds'):.1f}",
                      f"{_fits(p, 'goal_judge')} (+{_fits(p, 'goal_judge_reused')} known), "
                      f"{_fits(p, 'goal_judge', 'seconds'):.1f} s")
    console.print(table)
    planners = timings.get("trials_by_planner", {})
    if planners:
        console.print("robot trials by planner (wall s, summed over workers): "
                      + ", ".join(f"{k} {v:.1f}" for k, v in planners.items()))


def _load() -> str:
    return " ".join(f"{x:.1f}" for x in os.getloadavg())


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--default", action="store_true", help="also the default study (~6 min on 2 cores)")
    parser.add_argument("--quick", action="store_true", help="the --quick study instead of the reduced one")
    parser.add_argument("--seed", type=int, default=1)
    parser.add_argument("--jobs", type=int, default=None)
    parser.add_argument("--out", default=None, help="keep the studies' output here (default: a temp dir)")
    args = parser.parse_args()
    # the table has ten columns: wide enough for them also when the output is a file or a pipe
    console = Console(width=None if sys.stdout.isatty() else 150)
    console.print(f"{datetime.datetime.now(datetime.timezone.utc):%Y-%m-%d %H:%M} UTC, {platform.node()}, "
                  f"{os.cpu_count()} cores, {platform.processor() or platform.machine()}, "
                  f"Python {platform.python_version()}")
    names = ["quick" if args.quick else "reduced"] + (["default"] if args.default else [])
    with tempfile.TemporaryDirectory() as tmp:
        root = Path(args.out or tmp)
        for name in names:
            before = _load()
            timings, seconds = run_study(name, args.seed, root / name, args.jobs)
            print_profile(name, timings, seconds, (before, _load()), console)
    return 0


if __name__ == "__main__":
    sys.exit(main())
