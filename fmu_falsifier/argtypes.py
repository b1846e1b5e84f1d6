"""argparse types for the command-line options of ``fmu-falsify`` and of the pytest plugin: a bad
value is a usage error naming what was expected (no heavy imports: the plugin loads this at every
pytest start)."""

from __future__ import annotations

import argparse
import math

__all__ = ["positive_float", "nonnegative_float", "positive_int", "seed"]


def _real(s: str, ok, what: str) -> float:
    """``s`` as a finite number for which ``ok`` holds, else a usage error saying ``what`` was expected."""
    try:
        v = float(s)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a number, got {s!r}") from None
    if not (math.isfinite(v) and ok(v)):
        raise argparse.ArgumentTypeError(f"expected {what}, got {s!r}")
    return v


def positive_float(s: str) -> float:
    return _real(s, lambda v: v > 0, "a positive number")


def nonnegative_float(s: str) -> float:
    return _real(s, lambda v: v >= 0, "a number >= 0")


def positive_int(s: str) -> int:
    try:
        v = int(s)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a whole number, got {s!r}") from None
    if v < 1:
        raise argparse.ArgumentTypeError(f"expected a positive whole number, got {s!r}")
    return v


def seed(s: str) -> int:
    try:
        v = int(s)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a whole number, got {s!r}") from None
    if v < 0:
        raise argparse.ArgumentTypeError(f"expected a non-negative whole number, got {s!r}")
    return v
