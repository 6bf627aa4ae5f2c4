"""Sub-commands of the teaching layer: ``keylfd teach ...`` and ``keylfd sessions ...`` (the store)."""

from __future__ import annotations

import argparse
import json
import math
import os
from typing import Any

import numpy as np

from keylfd.errors import FormatError
from keylfd.ranges import int_arg, seed_arg


def _open_existing(path: str, recover: bool = False) -> Any:
    from keylfd.teach.store import Store

    if not os.path.exists(path):
        raise FormatError(f"{path}: no such session store")
    return Store(path, recover=True) if recover else Store.open_readonly(path)


def _sessions_list(args: argparse.Namespace) -> int:
    with _open_existing(args.db) as store:
        demos = store.list_demos()
    if args.json:
        for d in demos:
            print(json.dumps({k: d[k] for k in ("id", "teacher", "skill", "kind", "n_keyframes", "complete",
                                                "status")}))
        return 0
    print(f"{'id':>4}  {'teacher':<14} {'skill':<12} {'kind':<12} {'keyframes':>9}  status")
    for d in demos:
        print(f"{d['id']:>4}  {d['teacher']:<14} {d['skill']:<12} {d['kind']:<12} {d['n_keyframes']:>9}  "
              f"{d['status']}")
    return 0


def _sessions_export(args: argparse.Namespace) -> int:
    from keylfd._io import refuse_overwriting_input

    refuse_overwriting_input(args.output, [args.db])
    if args.format == "bag":
        from keylfd.ros.exporter import export_bag

        with _open_existing(args.db) as store:
            r = export_bag(store, args.output, teacher=args.teacher, skill=args.skill, base_frame=args.base_frame)
        print(f"wrote {r.n_demos} demonstrations ({r.n_keyframes} keyframes) to the ROS 2 bag {r.path}")
        return 0
    with _open_existing(args.db) as store:
        demos = store.to_demoset(teacher=args.teacher, skill=args.skill)
    path = demos.save(args.output)
    print(f"wrote {len(demos)} demonstrations to {path}")
    return 0


def _recognize(args: argparse.Namespace) -> int:
    from keylfd.teach.audio import read_wav
    from keylfd.teach.speech import Recognizer

    audio = [(path, read_wav(path)) for path in args.wav]  # every file is checked before decoding starts
    recognizer = Recognizer()
    try:
        for path, samples in audio:
            r = recognizer.decode(samples)
            phrase = r.command.phrase if r.command is not None else None
            if args.json:
                score = r.score if math.isfinite(r.score) else None  # no hypothesis at all: no score
                print(json.dumps({"file": path, "command": phrase, "score": score}), flush=True)
            else:
                print(f"{path}: {phrase if phrase is not None else '(rejected)'}", flush=True)
    finally:
        recognizer.close()
    return 0


def _teach(args: argparse.Namespace) -> int:
    if args.web:
        from keylfd.teach.web import serve

        args.skills = [args.skill]
        return serve(args)
    from keylfd.sim import layout
    from keylfd.teach.frontend import Frontend, SimulatedWorld
    from keylfd.teach.session import Session
    from keylfd.teach.store import Store
    from keylfd.teach.voice import Speaker

    script = None
    if args.script is not None:
        try:
            with open(args.script, encoding="utf-8") as f:
                script = f.read().splitlines()
        except OSError as err:
            raise FormatError(f"{args.script}: cannot read the script ({err.strerror or err})") from None
    sim = SimulatedWorld(args.skill, seed=args.seed, pose=args.pose)
    store = Store(args.db)
    near = np.array([*layout.OBJECT_CENTRE_XY, layout.TABLE_TOP_Z])
    session = Session(sim, sim, store, teacher=args.teacher, skills=(args.skill,), near=near,
                      learner=lambda demos: _learn(demos, args.seed),
                      speaker=Speaker(enabled=args.speak), tries=args.tries, early_stop=args.early_stop,
                      reset_scene=sim.reset_for_retry, random_state=args.seed)
    frontend = Frontend(session, sim)
    try:
        if script is not None:
            frontend.run_script(script)
        elif args.listen:
            from keylfd.teach.speech import Recognizer

            frontend.listen(Recognizer())
        else:
            frontend.interactive()
    finally:
        session.close()
        store.close()
        sim.world.close()
    return 0


