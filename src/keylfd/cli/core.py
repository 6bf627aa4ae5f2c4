"""Core sub-commands of ``keylfd``: demo, learn, info, plan, monitor."""

from __future__ import annotations

import argparse
import json
import sys
import zipfile
import zlib
from pathlib import Path
from typing import Any

import numpy as np

from keylfd.data.container import check_numpy_file, refuse_overwriting_input
from keylfd.errors import DataError, FormatError
from keylfd.execution.planning import DEFAULT_PLANNER, PLANNERS
from keylfd.monitoring.monitor import MONITORS, Verdict
from keylfd.ranges import float_arg, int_arg, seed_arg

#: Valid ranges of the numeric options (documented in the README's "Valid ranges").
RESTARTS = int_arg(1, 1000)
V_AVG = float_arg(1e-3, 0.5)  # m/s: the arm's speed limit is 1 m/s and a quintic segment peaks at 1.875 v_avg
DT = float_arg(1e-3, 0.1)  # s: 1 kHz (a real arm's control rate) .. 10 Hz
ANGULAR_SPEED = float_arg(1e-3, 1.3)  # rad/s: peak 1.875x, under the arm's 2.5 rad/s
THRESHOLD = float_arg(-1e12, 0.0)  # log tau: a log-likelihood threshold is <= 0



class _LazyConsole:
    """rich's ``Console(highlight=False)``, made on first use.

    ``keylfd learn`` prints one plain line: loading rich for it would be a tenth of the
    command's own time (issue 21 asks for <= 1 s).
    """

    _real: Any = None

    def __getattr__(self, name: str) -> Any:
        if _LazyConsole._real is None:
            from rich.console import Console

            _LazyConsole._real = Console(highlight=False)
        return getattr(_LazyConsole._real, name)


_console = _LazyConsole()


def _table(*columns: str, **kwargs: Any) -> Any:
    from rich.table import Table  # deferred with the console

    return Table(*columns, **kwargs)


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("demo",
                       help="learn a skill from a bundled synthetic demonstration set and show everything",
                       description="Build a deterministic synthetic close-the-box demonstration set, learn "
                                   "both models, print them, plan a trajectory and monitor a good and a bad "
                                   "execution.")
    p.add_argument("--seed", type=seed_arg, default=0,
                   help="seed of the data and of learning, 0..2**32-1 (default 0)")
    p.add_argument("--restarts", type=RESTARTS, default=10,
                   help="Baum-Welch restarts per number of states, 1..1000 (default 10)")
    p.set_defaults(func=cmd_demo)

    p = sub.add_parser("learn", help="learn a skill from demonstrations",
                       description="Learn an action model and a goal model (BIC model selection) from a "
                                   "demonstration set and write the skill file.")
    p.add_argument("demos",
                   help="demonstration set (.npz written by DemoSet.save) or a session store (.sqlite/.db)")
    p.add_argument("--teacher", help="with a session store: only this teacher's demonstrations")
    p.add_argument("--skill", dest="skill_name",
                   help="with a session store: only this skill's demonstrations")
    p.add_argument("-o", "--output", required=True, help="skill file to write (.npz)")
    p.add_argument("--goal-from", choices=("all", "kinesthetic"), default="all",
                   help="goal model from all demonstrations or the kinesthetic ones only (default all)")
    p.add_argument("--restarts", type=RESTARTS, default=10,
                   help="Baum-Welch restarts per number of states, 1..1000 (default 10)")
    p.add_argument("--covariance", choices=("full", "diag"), default="full")
    p.add_argument("--seed", type=seed_arg, default=0, help="random seed, 0..2**32-1 (default 0)")
    p.add_argument("--early-stop", action="store_true",
                   help="also learn early stop's progress thresholds "
                        "(held-out; needs >= 3 goal demonstrations)")
    p.add_argument("--precondition", action="store_true",
                   help="also learn the pre-condition check from the demonstrations' start keyframes")
    p.set_defaults(func=cmd_learn)

    p = sub.add_parser("info", help="print a skill's models",
                       description="Print both models of a skill: states, prior, terminal and transition "
                                   "probabilities, and the BIC table.")
    p.add_argument("skill", help="skill file (.npz)")
    p.add_argument("--json", action="store_true", help="print one JSON object instead of tables")
    p.set_defaults(func=cmd_info)

    p = sub.add_parser("plan", help="plan a trajectory", description="Plan the skill's trajectory for an "
                       "object pose and write it as CSV (t,x,y,z,qw,qx,qy,qz).")
    p.add_argument("skill", help="skill file (.npz)")
    p.add_argument("--object-pose", type=float, nargs=7, metavar=("X", "Y", "Z", "QW", "QX", "QY", "QZ"),
                   help="object pose in the robot frame; without it the trajectory is in the object frame")
    p.add_argument("--v-avg", type=V_AVG, default=0.1, help="average speed in m/s, 0.001..0.5 (default 0.1)")
    p.add_argument("--dt", type=DT, default=0.01, help="sampling period in s, 0.001..0.1 (default 0.01)")
    p.add_argument("--angular-speed", type=ANGULAR_SPEED, default=0.5,
                   help="rad/s for rotations, 0.001..1.3 (default 0.5)")
    p.add_argument("--planner", default=DEFAULT_PLANNER, metavar="NAME",
                   help=f"state-path planner: {', '.join(PLANNERS)} (alg1 = the paper's Alg. 1; "
                        f"default {DEFAULT_PLANNER})")
    p.add_argument("-o", "--output", help="CSV file to write (default: print to stdout)")
    p.set_defaults(func=cmd_plan)

    p = sub.add_parser("monitor", help="judge an execution with the goal model",
                       description="Score observation keyframes (rows of a .csv, a .npy array, or "
                                   "'observations' in a .npz) with the goal model.")
    p.add_argument("skill", help="skill file (.npz)")
    p.add_argument("observations", help="observation keyframes, shape (p, D)")
    p.add_argument("--threshold", type=THRESHOLD,
                   help="the paper monitor's log tau, -1e12..0 (default: the skill's, -500 unless changed)")
    p.add_argument("--monitor", choices=MONITORS, default=None,
                   help="judge: the goal judge (end state and course in the features the demonstrations "
                        "change; the default when the skill has one); paper: the whole-sequence "
                        "likelihood against log tau")
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.set_defaults(func=cmd_monitor)


