"""The ``keylfd`` command.

:mod:`.core` has the core's sub-commands; :mod:`.teach`, :mod:`.sim`, :mod:`.study` and
:mod:`.ros` add those of the outer layers, each through a ``register(subparsers)`` function,
listed in ``_PLUGINS`` (imported on use, so that the core commands need no extra).  A user error (any
:class:`~keylfd.errors.KeylfdError`, or an option argparse rejects) prints one
line to stderr and exits 2.  A reader that closes the output early
(``keylfd plan ... | head``) ends the command quietly with status 141, as
SIGPIPE does for other tools.
"""

from __future__ import annotations

import argparse
import importlib
import os
import sys
from collections.abc import Sequence

from keylfd.errors import KeylfdError

# Modules with a ``register(subparsers)`` function adding their sub-commands.
_PLUGINS: tuple[str, ...] = ("keylfd.cli.teach", "keylfd.cli.sim", "keylfd.cli.study",
                             "keylfd.cli.ros")


class _Parser(argparse.ArgumentParser):
    """An argument parser whose errors are one line (``--help`` shows the usage); sub-parsers inherit it."""

    def error(self, message: str):  # noqa: ANN201 - NoReturn
        self.exit(2, f"{self.prog}: error: {message} (see {self.prog} --help)\n")


def build_parser() -> argparse.ArgumentParser:
    parser = _Parser(
        prog="keylfd",
        description="Learn an action model and a goal model from keyframe demonstrations.",
    )
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", required=True)
    from keylfd.cli import core

    core.register(sub)
    for name in _PLUGINS:
        importlib.import_module(name).register(sub)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        return int(args.func(args) or 0)
    except KeylfdError as err:
        print(f"keylfd {args.command}: error: {err}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("keylfd: interrupted", file=sys.stderr)
        return 130
    except BrokenPipeError:
        # The reader went away: nothing is left to say, and the interpreter's final flush of stdout
        # must not fail again.
        try:
            os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        except (OSError, ValueError):  # stdout is no file (embedded, captured): nothing to redirect
            pass
        return 141

