"""Self-improvement on a finished study's demonstrations: execution success before/after, spent, precision.

Run by hand (reads the predicate only after improvement, for evaluation and audit):

    MUJOCO_GL=egl .venv/bin/python benchmarks/improve.py /tmp/sr1 --teachers T1 T2 --skills close_box \\
        --rounds 3 --per-round 6 --jobs 2 --out /tmp/improve.json

Teacher Ti has teacher index i - 1 (the study's order); seeds as in the study (``--seed``).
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


def _one(args: tuple) -> dict:
    warnings.simplefilter("ignore", RuntimeWarning)
    os.environ.setdefault("MUJOCO_GL", "egl")
    from keylfd.study.beyond.improve_trials import improvement_batch
    from keylfd.teach.store import Store

    study, teacher, index, skill, kw = args
    with Store(Path(study) / "sessions" / f"{teacher}.sqlite", recover=False) as s:
        demos = s.to_demoset(teacher=teacher).filter(skill=skill)
    return improvement_batch(teacher, index, skill, demos, **kw)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("study", type=Path)
    ap.add_argument("--teachers", nargs="+", default=["T1", "T2"])
    ap.add_argument("--skills", nargs="+", default=["close_box"])
    ap.add_argument("--rounds", type=int, default=3)
    ap.add_argument("--per-round", type=int, default=6)
    ap.add_argument("--threshold", default="paper", help="calibrated, paper, strict, median or a number")
    ap.add_argument("--keep-best", type=int, default=2)
    ap.add_argument("--weight", type=int, default=2)
    ap.add_argument("--scale", type=float, default=1.0)
    ap.add_argument("--trials", type=int, default=5)
    ap.add_argument("--fresh", type=int, default=0)
    ap.add_argument("--restarts", type=int, default=10)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--jobs", type=int, default=1)
    ap.add_argument("--out", type=Path)
    ap.add_argument("--plot", type=Path)
    a = ap.parse_args(argv)
    try:
        threshold: str | float = float(a.threshold)
    except ValueError:
        threshold = a.threshold
    kw = dict(n_trials=a.trials, seed=a.seed, restarts=a.restarts, rounds=a.rounds, per_round=a.per_round,
              threshold=threshold, n_fresh=a.fresh, scale=a.scale, weight=a.weight, keep_best=a.keep_best)
    work = [(a.study, t, int(t.lstrip("T")) - 1, s, kw) for s in a.skills for t in a.teachers]
    t0 = time.perf_counter()
    if a.jobs > 1:
        with ProcessPoolExecutor(a.jobs) as pool:
            batches = list(pool.map(_one, work))
    else:
        batches = [_one(w) for w in work]
    from keylfd.study.report.improve import markdown, plot_before_after
    from keylfd.study.beyond.improve_trials import improvement_stats

    stats = improvement_stats(batches)
    print(markdown(stats))
    for b in batches:
        practice = " ".join(f"{p['pose']}{'K' if p['kept'] else '-'}"
                            f"{'' if p['success'] is None else int(p['success'])}" for p in b["practice"])
        print(b["teacher"], b["skill"], "tau", b["threshold"], "practice:", practice, f"{b['seconds']:.0f}s",
              file=sys.stderr)
    print(f"wall time {time.perf_counter() - t0:.0f} s", file=sys.stderr)
    if a.out:
        a.out.write_text(json.dumps({"stats": stats, "batches": batches}, indent=1))
    if a.plot:
        plot_before_after(stats, a.plot)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