def _skill_cls():
    from keylfd.skill import Skill  # deferred: keeps `keylfd --help` fast

    return Skill


def cmd_demo(args: argparse.Namespace) -> int:
    from keylfd.data.synthetic import synthetic_demoset, synthetic_observations

    demos = synthetic_demoset(seed=args.seed)
    _console.print(f"[bold]Demonstrations[/bold]: {demos!r}, keyframes per demonstration "
                   f"{[d.n_keyframes for d in demos]}, goal space {demos.goal_dim}-D")
    # No per-N progress lines on stderr: print_skill shows the same BIC tables right after.
    skill = _skill_cls().learn(demos, restarts=args.restarts, random_state=args.seed)
    print_skill(skill)
    object_pose = np.array([0.55, 0.0, 0.075, 1.0, 0.0, 0.0, 0.0])
    traj = skill.plan(object_pose)
    path = skill.state_path()
    _console.print(f"\n[bold]Plan[/bold] for the box at {object_pose[:3].tolist()}: "
                   f"state path {list(path.states)} (log-prob {path.log_prob:.2f}), "
                   f"{traj.n_samples} samples over {traj.duration:.2f} s")
    kt = _table("keyframe", "t (s)", "x", "y", "z", "qw", "qx", "qy", "qz", title="keyframes (robot frame)")
    for i, idx in enumerate(traj.keyframe_index):
        kt.add_row(str(i), f"{traj.times[idx]:.2f}", *(f"{v:.3f}" for v in traj.poses()[idx]))
    _console.print(kt)
    for label, ok in (("good execution (lid closes)", True), ("bad execution (lid falls back open)", False)):
        print_verdict(label, skill.monitor(synthetic_observations(ok, seed=args.seed)))
    return 0


SESSION_SUFFIXES = (".sqlite", ".sqlite3", ".db")


def load_demos(path: str, teacher: str | None = None, skill: str | None = None):
    """A DemoSet from a DemoSet file or, by its suffix, from a teaching session store."""
    from keylfd.data.demonstration import DemoSet

    if Path(path).suffix in SESSION_SUFFIXES:
        if not Path(path).is_file():
            raise FormatError(f"{path}: no such file")
        from keylfd.teach.store import Store  # the session store is an outer layer: import only when asked

        with Store.open_readonly(path) as store:  # learning must not change the file it learns from
            return store.to_demoset(teacher=teacher, skill=skill)
    demos = DemoSet.load(path)
    if teacher is not None or skill is not None:
        demos = demos.filter(teacher=teacher, skill=skill)
    return demos


