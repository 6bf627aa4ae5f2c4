"""The monitoring benchmark's executions, no goal models: what physics says of every variant (run by hand).

    MUJOCO_GL=egl .venv/bin/python benchmarks/benchmark_variants.py [--seed 0] [--jobs 2]
        [--skills close_box pour] [--variants nudged rim]

Executes the items of :func:`keylfd.study.trials.benchmark.benchmark_items` (all of
them, or only those of ``--variants``) exactly as the study's benchmark phase does
(:func:`~keylfd.study.trials.benchmark.run_benchmark_item` over worker processes) and
prints, per execution, the physics label and the predicate's quantities (close_box:
lid angle, box shift and tilt; pour: beans in the bowl, in the cup, spilled), then per
variant how many executions physics labelled a success, and the wall time of the
executions (the benchmark phase's time, less its scoring, which takes milliseconds).
"""

from __future__ import annotations

import argparse
import time
from collections import defaultdict

from keylfd.study.parallel import map_tasks
from keylfd.study.trials.benchmark import benchmark_items, run_benchmark_item

#: The predicate's quantities printed per skill.
SHOWN = {"close_box": ("lid_angle_deg", "box_shift_m", "box_tilt_deg"),
         "pour": ("beans_in_bowl", "beans_in_cup", "beans_spilled")}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--jobs", type=int, default=2)
    ap.add_argument("--skills", nargs="+", default=["close_box", "pour"])
    ap.add_argument("--variants", nargs="*", default=None, help="only these variants (default: all)")
    args = ap.parse_args()
    items = [i for i in benchmark_items(args.skills, args.seed)
             if args.variants is None or i[3] in args.variants]
    t0 = time.perf_counter()
    runs = map_tasks(run_benchmark_item, items, args.jobs, "benchmark executions", False)
    seconds = time.perf_counter() - t0
    per_variant: dict[tuple[str, str], list[bool]] = defaultdict(list)
    for r in runs:
        q = ", ".join(f"{k} {r.quantities.get(k, float('nan')):.3g}" for k in SHOWN.get(r.skill, ()))
        print(f"{r.skill:9s} pose {r.pose} #{r.index:2d} {r.variant:10s} "
              f"{'success' if r.success else 'failure'}  {q}  ({len(r.observations)} observations)")
        per_variant[(r.skill, r.variant)].append(r.success)
    for (skill, variant), labels in per_variant.items():
        print(f"{skill} {variant}: {sum(labels)}/{len(labels)} successes by physics")
    print(f"{len(runs)} executions, {args.jobs} jobs: {seconds:.0f} s")


if __name__ == "__main__":
    main()
