"""Online monitoring with early stop, and retry on failure, measured on a finished study directory (issue #7).

Run by hand (figures are printed, the sections written as online.json / online.md / online_*.png):

    MUJOCO_GL=egl .venv/bin/python benchmarks/online.py /tmp/sr1 --out /tmp/online \
        --retry-teachers T1 T2 --retry-skill close_box --jobs 2

Early-stop figures are offline: the Table-3 executions' recorded running scores are replayed against
progress thresholds fitted here from each teacher's demonstrations (the study's session stores).
Retry episodes are executed in the simulator for the teachers named with ``--retry-teachers``.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
import warnings
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

import numpy as np

os.environ.setdefault("MUJOCO_GL", "egl")

from keylfd.monitoring.monitor import GOAL_THRESHOLD, ProgressThreshold
from keylfd.monitoring.progress import heldout_running
from keylfd.study.beyond.online import (ABS_MARGIN, PROGRESS_SEED, REL_MARGIN, early_stop_stats,
                                        executions_from_results)
from keylfd.study.beyond.retry import retry_batch, retry_stats
from keylfd.study.seeds import SKILL_CODES, derived_seed
from keylfd.study.report.online import markdown, plot_early, plot_retry
from keylfd.study.results import read_results
from keylfd.teach.store import Store


def load_demos(study: Path, teacher: str, skill: str):
    with Store(study / "sessions" / f"{teacher}.sqlite", recover=False) as store:
        return store.to_demoset(teacher=teacher).filter(skill=skill)


def _heldout(args: tuple) -> tuple[str, str, list[list[float]]]:
    """Held-out running scores of one teacher's demonstrations, seeded as ``progress_threshold`` does."""
    warnings.simplefilter("ignore", RuntimeWarning)
    study, teacher, index, skill, restarts, seed = args
    demos = load_demos(Path(study), teacher, skill)
    runs = heldout_running(demos.goal_sequences(include_goal_only=True), restarts,
                           derived_seed(seed, index, SKILL_CODES[skill], PROGRESS_SEED))
    return teacher, skill, [r.tolist() for r in runs]


def _retry(args: tuple) -> dict:
    warnings.simplefilter("ignore", RuntimeWarning)
    study, teacher, index, skill, n_trials, seed, restarts, tries, tau, thresholds = args
    return retry_batch(teacher, index, skill, load_demos(Path(study), teacher, skill), n_trials, seed,
                       restarts, tries=tries, final_threshold=tau,
                       progress=ProgressThreshold(tuple(thresholds)))


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("study", type=Path, help="a finished study directory (results.json, sessions/)")
    ap.add_argument("--out", type=Path, default=Path("/tmp/online"))
    ap.add_argument("--retry-teachers", nargs="*", default=["T1", "T2"])
    ap.add_argument("--retry-skill", default="close_box")
    ap.add_argument("--tries", type=int, default=3)
    ap.add_argument("--rules", nargs="+", choices=("paper", "calibrated"), default=["paper", "calibrated"],
                    help="end-of-execution log tau the robot's retry decision uses (one retry run per rule)")
    ap.add_argument("--jobs", type=int, default=2)
    args = ap.parse_args(argv)
    results = read_results(args.study / "results.json")
    meta = results["meta"]
    seed = int(meta["seed"])
    restarts, n_trials = int(meta["config"]["restarts"]), int(meta["config"]["n_trials"])
    teachers = list(meta["teachers"])
    skills = sorted(results["skills"])
    executions, calibrated = executions_from_results(results)
    t0 = time.perf_counter()
    work = [(str(args.study), t, teachers.index(t), s, restarts, seed) for s in skills for t in teachers]
    with ProcessPoolExecutor(max_workers=args.jobs) as pool:
        heldout = {(t, s): runs for t, s, runs in pool.map(_heldout, work)}
    print(f"held-out running scores: {len(heldout)} teacher x skill in {time.perf_counter() - t0:.0f} s")
    finals = {"paper": GOAL_THRESHOLD, "calibrated": calibrated}

    def progress_for(rel: float) -> dict:
        return {key: ProgressThreshold.from_running([np.asarray(r) for r in runs], rel_margin=rel,
                                                    abs_margin=ABS_MARGIN) for key, runs in heldout.items()}

    progress = progress_for(REL_MARGIN)
    early = early_stop_stats(executions, progress, finals)
    # Sensitivity (not a tuned choice): the tightest rule that still passes every held-out demonstration.
    tight = early_stop_stats(executions, progress_for(0.0), finals)
    for name, st in (("rel_margin 0.5 (default)", early), ("rel_margin 0 (tightest)", tight)):
        for skill, e in st.items():
            o = e["overall"]
            print(f"early stop {name} {skill}: failures detected early {o['failures_detected_early']}/"
                  f"{o['failures']}, false alarms {o['false_alarms']}/{o['successes']}, accuracy "
                  + ", ".join(f"{r} end {a['end']:.3f} online {a['online']:.3f}"
                              for r, a in o["accuracy"].items()))

    args.out.mkdir(parents=True, exist_ok=True)
    retries: dict = {}
    text = markdown(early, None)
    for rule in args.rules:
        t1 = time.perf_counter()
        work = [(str(args.study), t, teachers.index(t), args.retry_skill, n_trials, seed, restarts,
                 args.tries, finals["paper"] if rule == "paper" else calibrated[(t, args.retry_skill)],
                 progress[(t, args.retry_skill)].thresholds) for t in args.retry_teachers]
        with ProcessPoolExecutor(max_workers=args.jobs) as pool:
            batches = list(pool.map(_retry, work))
        retry = retry_stats(batches, executions)
        retries[rule] = {"stats": retry, "batches": batches}
        print(f"retry ({rule} log tau): {sum(len(b['episodes']) for b in batches)} episodes in "
              f"{time.perf_counter() - t1:.0f} s")
        text += f"\n\nEnd-of-execution log tau of the retry decision: **{rule}**\n\n" + \
            markdown(None, retry, tries=args.tries)
        plot_retry(retry, args.out / f"online_retry_{rule}.png")
    (args.out / "online.json").write_text(json.dumps({"early_stop": early, "early_stop_tight": tight,
                                                      "retry": retries}, indent=1, sort_keys=True))
    (args.out / "online.md").write_text(text)
    plot_early(early, args.out / "online_early.png")
    print(text)
    return 0


if __name__ == "__main__":
    sys.exit(main())