def _learn(demos: Any, seed: int) -> Any:
    from keylfd.skill import Skill

    return Skill.learn(demos, random_state=seed)


def register(subparsers: Any) -> None:
    """Add ``teach`` (with ``teach recognize``), ``sessions list`` and ``sessions export``."""
    t = subparsers.add_parser(
        "teach", help="teach a skill on the simulator by typed commands; recognise spoken commands",
        description="A teaching session on the simulator: type the paper's Table 1 phrases (with completion), "
                    "keylfd's 'learn' and 'try it', and simulator actions (move / lid / reset / wait); "
                    "'help' lists them.  --script runs the same lines from a file.")
    t.add_argument("--skill", default="close_box", choices=("touch", "close_box", "pour"),
                   help="the skill (scene) to teach")
    t.add_argument("--db", default="session.sqlite", help="session store (SQLite; created if missing)")
    t.add_argument("--teacher", default="teacher", help="the teacher's name")
    t.add_argument("--seed", type=seed_arg, default=0, help="simulator and learning seed, 0..2**32-1")
    t.add_argument("--pose", type=int, default=1, choices=(1, 2, 3), help="initial object pose")
    t.add_argument("--script", default=None, metavar="FILE", help="run the lines of FILE instead of a terminal")
    t.add_argument("--no-speak", dest="speak", action="store_false",
                   help="do not speak feedback (it is spoken with espeak-ng when installed)")
    t.add_argument("--listen", action="store_true",
                   help="take the commands from the microphone (speech extra) instead of typed lines")
    t.add_argument("--tries", type=int_arg(1, 100), default=3, metavar="K",
                   help="'try it' tries at most K (1..100) plans, resetting the scene after each failure (default 3)")
    t.add_argument("--no-early-stop", dest="early_stop", action="store_false",
                   help="let 'try it' run every trajectory to its end instead of stopping it once the goal "
                        "model's running score falls below its progress threshold")
    t.add_argument("--web", action="store_true", help="serve the teaching UI in a browser instead (viser)")
    from keylfd.teach import web

    web.add_arguments(t)
    t.set_defaults(func=_teach)
    tsub = t.add_subparsers(dest="teach_command", metavar="ACTION")
    rec = tsub.add_parser("recognize", help="recognise the spoken command in WAV files (or reject the speech)")
    rec.add_argument("wav", nargs="+", metavar="WAV", help="WAV file(s); 16 kHz mono 16-bit, others converted")
    rec.add_argument("--json", action="store_true", help="one JSON object per file: file, command, score")
    rec.set_defaults(func=_recognize)

    p = subparsers.add_parser("sessions", help="inspect and export teaching-session stores")
    sub = p.add_subparsers(dest="sessions_command", metavar="ACTION", required=True)
    ls = sub.add_parser("list", help="one line (or JSON object) per demonstration")
    ls.add_argument("db", metavar="DB", help="session store (SQLite)")
    ls.add_argument("--json", action="store_true", help="one JSON object per line")
    ls.set_defaults(func=_sessions_list)
    ex = sub.add_parser("export", help="complete demonstrations as a DemoSet file (.npz) or a ROS 2 bag")
    ex.add_argument("db", metavar="DB")
    ex.add_argument("--teacher", default=None, help="only this teacher's demonstrations")
    ex.add_argument("--skill", default=None, help="only this skill's demonstrations")
    ex.add_argument("-o", "--output", required=True, metavar="DEMOS",
                    help="output file (DemoSet.save format) or, with --format bag, the bag directory")
    ex.add_argument("--format", choices=("npz", "bag"), default="npz",
                    help="npz: a DemoSet file; bag: a ROS 2 mcap bag directory (extra 'ros', see keylfd.ros.exporter)")
    ex.add_argument("--base-frame", default="base_link", help="with --format bag: the frame_id of the messages")
    ex.set_defaults(func=_sessions_export)
