"""Robustness of a formula on a trace CSV (a header ``time,<name>,<name>...`` then one row per sample)."""

from __future__ import annotations

import os

import numpy as np

from ..errors import SignalError
from ..trace import read_csv
from .ast import Formula
from .evaluate import robustness
from .parser import parse
from .result import Robustness
from .signals import check_signals

__all__ = ["read_trace_csv", "robustness_from_csv"]


def read_trace_csv(path: str | os.PathLike[str]) -> tuple[np.ndarray, dict[str, np.ndarray]]:
    """``(times, {name: values})`` of a trace CSV (:func:`fmu_falsifier.trace.read_csv`, times increasing).

    Errors (:class:`SignalError`) name the file, the row (its line number) and the column.
    """
    table = read_csv(path, steps=False)
    return table.times, table.columns()


def robustness_from_csv(formula_text: str | Formula, csv_path: str | os.PathLike[str]) -> Robustness:
    """Parse ``formula_text``, read the CSV trace, check the signal names, and evaluate (for the CLI)."""
    f = parse(formula_text) if isinstance(formula_text, str) else formula_text
    t, sig = read_trace_csv(csv_path)
    try:
        check_signals(f, sig)
    except SignalError as e:
        raise SignalError(f"{os.fspath(csv_path)}: {e}") from None
    return robustness(f, sig, times=t)
