"""Does a learner that treats a symmetric hand's two yaws as one pose plan better? (run by hand)

close_box is done with the closed two-finger hand, the same pose after a half turn about its tool
z-axis; a teacher guiding it may turn it either way (to spare the wrist), and the action HMM then
sees two orientations where physics sees one.  For each teacher of ``DIR/sessions/*.sqlite`` this
learns the skill twice, from the kinesthetic keyframes as recorded and with every keyframe's
orientation put on one of its two yaws (:func:`keylfd.execution.poses.half_turn_canonical`), and runs
the study's Table-3 scenes with the given planners (as :func:`keylfd.study.trials.trial.run_trials`
does, with its seeds, without Alg. 1 unless asked).  Prints, per teacher, how many keyframes were
turned, the number of action states and the successes each way (a plan that cannot be made counts as
failed: close_box untouched is).  Usage::

    MUJOCO_GL=egl python benchmarks/half_turn.py DIR [--trials 5] [--seed 0] [--planners coverage split]
        [--skill close_box] [--jobs 2] [--json OUT]
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np

from keylfd.data.demonstration import DemoSet, Demonstration, Keyframe
from keylfd.execution import poses
from keylfd.execution.planning import PLANNERS
from keylfd.errors import KeylfdError
from keylfd.study.parallel import map_tasks, quiet_worker
from keylfd.study.seeds import SKILL_CODES, derived_seed
from keylfd.study.trials.trial import learn_skill, planner_named, run_trial, trial_pose
from keylfd.study.run import read_sessions


def canonical(demos: DemoSet) -> tuple[DemoSet, int]:
    """``demos`` with every kinesthetic keyframe on one yaw of the half-turn pair, and how many turned."""
    kin = [d for d in demos if d.kind == "kinesthetic"]
    if not kin:
        return demos, 0
    stacked = np.concatenate([d.actions() for d in kin])
    turned = poses.half_turn_canonical(stacked[:, 3:])
    changed = int(np.sum(np.abs(np.sum(turned * stacked[:, 3:], axis=1)) < 1 - 1e-9))
    out, i = [], 0
    for d in demos:
        if d.kind != "kinesthetic":
            out.append(d)
            continue
        kfs = []
        for kf in d.keyframes:
            kfs.append(Keyframe(np.concatenate([kf.action[:3], turned[i]]), kf.goal))
            i += 1
        out.append(Demonstration(tuple(kfs), d.kind, d.teacher, d.skill, d.object_pose, d.meta))
    return DemoSet(out), changed


def _task(args: tuple) -> dict:
    quiet_worker()
    teacher, index, skill, demos, n_trials, seed, restarts, names, turn = args
    changed = 0
    if turn:
        demos, changed = canonical(demos)
    code = SKILL_CODES[skill]
    try:
        model = learn_skill(demos, restarts, derived_seed(seed, index, code, 99))
    except KeylfdError:
        return {"teacher": teacher, "turned": turn, "changed": changed, "n_states": None,
                "success": {n: [False] * n_trials for n in names}}
    success: dict[str, list[bool]] = {n: [] for n in names}
    for k in range(n_trials):
        for n in names:
            try:
                t = run_trial(model, skill, trial_pose(k), derived_seed(seed, index, code, 100 + k),
                              plan=planner_named(n))
                success[n].append(bool(t.success))
            except KeylfdError:  # no path: nothing moved, counted failed
                success[n].append(False)
    return {"teacher": teacher, "turned": turn, "changed": changed,
            "n_states": model.action_model.n_states, "success": success}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("dir")
    ap.add_argument("--trials", type=int, default=5)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--restarts", type=int, default=10)
    ap.add_argument("--jobs", type=int, default=2)
    ap.add_argument("--skill", default="close_box")
    ap.add_argument("--planners", nargs="+", default=["coverage", "split"], choices=PLANNERS)
    ap.add_argument("--json", help="write the per-teacher figures here")
    args = ap.parse_args()
    teachers, demoset = read_sessions(args.dir)
    work = [(t, i, args.skill, demoset.filter(teacher=t, skill=args.skill), args.trials,
             args.seed, args.restarts, tuple(args.planners), turn)
            for turn in (False, True) for i, t in enumerate(teachers)]
    rows = map_tasks(_task, work, args.jobs, "trials (teacher x yaw rule)", True)
    names = list(rows[0]["success"])
    print(f"{'teacher':7s} turned  N as recorded / canonical   " + "  ".join(f"{n:>13s}" for n in names))
    for t in dict.fromkeys(r["teacher"] for r in rows):
        a, b = (next(r for r in rows if r["teacher"] == t and r["turned"] == turn) for turn in (False, True))
        cells = "  ".join(f"{sum(a['success'][n])}/{len(a['success'][n])} -> {sum(b['success'][n])}/"
                          f"{len(b['success'][n])}" for n in names)
        print(f"{t:7s} {b['changed']:6d}  {a['n_states']} / {b['n_states']}   {cells}")
    for n in names:
        before = [s for r in rows if not r["turned"] for s in r["success"][n]]
        after = [s for r in rows if r["turned"] for s in r["success"][n]]
        print(f"overall {n}: {sum(before)}/{len(before)} as recorded, {sum(after)}/{len(after)} canonical")
    if args.json:
        Path(args.json).write_text(json.dumps(rows, indent=1))


if __name__ == "__main__":
    main()
