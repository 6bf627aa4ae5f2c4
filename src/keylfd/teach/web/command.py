"""``keylfd teach --web`` / ``python -m keylfd.teach.web``: the web UI's options and serving it until Ctrl-C.

The app itself is :class:`keylfd.teach.web.app.WebTeacher`; this module imports it only when serving,
so that the options are importable without the 'web' and 'sim' extras.

By default the UI is served on 127.0.0.1 only.  ``--host ADDR`` with any other
address is refused unless ``--allow-remote`` is given too; the page and its
websocket are then protected by a token (``--token``, or a random one), which
the printed URL carries as ``?token=...`` (see :mod:`keylfd.teach.web.gate`).
"""

from __future__ import annotations

import argparse
import faulthandler
import signal
import sys
import threading
import time
from typing import Any

from keylfd.errors import CommandError, KeylfdError
from keylfd.teach.web.serve import DEFAULT_PORT

__all__ = ["add_arguments", "main", "serve"]


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """The web UI's own options (``--host``, ``--port``, ``--allow-remote``, ``--token``)."""
    parser.add_argument("--host", default="127.0.0.1",
                        help="address of the web UI (default 127.0.0.1; another needs --allow-remote)")
    parser.add_argument("--port", type=int, default=DEFAULT_PORT,
                        help=f"web UI port (default {DEFAULT_PORT})")
    parser.add_argument("--allow-remote", action="store_true",
                        help="allow serving on an address other than 127.0.0.1, protected by a token")
    parser.add_argument("--token", default=None,
                        help="the token remote clients must present (default: a random one, printed)")


def serve(args: argparse.Namespace) -> int:
    """Serve the teaching UI until interrupted (Ctrl-C).

    Reads ``args.db`` (session store), and if present ``teacher``, ``skills``,
    ``pose``, ``seed`` (also the learning seed), ``speak`` (spoken feedback with
    espeak-ng), ``tries`` and ``early_stop`` (for "try it"), ``host``, ``port``,
    ``allow_remote``, ``token``.
    """
    try:
        import viser  # noqa: F401
    except ImportError:
        raise CommandError("the web teaching UI needs the 'web' extra (pip install 'keylfd[web]')") from None
    from keylfd.teach.session import seeded_learner
    from keylfd.teach.web.app import WebTeacher

    skills = getattr(args, "skills", None) or ["close_box"]
    if isinstance(skills, str):
        skills = [s for s in skills.replace(",", " ").split() if s]
    seed = int(getattr(args, "seed", None) or 0)
    options: dict[str, Any] = {"learner": seeded_learner(seed), "random_state": seed,
                               "tries": int(getattr(args, "tries", 3)),
                               "early_stop": bool(getattr(args, "early_stop", True))}
    if getattr(args, "speak", False):
        from keylfd.teach.speech.voice import Speaker

        options["speaker"] = Speaker(enabled=True)
    app = WebTeacher(args.db, teacher=getattr(args, "teacher", None) or "teacher", skills=skills,
                     pose=getattr(args, "pose", None) or 1, seed=seed,
                     host=getattr(args, "host", "127.0.0.1"), port=getattr(args, "port", DEFAULT_PORT),
                     allow_remote=bool(getattr(args, "allow_remote", False)),
                     token=getattr(args, "token", None),
                     session_options=options)
    # Ctrl-C stops the server even when it was started as a background job, which a
    # non-interactive shell starts with SIGINT ignored (Python then raises no KeyboardInterrupt).
    if threading.current_thread() is threading.main_thread():
        signal.signal(signal.SIGINT, signal.default_int_handler)
    app.start()
    try:
        urls = app.urls
        print(f"keylfd teaching UI: {urls[0]}", flush=True)
        if len(urls) > 1:
            print("  or: " + "  ".join(urls[1:]), flush=True)
        if app.host in ("0.0.0.0", "::"):
            print("  (listening on every address of this machine: from another machine use its host name "
                  "or any of its addresses with this port and token)", flush=True)
        while True:
            time.sleep(3600)
    except KeyboardInterrupt:
        pass
    finally:
        # A shutdown that hangs should say where: every thread's stack goes to stderr after 20 s.
        faulthandler.dump_traceback_later(20, exit=False)
        try:
            app.stop()
        finally:
            faulthandler.cancel_dump_traceback_later()
    return 0


def main(argv: list[str] | None = None) -> int:
    """``python -m keylfd.teach.web DB [--teacher T] [--skills S ...] [--host ...]``."""
    p = argparse.ArgumentParser(prog="python -m keylfd.teach.web", description=__doc__.splitlines()[0])
    p.add_argument("db", metavar="DB", help="session store (SQLite; created if missing)")
    p.add_argument("--teacher", default="teacher")
    p.add_argument("--skills", nargs="+", default=["close_box"], help="skills of the session, in order")
    p.add_argument("--pose", type=int, default=1, choices=(1, 2, 3), help="object pose of the scene")
    p.add_argument("--seed", type=int, default=0)
    add_arguments(p)
    args = p.parse_args(argv)
    try:
        return serve(args)
    except KeylfdError as err:
        print(f"keylfd: error: {err}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    raise SystemExit(main())
