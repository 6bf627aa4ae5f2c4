"""How the goal model's ridge sets the scale of held-out log-likelihoods and the monitoring figures.

Run by hand.

``loo``: for each teacher's session store written by ``keylfd study --out DIR`` (``DIR/sessions/*.sqlite``),
leave one demonstration out, learn the goal model (BIC, ``--restarts``) on the rest with each ``reg_covar``,
and print the median held-out log-likelihood per teacher and the fraction accepted at log tau = -500.

``rescore``: re-learn every teacher's skill as the study's trials did (same seeds) with a given goal ridge
("auto" = chosen from the demonstrations, or a number), calibrate tau_c as the study does, and re-score the
recorded Table-3 observations (``DIR/observations.npz``) and, if present, the monitoring benchmark's
(``DIR/benchmark_observations.npz``): no execution is re-run.  ``--table2`` also re-runs Table 2's folds.

    .venv/bin/python benchmarks/goal_ridge.py loo report --skill close_box [--teachers 4]
    .venv/bin/python benchmarks/goal_ridge.py rescore report --ridge 0.001 [--table2 --jobs 2] \
        [--out rescore.json]
"""

from __future__ import annotations

import argparse
import json
import warnings
from pathlib import Path

import numpy as np

from keylfd.data.demonstration import DemoSet
from keylfd.errors import KeylfdError
from keylfd.hmm import select_bic
from keylfd.monitoring.monitor import GOAL_THRESHOLD
from keylfd.study.crossval.analysis import cross_validate, teacher_calibrations
from keylfd.study.trials.benchmark import BenchmarkRun, score_benchmark
from keylfd.cli.study import goal_ridge_arg
from keylfd.study.results import read_results
from keylfd.study.seeds import SKILL_CODES, derived_seed
from keylfd.study.trials.trial import learn_skill
from keylfd.teach.store import Store


def loo(args: argparse.Namespace) -> None:
    stores = sorted((args.study / "sessions").glob("*.sqlite"))[: args.teachers]
    sets = {}
    for db in stores:
        with Store(db, recover=False) as store:
            try:
                sets[db.stem] = store.to_demoset(skill=args.skill).goal_sequences()
            except KeylfdError as err:
                print(f"{db.name}: skipped ({err})")
    print(f"{args.skill}: teachers {', '.join(sets)}")
    for ridge in (float(r) for r in args.ridges.split(",")):
        medians, accepted = [], []
        for seqs in sets.values():
            held_out = []
            for i in range(len(seqs)):
                model, _ = select_bic(seqs[:i] + seqs[i + 1:], restarts=args.restarts, random_state=0,
                                      reg_covar=ridge)
                held_out.append(model.score(seqs[i]))
            medians.append(float(np.median(held_out)))
            accepted.extend(s >= GOAL_THRESHOLD for s in held_out)
        print(f"reg_covar={ridge:g}: median held-out log-likelihood per teacher "
              f"{np.round(medians, 0).tolist()}; accepted at -500: {np.mean(accepted):.0%}")


def _accuracy(ll: np.ndarray, labels: np.ndarray, tau: np.ndarray) -> float:
    return float(np.mean((ll >= tau) == labels))


