"""Options and arguments shared by several commands: types, ``NAME=VALUE`` pairs, grids, inputs."""

from __future__ import annotations

import argparse
import math
from collections.abc import Callable, Iterator, Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

from ..argtypes import positive_float, positive_int, seed
from ..errors import SignalError
from ..names import did_you_mean
from .output import UsageError

if TYPE_CHECKING:
    import numpy as np

    from ..fmu import FmuSystem


class LazyChoices(Sequence):
    """argparse ``choices`` read from ``load()`` on first use (a value to check, ``--help``), so that
    registering a command does not import the module that owns the list (the CLI starts fast). Give
    the option a ``metavar`` (argparse formats the choices when the option is added otherwise) and
    name them in its help with ``%(choices)s``."""

    def __init__(self, load: Callable[[], Sequence[str]]) -> None:
        self.load, self.values = load, None

    def _values(self) -> Sequence[str]:
        if self.values is None:
            self.values = tuple(self.load())
        return self.values

    def __getitem__(self, i):  # noqa: ANN001
        return self._values()[i]

    def __len__(self) -> int:
        return len(self._values())

    def __iter__(self) -> Iterator[str]:
        return iter(self._values())

    def __contains__(self, value: object) -> bool:
        return value in self._values()

    def __str__(self) -> str:   # ``%(choices)s`` in a help text
        return ", ".join(self._values())


# -- argparse types: fmu_falsifier.argtypes (shared with the pytest plugin) ---------------------------

# -- option groups -------------------------------------------------------------------------------

class RegisteredMethods:
    """``", ".join`` of the search registry's method names, looked up when a help text is shown."""

    def __str__(self) -> str:
        from ..search.registry import available

        return ", ".join(available())


class StoreWithMethods(argparse.Action):
    """An option that stores its value and whose help may say ``%(methods)s``: the registered
    search methods, from the registry (the one list), looked up only when the help is shown."""

    def __init__(self, *args: Any, **kwargs: Any) -> None:
        super().__init__(*args, **kwargs)
        self.methods = RegisteredMethods()

    def __call__(self, parser: argparse.ArgumentParser, namespace: argparse.Namespace, values: Any,
                 option_string: str | None = None) -> None:
        setattr(namespace, self.dest, values)


def add_simulation_options(p: argparse.ArgumentParser) -> None:
    """``FMU``, ``--input``, ``--start`` and ``--grid`` (simulate, linearize)."""
    p.add_argument("fmu", metavar="FMU", help="the FMU file (FMI 2.0 or 3.0, .fmu)")
    p.add_argument("--input", action="append", metavar="NAME=VALUE|NAME=FILE.csv",
                   help="a constant input, or a CSV with a time column and a NAME column")
    p.add_argument("--start", action="append", metavar="NAME=VALUE", help="a start value or parameter")
    p.add_argument("--grid", type=positive_float, default=0.01, metavar="DT", help="grid step (0.01)")


def add_isolate_option(p: argparse.ArgumentParser) -> None:
    """``--isolate`` (a flag, so that ``run --isolate SPEC`` keeps SPEC) and ``--isolate-timeout S``."""
    p.add_argument("--isolate", action="store_true",
                   help="run the FMU in a supervised worker process; a crash or a call longer than "
                   "--isolate-timeout is a failed evaluation, not the end of the run")
    p.add_argument("--isolate-timeout", type=positive_float, default=60.0, metavar="SECONDS",
                   help="with --isolate: the longest one FMU call may take (60)")


def method_name(s: str) -> str:
    """An argparse type: a registered search method, else the error with the closest name."""
    from ..search.registry import available

    name = s.strip().lower()
    if name not in available():
        raise argparse.ArgumentTypeError(f"unknown search method {s!r}{did_you_mean(name, available())}; "
                                         f"valid methods are {', '.join(available())}")
    return name


def add_search_options(p: argparse.ArgumentParser, method: bool = True) -> None:
    """``--method``, ``--seed``, budgets, ``--out``, ``--isolate``, ``--no-margin``, ``--no-gradient-check``
    (run, check, experiment); ``--warm-start`` (run, check)."""
    if method:
        p.add_argument("--method", metavar="METHOD", type=method_name, action=StoreWithMethods,
                       help="override the spec's search method: one of %(methods)s")
        p.add_argument("--warm-start", action="append", default=[], metavar="CSV",
                       help="a counterexample CSV (with X.start.json beside it for start values) simulated "
                       "first and searched from, besides the spec's [search] warm_start; repeatable")
    p.add_argument("--seed", type=seed, help="override the spec's seed")
    p.add_argument("--max-sims", type=positive_int, metavar="N", help="simulation budget")
    p.add_argument("--time-limit", type=positive_float, metavar="S", help="time budget (s)")
    p.add_argument("--out", metavar="DIR", help="write the artifacts under DIR")
    add_isolate_option(p)
    p.add_argument("--no-margin", action="store_true",
                   help="skip the linearized worst-case margin (two extra simulations)")
    p.add_argument("--no-gradient-check", action="store_true",
                   help="trust the gradient and the margin's linearization without the run's own check against "
                   "differences of the simulation (four simulations; for a user who ran gradcheck)")
    p.add_argument("--stop-on-margin", type=positive_float, metavar="M",
                   help="stop the search after its first simulation when the worst-case margin over the "
                   "spec's input class (estimate and simulated vertex) is at least M")
    p.add_argument("--gradient-memory", type=positive_float, metavar="MB",
                   help="memory budget of one gradient's Jacobians (default 1000 MB): dense, sparse or "
                   "recomputed storage, whichever fits (overrides [simulation] gradient_memory_mb)")


