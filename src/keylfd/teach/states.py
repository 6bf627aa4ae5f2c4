"""The teaching session's state machine (the paper's Table 1): states, modes, and what is valid when.

:class:`keylfd.teach.session.Session` drives it; a front end asks :func:`valid_commands` which
buttons to enable and :func:`why_invalid` what to say about a refused command.
"""

from __future__ import annotations

import enum

from keylfd.teach.phrases import Command


class State(enum.Enum):
    NOT_STARTED = "not started"
    IDLE = "idle"
    READY = "ready"
    DEMONSTRATING = "demonstrating"


class Mode(enum.Enum):
    KINESTHETIC = "kinesthetic"
    GOAL_ONLY = "goal_only"


C, S = Command, State
_ARM_AND_HAND = (C.RELEASE_ARM, C.HOLD_ARM, C.CLOSE_HAND, C.OPEN_HAND)

#: (state, command) -> state after the command succeeds.  Anything absent is invalid.
TRANSITIONS: dict[tuple[State, Command], State] = {
    (S.NOT_STARTED, C.BEGIN): S.IDLE,
    **{(S.IDLE, c): S.IDLE for c in _ARM_AND_HAND},
    (S.IDLE, C.NEW_SKILL): S.READY,
    **{(S.READY, c): S.READY for c in (*_ARM_AND_HAND, C.NEW_SKILL, C.WATCH, C.GUIDE, C.LEARN, C.TRY)},
    (S.READY, C.START): S.DEMONSTRATING,
    **{(S.DEMONSTRATING, c): S.DEMONSTRATING for c in (*_ARM_AND_HAND, C.GO)},
    (S.DEMONSTRATING, C.END): S.READY,
}

#: Why a command is not valid in a state (the most common mistakes); a generic reason otherwise.
_WHY: dict[tuple[State | None, Command], str] = {
    (S.NOT_STARTED, None): "the experiment has not begun (say \"let's begin the experiment\")",
    (None, C.BEGIN): "the experiment has already begun",
    (S.IDLE, C.START): "no skill is chosen yet (say \"let's learn a new skill\")",
    (S.IDLE, C.WATCH): "no skill is chosen yet (say \"let's learn a new skill\")",
    (S.IDLE, C.GUIDE): "no skill is chosen yet (say \"let's learn a new skill\")",
    (S.IDLE, C.LEARN): "no skill is chosen yet",
    (S.IDLE, C.TRY): "no skill is chosen yet",
    (None, C.GO): "no demonstration is in progress (say \"start here\" first)",
    (None, C.END): "no demonstration is in progress",
    (S.DEMONSTRATING, C.START): "a demonstration is already in progress (say \"end here\" to finish it)",
    (S.DEMONSTRATING, None): "a demonstration is in progress (say \"end here\" first)",
}


def valid_commands(state: State) -> tuple[Command, ...]:
    return tuple(c for c in Command if (state, c) in TRANSITIONS)


def why_invalid(state: State, cmd: Command) -> str:
    # Before the experiment begins that is the reason for everything; otherwise the command's own.
    order = ((state, cmd), (state, None), (None, cmd)) if state is State.NOT_STARTED else \
        ((state, cmd), (None, cmd), (state, None))
    for key in order:
        if key in _WHY:
            return _WHY[key]
    return f"{cmd.phrase!r} is not valid while {state.value}"
