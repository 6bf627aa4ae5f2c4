"""Pre-condition check accuracy on valid and invalid scenes, from a study's session stores (run by hand).

For each teacher's store (``DIR/sessions/T<k>.sqlite``, teacher index = k - 1 as in the study) and
skill: learn the skill and its pre-condition check from the teacher's demonstrations, judge the
normal scene (valid) and the done / object-absent scenes (invalid) from one camera frame each, and
print the per-scene scores and the report table.

    MUJOCO_GL=egl .venv/bin/python benchmarks/precondition.py /tmp/sr1/sessions --teachers T1,T2,T3,T4
"""

from __future__ import annotations

import argparse
import json
import time
import warnings
from pathlib import Path

from keylfd.study.beyond.precondition_trials import precondition_stats, precondition_trials

from keylfd.study.report.precondition import markdown
from keylfd.teach.store import Store


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("sessions", type=Path, help="folder of per-teacher session stores (T<k>.sqlite)")
    parser.add_argument("--teachers", default="T1,T2,T3,T4")
    parser.add_argument("--skills", default="close_box,pour")
    parser.add_argument("--restarts", type=int, default=10)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--json", type=Path, default=None, help="also write the records here")
    args = parser.parse_args()
    warnings.simplefilter("ignore")
    records = []
    for teacher in args.teachers.split(","):
        index = int(teacher.lstrip("T")) - 1
        with Store(args.sessions / f"{teacher}.sqlite", recover=False) as store:
            ds = store.to_demoset(teacher=teacher)
        for skill in args.skills.split(","):
            t0 = time.perf_counter()
            rec = precondition_trials(teacher, index, skill, ds.filter(skill=skill), args.seed, args.restarts)
            records.append(rec)
            error = ": " + rec["error"] if rec["error"] else ""
            print(f"{teacher} {skill} ({time.perf_counter() - t0:.1f} s){error}")
            for rule, chk in rec["checks"].items():
                print(f"   {rule}: threshold {chk['threshold']:.1f}, "
                      f"ratio threshold {chk['ratio_threshold']}, fallback {chk['fallback']}")
            for s in rec["scenes"]:
                cells = []
                for rule, r in s["rules"].items():
                    score = "-" if r["score"] is None else f"{r['score']:.1f}"
                    ratio = "" if r["ratio"] is None else f"/{r['ratio']:.1f}"
                    cells.append(f"{rule} {'ok ' if r['accepted'] else 'rej'} {score}{ratio}")
                found = "" if s["found"] else " NOT FOUND"
                print(f"   {s['kind']:6s} pose {s['pose']} valid={s['valid']!s:5s} "
                      f"goal_holds={s['goal_holds']!s:5s}{found} | " + " | ".join(cells))
    print()
    print(markdown(precondition_stats(records)))
    if args.json is not None:
        args.json.write_text(json.dumps(records, indent=1))


if __name__ == "__main__":
    main()