# -- values --------------------------------------------------------------------------------------

def assignments(option: str, items: Sequence[str] | None) -> list[tuple[str, str]]:
    """``NAME=VALUE`` items as pairs."""
    out = []
    for item in items or ():
        name, sep, value = item.partition("=")
        if not sep or not name.strip() or not value.strip():
            raise UsageError(f"{option} {item!r}: expected NAME=VALUE")
        out.append((name.strip(), value.strip()))
    return out


def number(option: str, name: str, value: str) -> float:
    try:
        v = float(value)
    except ValueError:
        raise UsageError(f"{option} {name}={value}: expected a number") from None
    if not math.isfinite(v):
        raise UsageError(f"{option} {name}={value}: expected a finite number")
    return v


def check_names(option: str, names: Sequence[str], known: Sequence[str], what: str) -> None:
    for n in names:
        if n not in known:
            raise UsageError(f"{option} {n}=...: the FMU has no {what} {n!r}{did_you_mean(n, known)}; "
                             f"its {what}s are {', '.join(known) or 'none'}")


def open_fmu(path: str) -> FmuSystem:
    from ..fmu import FmuSystem
    if not Path(path).is_file():
        raise UsageError(f"{path}: no such FMU file")
    return FmuSystem(path)


def grid(stop: float, dt: float, extra: Sequence[float] = ()) -> np.ndarray:
    """``0, dt, 2 dt, ..., stop`` (and the ``extra`` times)."""
    import numpy as np

    if not (math.isfinite(stop) and stop > 0):
        raise UsageError(f"--stop {stop:g}: expected a positive number of seconds")
    if not (math.isfinite(dt) and 0 < dt <= stop):
        raise UsageError(f"--grid {dt:g}: expected a positive step no longer than --stop")
    n = int(round(stop / dt))
    t = np.arange(n + 1, dtype=float) * dt
    if t[-1] < stop - 1e-9 * stop:
        t = np.append(t, stop)
    t[-1] = stop if abs(t[-1] - stop) < 1e-9 * stop else t[-1]
    return np.unique(np.concatenate([t, np.asarray(extra, dtype=float)]))


def input_values(system: FmuSystem, items: Sequence[str] | None, times: np.ndarray) -> dict[str, Any]:
    """``--input NAME=VALUE`` or ``--input NAME=FILE.csv`` (a ``time`` column and a ``NAME`` column)."""
    out: dict[str, Any] = {}
    pairs = assignments("--input", items)
    check_names("--input", [n for n, _ in pairs], system.input_names, "input")
    for name, value in pairs:
        try:
            number("--input", name, value)
        except UsageError:
            if value.strip().lower() in ("true", "false"):
                out[name] = typed_number("--input", system, name, value)
                continue
            if not (value.lower().endswith(".csv") or Path(value).is_file()):
                raise UsageError(f"--input {name}={value}: expected a number or a CSV file") from None
        else:
            out[name] = typed_number("--input", system, name, value)
            continue
        from ..trace import read_csv

        table = read_csv(value, steps=True, expected=f"time,{name}")
        col = name if name in table.names else (table.names[0] if len(table.names) == 1 else None)
        if col is None:
            raise SignalError(f"{value}: row {table.header_line}: no column {name!r} "
                              f"(columns: {', '.join(['time', *table.names])})")
        table.require_span(float(times[0]), float(times[-1]))
        out[name] = table.sample(times, [col])[0]
    return out


def typed_number(option: str, system: FmuSystem, name: str, value: str) -> float:
    """``value`` for the FMU variable ``name``: a number of its type (Boolean also true/false)."""
    var = system.variables[name]
    if var.type == "Boolean" and value.strip().lower() in ("true", "false"):
        return 1.0 if value.strip().lower() == "true" else 0.0
    v = number(option, name, value)
    if var.type in ("Integer", "Enumeration") and v != round(v):
        raise UsageError(f"{option} {name}={value}: {name} is an {var.type}; expected a whole number")
    if var.type == "Boolean" and v not in (0.0, 1.0):
        raise UsageError(f"{option} {name}={value}: {name} is a Boolean; expected true, false, 0 or 1")
    if var.type == "Integer":
        from ..fmu.variables import integer_limits_problem

        text = value.strip()
        exact = int(text) if text.lstrip("+-").isdigit() else v   # the text's integer: exact beyond 2^53
        if why := integer_limits_problem(getattr(var, "fmi_type", "") or "Integer", exact, exact):
            raise UsageError(f"{option} {name}={value}: {why}")
    return v


def start_values(system: FmuSystem, items: Sequence[str] | None) -> dict[str, float | str]:
    """``--start NAME=VALUE``: a number of the variable's type, or text for a String parameter."""
    from ..support import UnsupportedError, start_refusal

    pairs = assignments("--start", items)
    check_names("--start", [n for n, _ in pairs], system.variable_names, "variable")
    refused = [why for n, _ in pairs if system.variables[n].type != "String" and (why := start_refusal(system, n))]
    if refused:   # what a spec's [initial] or [parameters] would be refused with, word for word
        raise UnsupportedError(system.name, refused)
    out: dict[str, float | str] = {}
    for n, v in pairs:
        var = system.variables[n]
        if var.type == "String":
            if var.causality not in ("parameter", "input") or var.variability == "constant":
                raise UsageError(f"--start {n}=...: {n} is a String {var.causality} ({var.variability}); "
                                 "only String parameters can be set")
            out[n] = v
        else:
            out[n] = typed_number("--start", system, n, v)
    return out
