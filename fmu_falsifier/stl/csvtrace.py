"""Robustness of a formula on a trace CSV (a header ``time,<name>,<name>...`` then one row per sample)."""

from __future__ import annotations

import math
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


#: The most samples a trace read onto a uniform grid may have.
MAX_GRID_SAMPLES = 10_000_000
GRID_HINT = ("; a variable-step trace (a Simulink log, repeated times at events) is read onto a uniform grid "
             "with grid=STEP (fmu-falsify robustness --grid STEP): linear between rows, a repeated time as a step")


def read_trace_csv(path: str | os.PathLike[str], grid: float | None = None,
                   ) -> tuple[np.ndarray, dict[str, np.ndarray]]:
    """``(times, {name: values})`` of a trace CSV (:func:`fmu_falsifier.trace.read_csv`, times increasing).

    ``grid`` (seconds): read the trace onto the uniform grid ``t0, t0 + grid, ...`` up to its last time,
    linear between its rows and, at a time given twice (a solver's event), the value after the step,
    as fmpy reads an input table. That is how a variable-step log (Simulink's, with repeated times at
    zero crossings) is monitored; the discrete-time monitor needs equally spaced samples.

    Errors (:class:`SignalError`) name the file, the row (its line number) and the column.
    """
    if grid is None:
        table = read_csv(path, steps=False)
        return table.times, table.columns()
    if not (isinstance(grid, int | float) and math.isfinite(grid) and grid > 0):
        raise SignalError(f"{os.fspath(path)}: the grid step must be a positive number of seconds, got {grid!r}")
    table = read_csv(path, steps=True)
    t0, t1 = float(table.times[0]), float(table.times[-1])
    count = int(math.floor((t1 - t0) / grid * (1 + 1e-12))) + 1
    if count > MAX_GRID_SAMPLES:
        raise SignalError(f"{os.fspath(path)}: a grid of {grid:g} s over [{t0:g}, {t1:g}] s is {count} samples "
                          f"(at most {MAX_GRID_SAMPLES}); pass a coarser grid")
    times = t0 + grid * np.arange(count)
    values = table.sample(times)
    return times, {n: values[i] for i, n in enumerate(table.names)}


def robustness_from_csv(formula_text: str | Formula, csv_path: str | os.PathLike[str],
                        grid: float | None = None) -> Robustness:
    """Parse ``formula_text``, read the CSV trace (onto ``grid``, if given: :func:`read_trace_csv`), check
    the signal names, and evaluate (for the CLI)."""
    f = parse(formula_text) if isinstance(formula_text, str) else formula_text
    try:
        t, sig = read_trace_csv(csv_path, grid)
    except SignalError as e:
        raise SignalError(f"{e}{GRID_HINT}" if grid is None and "times must increase" in str(e) else str(e)) from None
    try:
        check_signals(f, sig)
    except SignalError as e:
        raise SignalError(f"{os.fspath(csv_path)}: {e}") from None
    try:
        return robustness(f, sig, times=t)
    except SignalError as e:
        if grid is None and "not uniform" in str(e):
            raise SignalError(f"{os.fspath(csv_path)}: {e}{GRID_HINT}") from None
        raise