def rescore(args: argparse.Namespace) -> dict:
    results = read_results(args.study / "results.json")
    conf = results["meta"]["config"]
    seed, restarts = int(conf["seed"]), int(conf["restarts"])
    teachers = sorted(p.stem for p in (args.study / "sessions").glob("*.sqlite"))
    ridge = goal_ridge_arg(args.ridge)
    demos = []
    for t in teachers:
        with Store(args.study / "sessions" / f"{t}.sqlite", recover=False) as store:
            demos.extend(d for d in store.to_demoset(teacher=t) if d.skill in results["skills"])
    demoset = DemoSet(demos)
    cal = teacher_calibrations(demoset, "all", skills=list(results["skills"]), restarts=restarts, seed=seed,
                               n_jobs=args.jobs, goal_ridge=ridge)
    with np.load(args.study / "observations.npz", allow_pickle=False) as npz:
        table3 = {k: npz[k] for k in npz.files}
    bench_path = args.study / "benchmark_observations.npz"
    bench = {}
    if bench_path.exists():
        with np.load(bench_path, allow_pickle=False) as npz:
            bench = {k: npz[k] for k in npz.files}
    out: dict = {"ridge": args.ridge, "skills": {}}
    if args.table2:  # Table 2 again (every fold refitted with this ridge): the slow part
        cv = cross_validate(demoset, skills=list(results["skills"]), restarts=restarts, seed=seed,
                            n_jobs=args.jobs, goal_ridge=ridge)
        out["table2_all"] = {s: {a: cv[s][a]["all"]["average"] for a in ("table2a", "table2b")} for s in cv}
        print(f"Table 2 All averages with ridge={args.ridge}: {out['table2_all']}")
    for skill, entry in results["skills"].items():
        models, ridges = {}, {}
        for i, t in enumerate(teachers):
            model = learn_skill(demoset.filter(teacher=t, skill=skill), restarts,
                                derived_seed(seed, i, SKILL_CODES[skill], 99), ridge)
            models[t], ridges[t] = model, float(model.goal_model.reg_covar)
        taus = {t: cal[skill][t].threshold for t in teachers}
        execs = entry["executions"]
        observed = [table3[f"{e['teacher']}/{skill}/{e['trial']}"] for e in execs]
        ll = np.array([models[e["teacher"]].monitor(obs).log_likelihood if len(obs) else -np.inf
                       for e, obs in zip(execs, observed)])
        labels = np.array([e["success"] for e in execs], dtype=bool)
        tau_c = np.array([taus[e["teacher"]] for e in execs])
        res = {"ridges": ridges, "tau_c": taus,
               "table3_monitoring": {"paper": _accuracy(ll, labels, np.full(len(ll), GOAL_THRESHOLD)),
                                     "calibrated": _accuracy(ll, labels, tau_c),
                                     "baseline": float(max(labels.mean(), 1 - labels.mean()))}}
        runs = []
        for key, obs in bench.items():
            s, pose, index, variant, ok = key.split("/")
            if s == skill:
                runs.append(BenchmarkRun(s, int(pose), int(index), variant, bool(int(ok)), obs))
        if runs:
            b = score_benchmark(runs, models, taus)
            res["benchmark"] = {"median_auc": b["median_auc"], "accuracy": b["accuracy"],
                                "per_teacher": b["per_teacher"], "n_success": b["n_success"],
                                "n_failure": b["n_failure"]}
        out["skills"][skill] = res
        print(f"{skill} ridge={args.ridge}: ridges {ridges}; Table 3 monitoring {res['table3_monitoring']}")
        if runs:
            per_teacher = {t: v['auc'] for t, v in res['benchmark']['per_teacher'].items()}
            print(f"  benchmark median AUC {res['benchmark']['median_auc']}, "
                  f"accuracy {res['benchmark']['accuracy']}, per-teacher AUC {per_teacher}")
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    sub = parser.add_subparsers(dest="mode", required=True)
    p = sub.add_parser("loo", help="held-out log-likelihood per ridge")
    p.add_argument("study", type=Path, help="a study's output directory (with sessions/)")
    p.add_argument("--skill", default="close_box")
    p.add_argument("--teachers", type=int, default=4, help="how many teachers' stores to use")
    p.add_argument("--restarts", type=int, default=3)
    p.add_argument("--ridges", default="1e-3,1e-2,1e-1,0.3,1,3")
    p = sub.add_parser("rescore", help="Table 3 and benchmark monitoring re-scored with another goal ridge")
    p.add_argument("study", type=Path,
                   help="a study's output directory (results.json, observations, sessions/)")
    p.add_argument("--ridge", default="auto", help="'auto' or a number")
    p.add_argument("--jobs", type=int, default=1)
    p.add_argument("--table2", action="store_true",
                   help="also re-run Table 2's cross-validation with this ridge")
    p.add_argument("--out", type=Path, default=None, help="write the figures as JSON here")
    args = parser.parse_args()
    warnings.simplefilter("ignore")
    if args.mode == "loo":
        loo(args)
    else:
        out = rescore(args)
        if args.out is not None:
            args.out.write_text(json.dumps(out, indent=1) + "\n")


if __name__ == "__main__":
    main()
