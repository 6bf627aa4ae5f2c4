"""Execution success of every planner on a finished study's demonstrations (run by hand).

Re-learns each teacher's skills from ``DIR/sessions/*.sqlite`` exactly as the study does and executes the
Table-3 scenes with every planner of :data:`keylfd.execution.planning.PLANNERS`
(:func:`keylfd.study.trials.trial.run_trials`; the study itself runs Alg. 1 and the default only), then
prints success per planner and skill and the failure causes.  Usage::

    MUJOCO_GL=egl python benchmarks/planners.py DIR [--trials 3] [--seed 0] [--restarts 10] [--jobs 2]
        [--planners alg1 coverage ...] [--only T1 T2 ...] [--skills pour]

``--only`` runs some of the teachers (each keeps its index among all the study's teachers, so its seeds
are the study's); ``alg1`` is always run (the study's Table 3).
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from keylfd.execution.planning import PLANNERS
from keylfd.study.parallel import map_tasks, quiet_worker
from keylfd.study.trials.planner_results import planner_block
from keylfd.study.trials.trial import TrialBatch, run_trials
from keylfd.study.run import read_sessions


def _trials(args: tuple) -> TrialBatch:
    quiet_worker()
    teacher, index, skill, demos, n_trials, seed, restarts, names = args
    return run_trials(teacher, skill, demos, n_trials, seed, index, restarts, planner_names=names)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("dir")
    ap.add_argument("--trials", type=int, default=3)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--restarts", type=int, default=10)
    ap.add_argument("--jobs", type=int, default=2)
    ap.add_argument("--skills", nargs="+", default=["close_box", "pour"])
    ap.add_argument("--planners", nargs="+", default=list(PLANNERS), choices=PLANNERS)
    ap.add_argument("--only", nargs="+", help="these teachers only (e.g. T1 T2)")
    ap.add_argument("--json", help="write the per-planner blocks here")
    args = ap.parse_args()
    teachers, demoset = read_sessions(args.dir)
    work = [(t, i, skill, demoset.filter(teacher=t, skill=skill), args.trials, args.seed,
             args.restarts, tuple(args.planners)) for skill in args.skills for i, t in enumerate(teachers)
            if not args.only or t in args.only]
    batches = map_tasks(_trials, work, args.jobs, "trials (teacher x skill)", True)
    out = {}
    for skill in args.skills:
        names = batches[0].by_planner.keys()
        out[skill] = {n: planner_block([e for b in batches if b.skill == skill for e in b.by_planner[n]])
                      for n in names}
        for n, block in out[skill].items():
            o = block["overall"]
            per = " ".join(f"{t}:{r['successes']}/{r['trials']}" for t, r in block["per_teacher"].items())
            causes = {}
            for e in block["executions"]:
                if e["failure_cause"]:
                    causes[e["failure_cause"]] = causes.get(e["failure_cause"], 0) + 1
            print(f"{skill:9s} {n:9s} {o['successes']}/{o['trials']} = {o['rate']:.3f}  [{per}]  "
                  f"causes {causes}")
    if args.json:
        Path(args.json).write_text(json.dumps(out, indent=1))


if __name__ == "__main__":
    main()
