"""Names a user types (teachers, skills): what is accepted, and how any stored name is printed.

A name is 1 to :data:`MAX_NAME_LENGTH` characters, not only whitespace, with no
control or format characters (newlines, tabs, ANSI escapes, bidi overrides):
names end up in table rows and on terminals, where such characters break the
layout or act on the terminal.  Stores written before this check may still
hold such names, so everything that prints a stored name goes through
:func:`printable`.
"""

from __future__ import annotations

import unicodedata

from keylfd.errors import DataError

#: Longest accepted name, in characters.
MAX_NAME_LENGTH = 64


def _is_control(ch: str) -> bool:
    # Unicode "C*" categories: control (Cc), format (Cf), surrogate, private use, unassigned.
    return unicodedata.category(ch).startswith("C")


def printable(text: str, limit: int | None = None) -> str:
    """``text`` with every control/format character escaped (``\\n``, ``\\x1b``, ``\\u202e``).

    Parameters
    ----------
    text : str
    limit : int, optional
        Keep at most this many characters of the result, ending in "…" when cut.
    """
    out = "".join(ch.encode("unicode_escape").decode("ascii") if _is_control(ch) else ch for ch in str(text))
    if limit is not None and len(out) > limit:
        out = out[:max(limit - 1, 0)] + "…"
    return out


def check_name(value: object, what: str) -> str:
    """``value`` if it is a valid name, else a :class:`~keylfd.errors.DataError` naming ``what``.

    Raises
    ------
    DataError
        Not a string, empty or whitespace only, longer than MAX_NAME_LENGTH, or
        containing a control/format character (the message says which and where).
    """
    if not isinstance(value, str):
        raise DataError(f"{what}: expected a name (text), got {type(value).__name__}")
    if not value.strip():
        raise DataError(f"{what}: expected a name of 1 to {MAX_NAME_LENGTH} characters, got an empty or "
                        "whitespace-only one")
    if len(value) > MAX_NAME_LENGTH:
        raise DataError(f"{what}: a name has at most {MAX_NAME_LENGTH} characters, got {len(value)} "
                        f"('{printable(value, 20)}')")
    for i, ch in enumerate(value):
        if _is_control(ch):
            raise DataError(f"{what}: '{printable(value)}' has a control character "
                            f"({printable(ch)}) at position {i + 1}; use letters, digits, spaces "
                            "or punctuation")
    return value