def cmd_learn(args: argparse.Namespace) -> int:
    refuse_overwriting_input(args.output, [args.demos])
    demos = load_demos(args.demos, args.teacher, args.skill_name)
    skill = _skill_cls().learn(demos, goal_from=args.goal_from, restarts=args.restarts,
                               covariance=args.covariance, random_state=args.seed, progress=True)
    if args.early_stop:
        skill = skill.fit_progress(demos)
    if args.precondition:
        skill = skill.fit_precondition(demos)
    out = skill.save(args.output)
    learned_extras = (("progress thresholds", skill.progress), ("pre-condition check", skill.precondition))
    extras = "".join(f", {name}" for name, v in learned_extras if v is not None)
    # plain print: one line with a path in it (no rich markup to interpret), and no rich to load
    print(f"learned: action model {skill.action_model.n_states} states, goal model "
          f"{skill.goal_model.n_states} states{extras} -> {out}")
    return 0


def cmd_info(args: argparse.Namespace) -> int:
    skill = _skill_cls().load(args.skill)
    if args.json:
        print(json.dumps(skill_summary(skill)))
    else:
        print_skill(skill)
    return 0


def cmd_plan(args: argparse.Namespace) -> int:
    from keylfd.execution.trajectory import SampleBudgetError

    if args.output:
        refuse_overwriting_input(args.output, [args.skill])
    skill = _skill_cls().load(args.skill)
    pose = None if args.object_pose is None else np.array(args.object_pose)
    try:
        traj = skill.plan(pose, v_avg=args.v_avg, dt=args.dt, angular_speed=args.angular_speed,
                          planner=args.planner)
    except SampleBudgetError as err:
        option = {"v_avg": "--v-avg", "angular_speed": "--angular-speed"}.get(err.parameter or "", "--v-avg")
        raise SampleBudgetError(f"{err.detail}; raise {option} or --dt") from None
    if args.output:
        traj.write_csv(args.output)
        print(f"wrote {traj.n_samples} samples ({traj.duration:.2f} s, {len(traj.keyframe_index)} keyframes, "
              f"frame {traj.frame}) to {args.output}", file=sys.stderr)
    else:
        sys.stdout.write(traj.to_csv())
    return 0


def cmd_monitor(args: argparse.Namespace) -> int:
    skill = _skill_cls().load(args.skill)
    observations = load_observations(args.observations)
    try:
        verdict = skill.monitor(observations, threshold=args.threshold, monitor_=args.monitor)
    except DataError as err:  # e.g. the width: say which file does not fit the skill
        raise DataError(f"{args.observations}: {err} (skill {args.skill})") from None
    if args.json:
        print(json.dumps(verdict.as_dict()))
    else:
        print_verdict(Path(args.observations).name, verdict)
    return 0


def load_observations(path: str) -> np.ndarray:
    """Observation keyframes from a .csv (one keyframe a row, '#' comments), .npy or .npz ('observations')."""
    p = Path(path)
    if not p.is_file():
        raise FormatError(f"{p}: no such file")
    if p.suffix in (".npy", ".npz"):
        check_numpy_file(p, p.suffix, "observation keyframes (.csv, .npy, or .npz with 'observations')")
    try:
        if p.suffix == ".npy":
            data = np.load(p, allow_pickle=False)
        elif p.suffix == ".npz":
            with np.load(p, allow_pickle=False) as npz:
                if "observations" not in npz.files:
                    raise FormatError(f"{p}: no array 'observations' (has {', '.join(npz.files) or 'none'})")
                data = npz["observations"]
        else:
            data = np.loadtxt(p, delimiter=",", comments="#", ndmin=2)
        data = np.asarray(data, dtype=np.float64)
    except FormatError:
        raise
    except (ValueError, TypeError, OSError, EOFError, KeyError, zipfile.BadZipFile, zlib.error) as err:
        raise FormatError(f"{p}: cannot read observations: {err}") from None
    if data.ndim != 2:
        raise DataError(f"{p}: observations: expected a 2-D array (keyframes x features), "
                        f"got shape {data.shape}")
    return data


