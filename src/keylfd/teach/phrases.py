"""The teaching commands: the 11 phrases of the paper's Table 1 plus keylfd's two additions.

Text typed or recognised is matched after :func:`normalize`: lower case, curly
apostrophes made straight and then removed (so "let's" = "lets" = "Let’s"),
any other punctuation dropped and runs of whitespace collapsed.
"""

from __future__ import annotations

import difflib
import enum
import re

from keylfd.errors import InvalidChoiceError


class Command(enum.Enum):
    """A teaching command; the value is its canonical phrase."""

    BEGIN = "let's begin the experiment"
    RELEASE_ARM = "release your arm"
    HOLD_ARM = "hold your arm"
    NEW_SKILL = "let's learn a new skill"
    WATCH = "watch me do it"
    GUIDE = "I will guide you"
    START = "start here"
    GO = "go here"
    END = "end here"
    CLOSE_HAND = "close your hand"
    OPEN_HAND = "open your hand"
    # keylfd's additions (not in Table 1): learning and trying happen after the
    # demonstrations, which the paper does offline.
    LEARN = "learn"
    TRY = "try it"

    @property
    def phrase(self) -> str:
        return self.value


#: The 11 speech commands of Table 1, in the table's order.
TABLE1: tuple[Command, ...] = tuple(c for c in Command if c not in (Command.LEARN, Command.TRY))
#: keylfd's extra session commands (typed, not part of the speech grammar).
EXTRAS: tuple[Command, ...] = (Command.LEARN, Command.TRY)

_APOSTROPHES = re.compile(r"[\u2018\u2019\u02bc`']")
_NON_WORD = re.compile(r"[^a-z0-9 ]+")


def normalize(text: str) -> str:
    """Matching key of a phrase: lower case, no apostrophes or punctuation, single spaces."""
    t = _APOSTROPHES.sub("", str(text).lower())
    t = _NON_WORD.sub(" ", t)
    return " ".join(t.split())


_BY_KEY: dict[str, Command] = {normalize(c.phrase): c for c in Command}


def parse_command(text: str) -> Command:
    """The command a text names.

    Raises
    ------
    InvalidChoiceError
        If the normalised text is none of the 13 phrases; the message lists them.
    """
    cmd = _BY_KEY.get(normalize(text))
    if cmd is None:
        raise InvalidChoiceError("command", text, [c.phrase for c in Command])
    return cmd


def suggest(text: str, extra: tuple[str, ...] = ()) -> str | None:
    """The phrase (of the 13, or of ``extra``) closest to a mistyped ``text``, None if none is close.

    ``difflib``'s ratio >= 0.75 on the normalised text: "start her" -> "start here",
    "lets begin" -> "let's begin the experiment" is too far and gives None.
    """
    phrases = [c.phrase for c in Command] + list(extra)
    by_key = {normalize(p): p for p in phrases}
    hits = difflib.get_close_matches(normalize(text), list(by_key), n=1, cutoff=0.75)
    return by_key[hits[0]] if hits else None


def speech_words(command: Command) -> list[str]:
    """The phrase as the upper-case-free words a speech dictionary spells ("let's" kept)."""
    return command.phrase.lower().split()
