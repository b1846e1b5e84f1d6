"""The one time-series convention of the package, and its one CSV reader and writer.

A :class:`Trace` holds a simulated trajectory on a strictly increasing time grid:
``times[n]``, ``states[nx, n]``, ``outputs[ny, n]``, ``inputs[nw, n]``, each row named.
FMPy's record arrays are converted into this once, at the adapter's boundary.

Every CSV the tool reads or writes (``fmu-falsify robustness --trace``, ``simulate --input
NAME=FILE.csv`` and ``--csv``, counterexamples) is a ``time`` column and then one column per
signal; :func:`read_csv` reads it into a :class:`CsvTable` and :func:`csv_text` /
:func:`write_csv` write it. Errors (:class:`~fmu_falsifier.errors.SignalError`) name the file, the
row (its line number in the file) and the column.

>>> tr = Trace(times=np.array([0.0, 1.0]), states=np.zeros((0, 2)), outputs=np.array([[1.0, 2.0]]),
...            inputs=np.zeros((0, 2)), output_names=("y",))
>>> tr["y"]
array([1., 2.])
"""

from __future__ import annotations

import csv
import io
import math
import os
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from .errors import SignalError


@dataclass(frozen=True)
class Trace:
    """A simulated trajectory: every state, output and input sampled on ``times``.

    ``stages`` holds what a fixed-step integrator needs for its exact (discrete) adjoint; it is
    ``None`` for adaptive solvers and co-simulation. ``events`` are the times of the events the
    simulation handled (state events between grid points included; the samples at an event
    instant are the values after it). ``termination`` says why the trace ends before the
    requested stop time (the model asked to terminate), else ``None``.
    """

    times: np.ndarray
    states: np.ndarray
    outputs: np.ndarray
    inputs: np.ndarray
    state_names: tuple[str, ...] = ()
    output_names: tuple[str, ...] = ()
    input_names: tuple[str, ...] = ()
    stages: object | None = field(default=None, compare=False, repr=False)
    info: Mapping[str, object] = field(default_factory=dict, compare=False, repr=False)
    events: tuple[float, ...] = field(default=(), compare=False, repr=False)
    termination: str | None = field(default=None, compare=False)

    def __post_init__(self) -> None:
        n = len(self.times)
        for what, arr, names in (("states", self.states, self.state_names),
                                 ("outputs", self.outputs, self.output_names),
                                 ("inputs", self.inputs, self.input_names)):
            if arr.ndim != 2 or arr.shape[1] != n:
                raise ValueError(f"Trace.{what} has shape {arr.shape}; expected (k, {n})")
            if names and len(names) != arr.shape[0]:
                raise ValueError(f"Trace.{what} has {arr.shape[0]} rows but {len(names)} names")
        if n > 1 and not np.all(np.diff(self.times) > 0):
            raise ValueError("Trace.times must be strictly increasing")

    @property
    def names(self) -> tuple[str, ...]:
        """Every signal name, outputs first (outputs win over states and inputs of the same name)."""
        return self.output_names + self.state_names + self.input_names

    def __contains__(self, name: object) -> bool:
        return name in self.names

    def __getitem__(self, name: str) -> np.ndarray:
        for names, arr in ((self.output_names, self.outputs), (self.state_names, self.states),
                           (self.input_names, self.inputs)):
            if name in names:
                return arr[names.index(name)]
        raise SignalError(f"no signal named {name!r} in the trace; it has {', '.join(self.names)}")

    def signals(self) -> dict[str, np.ndarray]:
        """A name → values mapping of every signal (what the STL monitor consumes)."""
        return {name: self[name] for name in reversed(self.names)}

    def index_of(self, t: float) -> int:
        """Index of the grid point at (or nearest to) time ``t``."""
        return int(np.argmin(np.abs(self.times - t)))


# ---------------------------------------------------------------------------------------------------------
# CSV tables: ``time`` then one column per signal
# ---------------------------------------------------------------------------------------------------------

@dataclass(frozen=True)
class CsvTable:
    """A numeric CSV table: ``times[n]`` and ``values[len(names), n]``, checked finite.

    ``lines`` are the file's line numbers of the data rows (``header_line`` of the header), so
    that later checks can still name the row.
    """

    path: str
    names: tuple[str, ...]
    times: np.ndarray
    values: np.ndarray
    header_line: int = 1
    lines: tuple[int, ...] = ()

    def column(self, name: str) -> np.ndarray:
        return self.values[self.names.index(name)]

    def columns(self) -> dict[str, np.ndarray]:
        """A name → values mapping of every column (copies)."""
        return {n: self.values[i].copy() for i, n in enumerate(self.names)}

    def require_span(self, start: float, stop: float) -> None:
        """Raise unless the table covers ``[start, stop]`` (to a relative 1e-9)."""
        tol = 1e-9 * max(1.0, abs(float(stop)))
        if self.times[0] > start + tol:
            raise SignalError(f"{self.path}: row {self.lines[0]}, column 1 ('time'): the signal starts at "
                              f"{self.times[0]:g} s but the simulation starts at {start:g} s")
        if self.times[-1] < stop - tol:
            raise SignalError(f"{self.path}: row {self.lines[-1]}, column 1 ('time'): the signal ends at "
                              f"{self.times[-1]:g} s but the horizon is {stop:g} s")

    def sample(self, times: np.ndarray, names: Sequence[str] | None = None) -> np.ndarray:
        """The columns ``names`` (default: all) at ``times``: see :func:`sample_table`."""
        order = None if names is None else [self.names.index(n) for n in names]
        return sample_table(self.times, self.values, times, order)


