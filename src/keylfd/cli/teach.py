"""Sub-commands of the teaching layer: ``keylfd teach ...`` and ``keylfd sessions ...`` (the store)."""

from __future__ import annotations

import argparse
import json
import math
import os
import sys
from typing import Any

from keylfd.errors import FormatError
from keylfd.ranges import int_arg, seed_arg
from keylfd.teach.names import MAX_NAME_LENGTH, check_name, printable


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
        # Stores written before names were checked may hold newlines and terminal escapes: print them escaped.
        teacher, skill = (printable(d[k], MAX_NAME_LENGTH) for k in ("teacher", "skill"))
        print(f"{d['id']:>4}  {teacher:<14} {skill:<12} {d['kind']:<12} {d['n_keyframes']:>9}  {d['status']}")
    return 0


def _sessions_export(args: argparse.Namespace) -> int:
    from keylfd.data.container import refuse_overwriting_input

    refuse_overwriting_input(args.output, [args.db])
    if args.format == "bag":
        from keylfd.ros.exporter import export_bag

        with _open_existing(args.db) as store:
            r = export_bag(store, args.output, teacher=args.teacher, skill=args.skill,
                           base_frame=args.base_frame)
        print(f"wrote {r.n_demos} demonstrations ({r.n_keyframes} keyframes) to the ROS 2 bag {r.path}")
        return 0
    with _open_existing(args.db) as store:
        demos = store.to_demoset(teacher=args.teacher, skill=args.skill)
    path = demos.save(args.output)
    print(f"wrote {len(demos)} demonstrations to {path}")
    return 0


def _recognize(args: argparse.Namespace) -> int:
    from keylfd.teach.speech.audio import read_wav
    from keylfd.teach.speech.recognizer import Recognizer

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
    check_name(args.teacher, "--teacher")  # before anything is opened or written
    if args.web:
        from keylfd.teach.web.command import serve

        args.skills = [args.skill]
        return serve(args)
    from keylfd.teach.frontends.simulation import TABLE_SPOT, SimulatedWorld
    from keylfd.teach.frontends.terminal import Frontend
    from keylfd.teach.session import Session, seeded_learner
    from keylfd.teach.store import Store
    from keylfd.teach.speech.voice import Speaker

    script = None if args.script is None else _read_script(args.script)
    sim = SimulatedWorld(args.skill, seed=args.seed, pose=args.pose)
    store = Store(args.db)
    session = Session(sim, sim, store, teacher=args.teacher, skills=(args.skill,), near=TABLE_SPOT.copy(),
                      learner=seeded_learner(args.seed),
                      speaker=Speaker(enabled=args.speak), tries=args.tries, early_stop=args.early_stop,
                      reset_scene=sim.reset_for_retry, random_state=args.seed)
    frontend = Frontend(session, sim)
    problem = None
    try:
        if script is not None:
            problem = frontend.run_script(script)
        elif args.listen:
            from keylfd.teach.speech.recognizer import Recognizer

            frontend.listen(Recognizer())
        else:
            frontend.interactive()
    finally:
        session.close()
        store.close()
        sim.world.close()
    if problem is not None:
        print(f"keylfd teach: {args.script}: {problem}", file=sys.stderr)
        return 1
    return 0


def _read_script(path: str) -> list[str]:
    try:
        with open(path, "rb") as f:
            data = f.read()
    except OSError as err:
        raise FormatError(f"{path}: cannot read the script ({err.strerror or err})") from None
    try:
        return data.decode("utf-8").splitlines()
    except UnicodeDecodeError as err:
        line = data.count(b"\n", 0, err.start) + 1
        raise FormatError(f"{path}: not UTF-8 text: byte 0x{data[err.start]:02x} at byte offset {err.start} "
                          f"(line {line}); save the script as UTF-8") from None


def register(subparsers: Any) -> None:
    """Add ``teach`` (with ``teach recognize``), ``sessions list`` and ``sessions export``."""
    t = subparsers.add_parser(
        "teach", help="teach a skill on the simulator by typed commands; recognise spoken commands",
        description="A teaching session on the simulator: type the paper's Table 1 phrases "
                    "(with completion), keylfd's 'learn' and 'try it', and simulator actions "
                    "(move / lid / reset / wait); "
                    "'help' lists them.  --script runs the same lines from a file.")
    t.add_argument("--skill", default="close_box", choices=("touch", "close_box", "pour"),
                   help="the skill (scene) to teach")
    t.add_argument("--db", default="session.sqlite", help="session store (SQLite; created if missing)")
    t.add_argument("--teacher", default="teacher",
                   help=f"the teacher's name (1 to {MAX_NAME_LENGTH} characters, no control characters)")
    t.add_argument("--seed", type=seed_arg, default=0, help="simulator and learning seed, 0..2**32-1")
    t.add_argument("--pose", type=int, default=1, choices=(1, 2, 3), help="initial object pose")
    t.add_argument("--script", default=None, metavar="FILE",
                   help="run the lines of FILE (UTF-8) instead of a terminal; exit status 1 when a line "
                        "was not carried out or a demonstration is left open at the end (2 for a bad "
                        "file or option)")
    t.add_argument("--no-speak", dest="speak", action="store_false",
                   help="do not speak feedback (it is spoken with espeak-ng when installed)")
    t.add_argument("--listen", action="store_true",
                   help="take the commands from the microphone (speech extra) instead of typed lines")
    t.add_argument("--tries", type=int_arg(1, 100), default=3, metavar="K",
                   help="'try it' tries at most K (1..100) plans, resetting the scene after each "
                        "failure (default 3)")
    t.add_argument("--no-early-stop", dest="early_stop", action="store_false",
                   help="let 'try it' run every trajectory to its end instead of stopping it once the goal "
                        "model's running score falls below its progress threshold")
    t.add_argument("--web", action="store_true", help="serve the teaching UI in a browser instead (viser)")
    from keylfd.teach.web import command as web

    web.add_arguments(t)
    t.set_defaults(func=_teach)
    tsub = t.add_subparsers(dest="teach_command", metavar="ACTION")
    rec = tsub.add_parser("recognize",
                          help="recognise the spoken command in WAV files (or reject the speech)")
    rec.add_argument("wav", nargs="+", metavar="WAV",
                     help="WAV file(s); 16 kHz mono 16-bit, others converted")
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
                    help="npz: a DemoSet file; bag: a ROS 2 mcap bag directory (extra 'ros', "
                         "see keylfd.ros.exporter)")
    ex.add_argument("--base-frame", default="base_link",
                    help="with --format bag: the frame_id of the messages")
    ex.set_defaults(func=_sessions_export)
