"""keylfd.ranges: one check for whole numbers and reals, and the argparse types built on it."""

from __future__ import annotations

import argparse

import numpy as np
import pytest

from keylfd.errors import DataError
from keylfd.ranges import SEED_RANGE, check_float, check_int, float_arg, int_arg, seed_arg


def test_check_int():
    assert check_int(3, "n", 1, 5) == 3 and check_int(np.int64(7), "n", 0) == 7
    for bad in (0, 6, 2.0, True, "3", None):
        with pytest.raises(DataError, match=r"n: expected a whole number in \[1, 5\]"):
            check_int(bad, "n", 1, 5)


def test_check_float():
    assert check_float(0.5, "v", 0.0, 1.0, low_open=True) == 0.5 and check_float(2, "v", 0.0) == 2.0
    for bad in (0.0, 1.5, float("nan"), float("inf"), "0.3", None):
        with pytest.raises(DataError, match=r"v: expected a finite number in \(0, 1\]"):
            check_float(bad, "v", 0.0, 1.0, low_open=True)


def test_argparse_types():
    assert seed_arg("0") == 0 and seed_arg(str(SEED_RANGE[1])) == SEED_RANGE[1]
    for text in ("-1", str(SEED_RANGE[1] + 1), "1.5", "x", ""):
        with pytest.raises(argparse.ArgumentTypeError, match="whole number in"):
            seed_arg(text)
    dt = float_arg(1e-3, 0.1)
    assert dt("0.01") == 0.01
    for text in ("1e-9", "nan", "inf", "-0.01", "0.2", "abc"):
        with pytest.raises(argparse.ArgumentTypeError, match=r"finite number in \[0.001, 0.1\]"):
            dt(text)
    with pytest.raises(argparse.ArgumentTypeError, match=">= 2"):
        int_arg(2)("1")