def _fmt(values: Any) -> str:
    return " ".join(f"{v:.3f}" for v in np.ravel(values))


def print_skill(skill) -> None:
    for name, model, table in (("Action model", skill.action_model, skill.action_bic),
                               ("Goal model", skill.goal_model, skill.goal_bic)):
        _console.print(f"\n[bold]{name}[/bold]: {model.n_states} states over {model.n_features_}-D")
        states = _table("state", "pi", "zeta", "T (row: from this state)", "mean (first 7 dims)")
        for i in range(model.n_states):
            states.add_row(str(i), f"{model.startprob_[i]:.3f}", f"{model.endprob_[i]:.3f}",
                           _fmt(model.transmat_[i]), _fmt(model.means_[i][:7]))
        _console.print(states)
        bic = _table("N", "best log L", "BIC", "failed fits", title=f"{name}: BIC model selection")
        for row in table:
            bic.add_row(str(row.n_states), f"{row.log_likelihood:.2f}", f"{row.bic:.2f}", str(row.n_failed))
        _console.print(bic)
    _console.print(f"thresholds: goal log tau {skill.goal_threshold}, "
                   f"action log tau {skill.action_threshold}")
    if skill.progress is not None:
        _console.print(f"early stop: progress thresholds {_fmt(skill.progress.thresholds)}")
    if skill.precondition is not None:
        _console.print(f"pre-condition: start score >= {skill.precondition.threshold:.2f}")
    if skill.judge is not None:
        j = skill.judge
        _console.print(f"goal judge: watches {', '.join(judge_feature_names(j))} "
                       f"(effect sizes {_fmt(j.features.effects)}); {j.model.n_states} states; end state "
                       f">= {j.end:.2f}, course >= {j.course:.2f} per keyframe, end states likelier than "
                       f"start states ({'deciding' if 'change' in j.rule.parts else 'reported only'})")
    else:
        _console.print("goal judge: none (fewer than 3 goal demonstrations, or an older file): the "
                       "paper's monitor judges")
    _console.print(f"learned with: {json.dumps(skill.config.as_dict())}")


def judge_feature_names(judge) -> list[str]:
    """The judge's features by name when the goal space is perception's 43 features."""
    from keylfd.perception.features import FEATURE_NAMES

    return judge.features.names(FEATURE_NAMES)


def print_verdict(label: str, verdict: Verdict) -> None:
    word = "[green]SUCCESS[/green]" if verdict.success else "[red]FAILURE[/red]"
    if verdict.monitor == "judge":
        parts = "; ".join(f"{name} {p.score:.2f} vs {p.threshold:.2f} ({'passed' if p.passed else 'FAILED'})"
                          for name, p in verdict.parts.items())
        _console.print(f"{label}: {word} by the goal judge: {parts}; the paper's monitor: log P(Q; M_G) = "
                       f"{verdict.log_likelihood:.2f} vs log tau = {verdict.threshold:g} "
                       f"({'accepts' if verdict.paper_success else 'rejects'})")
        return
    _console.print(f"{label}: {word}  log P(Q; M_G) = {verdict.log_likelihood:.2f} vs log tau = "
                   f"{verdict.threshold:g}; running {_fmt(verdict.running)}")


def skill_summary(skill) -> dict[str, Any]:
    def model_dict(model, table) -> dict[str, Any]:
        return {"n_states": model.n_states, "n_features": model.n_features_,
                "startprob": model.startprob_.tolist(), "endprob": model.endprob_.tolist(),
                "transmat": model.transmat_.tolist(), "means": model.means_.tolist(),
                "bic": [{"n_states": r.n_states, "log_likelihood": r.log_likelihood, "bic": r.bic,
                         "n_failed": r.n_failed} for r in table]}

    return {"action_model": model_dict(skill.action_model, skill.action_bic),
            "goal_model": model_dict(skill.goal_model, skill.goal_bic),
            "goal_threshold": skill.goal_threshold, "action_threshold": skill.action_threshold,
            "config": skill.config.as_dict(),
            "progress": None if skill.progress is None else skill.progress.as_dict(),
            "precondition": None if skill.precondition is None else skill.precondition.as_dict(),
            "judge": None if skill.judge is None else {**skill.judge.as_dict(),
                                                       "feature_names": judge_feature_names(skill.judge)},
            "info": skill.info}
