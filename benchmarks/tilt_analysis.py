"""Where pour's tilt is lost: demonstrations -> action-model states -> plan -> spline (run by hand).

Re-learns each teacher's pour skill from ``DIR/sessions/*.sqlite`` exactly as the study's trials do
(:func:`keylfd.study.trials.trial.learn_skill` with the trial seed of
:func:`~keylfd.study.trials.trial.run_trials`) and prints, per teacher, the largest cup tilt (the angle
between the hand's tool axis and straight down, in the object frame; 0 = upright):

- ``demo``: in the kinesthetic keyframes: how many demonstrations have a keyframe tilted by more than
  :data:`TILTED` degrees, the median of those demonstrations' largest tilts and the largest of all;
- ``state``: in the action model's state means (the largest, and which state), with the tilts of the
  keyframes the demonstrations' Viterbi paths assign to that state (a state that averages tilting and
  tilted keyframes shows a wide range);
- per planner: the largest tilt over the plan's keyframes and over the spline's samples, and the state
  path.

``lost`` is ``kept`` when the spline tilts to within ``--drop`` degrees of the demonstrated tilt (the
median above), else the steps at which the largest tilt drops by more than ``--drop`` degrees:
``states`` (the most tilted state mean is below the demonstrations'), ``path`` (the plan leaves out the
most tilted state), ``keyframes`` (the plan's keyframes are less tilted than the states they come from)
or ``spline``.
Usage::

    MUJOCO_GL=egl python benchmarks/tilt_analysis.py DIR [--seed 0] [--restarts 10] [--jobs 2]
        [--planners alg1 coverage ...] [--skill pour] [--json OUT]
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np
from scipy.spatial.transform import Rotation

from keylfd.data.demonstration import DemoSet
from keylfd.execution import poses
from keylfd.execution.planning import PLANNERS
from keylfd.skill import Skill, prepare_actions
from keylfd.study.parallel import map_tasks, quiet_worker
from keylfd.study.seeds import SKILL_CODES, derived_seed
from keylfd.study.trials.trial import learn_skill
from keylfd.study.run import read_sessions

#: A demonstration "tilts" when one of its keyframes is tilted by more than this (degrees).
TILTED = 20.0


def tilt_deg(quaternions: np.ndarray) -> np.ndarray:
    """Angle (degrees) between the tool z-axis and straight down, quaternions (n, 4) w first -> (n,)."""
    z = Rotation.from_quat(np.atleast_2d(quaternions), scalar_first=True).apply([0.0, 0.0, 1.0])
    return np.degrees(np.arccos(np.clip(-z[:, 2], -1.0, 1.0)))


def analyse(skill: Skill, demos: DemoSet, planner_names: tuple[str, ...]) -> dict:
    """The tilt figures of one teacher's skill (see the module docstring)."""
    prepared = prepare_actions(demos.action_sequences())
    demo_max = [float(tilt_deg(s[:, 3:]).max()) for s in prepared]
    model = skill.action_model
    means = poses.project_to_se3(np.asarray(model.means_), "means")
    mean_tilt = tilt_deg(means[:, 3:])
    labels = [np.asarray(p) for p in skill.info["action_paths"]]
    members: dict[int, list[float]] = {s: [] for s in range(model.n_states)}
    for seq, lab in zip(prepared, labels):
        for kf, s in zip(seq, lab):
            members[int(s)].append(float(tilt_deg(kf[3:])[0]))
    top = int(np.argmax(mean_tilt))
    tilting = [t for t in demo_max if t > TILTED] or demo_max
    out = {"n_states": model.n_states, "n_demos": len(demo_max),
           "n_tilting": sum(t > TILTED for t in demo_max),
           "demo_max_median": float(np.median(tilting)),
           "demo_max": float(max(demo_max)), "state_top": top, "state_top_tilt": float(mean_tilt[top]),
           "state_tilts": [round(float(t), 1) for t in mean_tilt],
           "state_members": {s: [round(t, 1) for t in v] for s, v in members.items()},
           "demo_paths": [[int(s) for s in p] for p in labels], "planners": {}}
    for name in planner_names:
        path = skill.state_path(planner=name)
        traj = skill.plan(planner=name)
        kf = traj.quaternions[traj.keyframe_index]
        out["planners"][name] = {"states": list(path.states),
                                 "keyframe_max": float(tilt_deg(kf).max()),
                                 "spline_max": float(tilt_deg(traj.quaternions).max()),
                                 "path_max_state": float(mean_tilt[list(path.states)].max())}
    return out


def lost_at(row: dict, planner: str, drop: float) -> str:
    """The first step at which the largest tilt falls by more than ``drop`` degrees (see the docstring)."""
    p = row["planners"][planner]
    steps = [("states", row["demo_max_median"], row["state_top_tilt"]),
             ("path", row["state_top_tilt"], p["path_max_state"]),
             ("keyframes", p["path_max_state"], p["keyframe_max"]),
             ("spline", p["keyframe_max"], p["spline_max"])]
    if p["spline_max"] >= row["demo_max_median"] - drop:
        return "kept"
    return ",".join(name for name, before, after in steps if before - after > drop) or "-"


def _task(args: tuple) -> tuple[str, dict]:
    quiet_worker()
    teacher, index, skill_name, demos, seed, restarts, planner_names = args
    skill = learn_skill(demos, restarts, derived_seed(seed, index, SKILL_CODES[skill_name], 99))
    return teacher, analyse(skill, demos.filter(kind="kinesthetic"), planner_names)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("dir")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--restarts", type=int, default=10)
    ap.add_argument("--jobs", type=int, default=2)
    ap.add_argument("--skill", default="pour")
    ap.add_argument("--planners", nargs="+", default=list(PLANNERS), choices=PLANNERS)
    ap.add_argument("--drop", type=float, default=10.0, help="degrees that count as lost (default 10)")
    ap.add_argument("--json", help="write the per-teacher figures here")
    args = ap.parse_args()
    teachers, demoset = read_sessions(args.dir)
    work = [(t, i, args.skill, demoset.filter(teacher=t, skill=args.skill), args.seed,
             args.restarts, tuple(args.planners)) for i, t in enumerate(teachers)]
    rows = dict(map_tasks(_task, work, args.jobs, "skills (teacher)", True))
    print(f"{'teacher':7s} N  tilting  demo med/max  top state (tilt: its keyframes)")
    for t, r in rows.items():
        kfs = r["state_members"][r["state_top"]]
        span = f"{min(kfs):.0f}..{max(kfs):.0f} ({len(kfs)})" if kfs else "none"
        print(f"{t:7s} {r['n_states']:<2d} {r['n_tilting']}/{r['n_demos']}  "
              f"{r['demo_max_median']:9.0f}/{r['demo_max']:3.0f}   "
              f"s{r['state_top']} {r['state_top_tilt']:5.1f}: {span}   states {r['state_tilts']}")
    print(f"\n{'teacher':7s} {'planner':9s} {'path':22s} state kf  spline lost")
    for t, r in rows.items():
        for name, p in r["planners"].items():
            print(f"{t:7s} {name:9s} {str(p['states']):22s} {p['path_max_state']:5.0f} "
                  f"{p['keyframe_max']:4.0f} {p['spline_max']:5.0f}  {lost_at(r, name, args.drop)}")
    if args.json:
        Path(args.json).write_text(json.dumps(rows, indent=1))


if __name__ == "__main__":
    main()
