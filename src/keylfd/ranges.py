"""Valid ranges of numbers given by a user: one check for integers, one for reals, and their argparse types.

:func:`check_int` and :func:`check_float` raise a :class:`~keylfd.errors.DataError`
naming the value and its valid range; :func:`int_arg` and :func:`float_arg`
make argparse ``type=`` functions of them, so a command-line option is
checked while it is parsed, before any work starts.
"""

from __future__ import annotations

import argparse
import math
import numbers
from collections.abc import Callable

from keylfd.errors import DataError

#: Valid seeds (``random_state`` of numpy's generators and of the simulator): 0 .. 2**32 - 1.
SEED_RANGE = (0, 2**32 - 1)


def _num(v: float) -> str:
    return str(v) if isinstance(v, int) else f"{v:g}"


def _describe(kind: str, low: float | None, high: float | None, low_open: bool = False) -> str:
    if low is not None and high is not None:
        return f"{kind} in {'(' if low_open else '['}{_num(low)}, {_num(high)}]"
    if low is not None:
        return f"{kind} {'>' if low_open else '>='} {_num(low)}"
    if high is not None:
        return f"{kind} <= {_num(high)}"
    return kind


def check_int(value: object, name: str, low: int | None = None, high: int | None = None) -> int:
    """``value`` as an int if it is a whole number in ``low`` .. ``high`` (inclusive; None: unbounded)."""
    if isinstance(value, numbers.Integral) and not isinstance(value, bool):
        v = int(value)
        if (low is None or v >= low) and (high is None or v <= high):
            return v
    raise DataError(f"{name}: expected {_describe('a whole number', low, high)}, got {value!r}")


def check_float(value: object, name: str, low: float | None = None, high: float | None = None,
                low_open: bool = False) -> float:
    """``value`` as a float if it is a finite real in ``low`` .. ``high``.

    ``low`` is excluded if ``low_open``.
    """
    if isinstance(value, numbers.Real) and not isinstance(value, bool) and math.isfinite(v := float(value)):
        if (low is None or v > low or (v == low and not low_open)) and (high is None or v <= high):
            return v
    raise DataError(f"{name}: expected {_describe('a finite number', low, high, low_open)}, got {value!r}")


def int_arg(low: int | None = None, high: int | None = None) -> Callable[[str], int]:
    """argparse ``type=`` for a whole number in ``low`` .. ``high``."""

    def parse(text: str) -> int:
        try:
            value = int(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"expected {_describe('a whole number', low, high)}, "
                                             f"got {text!r}") from None
        try:
            return check_int(value, "value", low, high)
        except DataError:
            raise argparse.ArgumentTypeError(f"expected {_describe('a whole number', low, high)}, "
                                             f"got {text}") from None

    parse.__name__ = "whole number"  # argparse names the type in its messages
    return parse


def float_arg(low: float | None = None, high: float | None = None,
              low_open: bool = False) -> Callable[[str], float]:
    """argparse ``type=`` for a finite number in ``low`` .. ``high``."""

    def parse(text: str) -> float:
        try:
            return check_float(float(text), "value", low, high, low_open)
        except (ValueError, DataError):
            raise argparse.ArgumentTypeError(f"expected {_describe('a finite number', low, high, low_open)}, "
                                             f"got {text!r}") from None

    parse.__name__ = "number"
    return parse


#: argparse type of every ``--seed`` option.
seed_arg = int_arg(*SEED_RANGE)