def sample_table(t: np.ndarray, table: np.ndarray, times: np.ndarray, order: Sequence[int] | None = None,
                 ) -> np.ndarray:
    """Values of an fmpy-style input table at ``times``: linear between rows, right limits at steps.

    Two rows with the same time are a step (the value from that time on is the second row's).
    """
    order = list(range(table.shape[0])) if order is None else list(order)
    tol = 1e-9 * max(1.0, float(np.max(np.abs(t))) if len(t) else 1.0)
    out = np.empty((len(order), len(times)))
    for k, tk in enumerate(times):
        i = int(np.searchsorted(t, tk + tol, side="right")) - 1
        if i < 0:
            out[:, k] = table[order, 0]
        elif abs(t[i] - tk) <= tol or i == len(t) - 1:
            out[:, k] = table[order, i]
        else:
            a = (tk - t[i]) / (t[i + 1] - t[i])
            out[:, k] = table[order, i] + a * (table[order, i + 1] - table[order, i])  # exact if equal
    return out


def _csv_rows(path: str) -> list[tuple[int, list[str]]]:
    """``(line number, cells)`` of every row that is not blank and not a ``#`` comment."""
    try:
        with open(path, newline="", encoding="utf-8-sig") as fh:
            reader = csv.reader(fh)
            return [(reader.line_num, r) for r in reader
                    if r and any(c.strip() for c in r) and not r[0].lstrip().startswith("#")]
    except FileNotFoundError:
        raise SignalError(f"{path}: no such file") from None
    except (OSError, UnicodeDecodeError, csv.Error) as exc:
        raise SignalError(f"{path}: cannot read the file: {exc}") from None


def _header(path: str, line: int, row: list[str]) -> tuple[str, ...]:
    header = [h.strip().strip('"') for h in row]
    if header[0].lower() != "time":
        raise SignalError(f"{path}: row {line}, column 1: the first column must be 'time', found {header[0]!r}")
    seen: dict[str, int] = {}
    for c, name in enumerate(header[1:], start=2):
        if not name:
            raise SignalError(f"{path}: row {line}, column {c}: empty column name in the header")
        if name in seen:
            raise SignalError(f"{path}: row {line}, column {c}: {name!r} repeats column {seen[name]}")
        seen[name] = c
    return tuple(header)


def _cell(path: str, line: int, column: int, name: str, cell: str) -> float:
    try:
        v = float(cell)
    except ValueError:
        raise SignalError(f"{path}: row {line}, column {column} ({name!r}): expected a number, "
                          f"found {cell.strip()!r}") from None
    if not math.isfinite(v):
        raise SignalError(f"{path}: row {line}, column {column} ({name!r}): expected a finite number, "
                          f"found {cell.strip()!r}")
    return v


def read_csv(path: str | os.PathLike[str], *, steps: bool = True, expected: str = "time,<signal>,...",
             ) -> CsvTable:
    """Read a CSV table whose first column is ``time``.

    Blank lines and lines starting with ``#`` are skipped; names may be quoted (CSV rules).
    ``steps=True`` allows two rows with the same time (a step, as in fmpy's input tables);
    ``steps=False`` wants strictly increasing times (a sampled trace). ``expected`` is the header
    named in the message about an empty file.
    """
    p = os.fspath(path)
    rows = _csv_rows(p)
    if not rows:
        raise SignalError(f"{p}: the file is empty; expected a header row {expected!r}")
    hline, hrow = rows[0]
    header = _header(p, hline, hrow)
    if len(rows) < 2:
        raise SignalError(f"{p}: a header but no data rows")
    data = np.empty((len(rows) - 1, len(header)))
    for r, (line, row) in enumerate(rows[1:]):
        if len(row) != len(header):
            raise SignalError(f"{p}: row {line}: {len(row)} cell(s), expected {len(header)} ({','.join(header)})")
        data[r] = [_cell(p, line, c + 1, header[c], cell) for c, cell in enumerate(row)]
    t = data[:, 0].copy()
    lines = tuple(line for line, _ in rows[1:])
    d = np.diff(t)
    bad = np.flatnonzero(d < 0 if steps else d <= 0)
    if bad.size:
        k = int(bad[0]) + 1
        rule = "times must not decrease" if steps else "times must increase"
        raise SignalError(f"{p}: row {lines[k]}, column 1 ('time'): {rule} ({t[k]:g} after {t[k - 1]:g})")
    return CsvTable(p, header[1:], t, data[:, 1:].T.copy(), hline, lines)


def csv_text(times: np.ndarray, names: Sequence[str], values: np.ndarray) -> str:
    """The CSV text of ``values[len(names), len(times)]``: header ``time,<names>``, exact floats."""
    buf = io.StringIO()
    out = csv.writer(buf, lineterminator="\n")
    out.writerow(["time", *names])
    values = np.asarray(values, dtype=float).reshape(len(names), len(times))
    for k, t in enumerate(times):
        out.writerow([repr(float(t)), *(repr(float(v)) for v in values[:, k])])
    return buf.getvalue()


def write_csv(path: str | os.PathLike[str], times: np.ndarray, names: Sequence[str], values: np.ndarray,
              ) -> Path:
    """Write :func:`csv_text` to ``path`` (its folder is created); returns the path."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(csv_text(times, names, values), encoding="utf-8")
    return path
