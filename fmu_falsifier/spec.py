"""Spec files: a falsification problem written down in TOML, validated all at once.

A spec names an FMU (path relative to the spec file), the inputs to search and how they are
parameterized, start values or parameters (fixed, or a range to search), the horizon and grid,
solver tolerances, one or more named STL requirements, and the search method, budget and seed.
See ``docs/spec-reference.md`` for every key.

:func:`load_spec` checks the whole file before returning and raises one
:class:`~fmu_falsifier.errors.SpecError` listing *every* problem, each naming the file, the
field, what was expected and what was found::

    specs/sc.toml: [inputs.Fs] range = [4.01, 3.99]: lower bound must be below upper (line 9)

>>> spec = load_spec("specs/steam_condenser.toml")                      # doctest: +SKIP
>>> problem = spec.problem("pressure")                                  # doctest: +SKIP
>>> result = falsify(problem, search=spec.strategy(), budget=spec.budget(), seed=spec.seed)  # doctest: +SKIP
"""

from __future__ import annotations

import difflib
import math
import re
from collections.abc import Iterable, Mapping
from dataclasses import dataclass, field
from functools import cached_property
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
import tomllib

from .budget import Budget
from .errors import FalsifierError, SpecError, StlSyntaxError
from .problem import TIGHT, Problem, Requirement, SimulationOptions
from .signals import InitialSpace, InputRange, InputSpace

if TYPE_CHECKING:
    from .fmu import FmuSystem
    from .search.base import Strategy

#: The search methods the CLI documents; the registry may know more (they are accepted too).
METHODS = ("ur", "sa", "gd", "ur+gd", "sa+gd", "cmaes", "cmaes+gd")
#: Input parameterizations: ``grid`` is the free-form signal on the simulation grid (held per step).
PARAMETERIZATIONS = ("grid", "hold", "linear", "pchip")
SOLVERS = ("rk4", "cvode", "radau", "lsoda")

_TOP_KEYS = ("name", "description", "fmu", "horizon", "grid", "seed", "simulation", "confirmation",
             "inputs", "initial", "parameters", "requirements", "search", "budget", "markers")
_SIM_KEYS = ("solver", "rtol", "atol", "substeps")
_INPUT_KEYS = ("range", "nominal", "parameterization", "control_points", "varying_times", "min_step",
               "description")
_REQ_KEYS = ("formula", "description")
_SEARCH_KEYS = ("method", "options")
_BUDGET_KEYS = ("max_simulations", "max_seconds", "max_linearizations")


# ---------------------------------------------------------------------------------------------------------
# The validated spec
# ---------------------------------------------------------------------------------------------------------

@dataclass(frozen=True)
class InputSpec:
    """One searched FMU input: its box, nominal value and parameterization."""

    name: str
    lower: float
    upper: float
    nominal: float | None = None
    parameterization: str = "grid"
    control_points: int | None = None
    varying_times: bool = False
    min_step: float | None = None
    description: str = ""

    def range(self) -> InputRange:
        return InputRange(self.name, self.lower, self.upper, self.nominal)


@dataclass(frozen=True)
class RequirementSpec:
    """One named requirement: STL text (parsed once at load time) and a description."""

    name: str
    formula: str
    description: str = ""
    parsed: Any = field(default=None, compare=False, repr=False)

    def requirement(self) -> Requirement:
        if self.parsed is not None:
            return Requirement(self.name, self.formula, self.parsed, self.description)
        return Requirement.parse(self.formula, self.name, self.description)


@dataclass(frozen=True, eq=False)
class Spec:
    """A loaded, validated spec file. Build problems, strategies and budgets from it."""

    path: Path
    name: str
    description: str
    fmu_path: Path
    horizon: float
    grid: float
    inputs: tuple[InputSpec, ...]
    fixed_start: dict[str, float]
    searched_start: tuple[InputRange, ...]
    requirements: tuple[RequirementSpec, ...]
    simulation: SimulationOptions
    confirmation: SimulationOptions
    method: str
    method_options: dict[str, Any]
    max_simulations: int | None
    max_seconds: float | None
    max_linearizations: int | None
    seed: int | None
    data: dict[str, Any] = field(repr=False)
    text: str = field(default="", repr=False)
    _system: Any = field(default=None, repr=False)

    # -- the pieces of a falsification -----------------------------------------------------------------
    @cached_property
    def system(self) -> FmuSystem:
        """The FMU, opened once."""
        if self._system is not None:
            return self._system
        from .fmu import FmuSystem
        return FmuSystem(str(self.fmu_path))

    @property
    def times(self) -> np.ndarray:
        """The simulation grid ``0, grid, 2 grid, ..., horizon``."""
        n = int(round(self.horizon / self.grid))
        return np.arange(n + 1, dtype=float) * self.grid

    @property
    def requirement_names(self) -> tuple[str, ...]:
        return tuple(r.name for r in self.requirements)

    def requirement(self, name: str | None = None) -> RequirementSpec:
        """The requirement called ``name``; ``None`` is allowed when the spec has exactly one."""
        if name is None:
            if len(self.requirements) == 1:
                return self.requirements[0]
            raise FalsifierError(f"{self.path}: the spec has {len(self.requirements)} requirements "
                                 f"({', '.join(self.requirement_names)}); name one")
        for r in self.requirements:
            if r.name == name:
                return r
        hint = _did_you_mean(name, self.requirement_names)
        raise FalsifierError(f"{self.path}: no requirement named {name!r}{hint}"
                             f"; the spec has {', '.join(self.requirement_names)}")

    def input_space(self) -> InputSpace:
        return InputSpace(tuple(i.range() for i in self.inputs), self.times)

    def problem(self, requirement: str | None = None) -> Problem:
        """The :class:`~fmu_falsifier.problem.Problem` of one requirement (``None``: the only one)."""
        req = self.requirement(requirement)
        return Problem(self.system, req.requirement(), self.input_space(),
                       InitialSpace(self.searched_start), dict(self.fixed_start), self.simulation,
                       self.confirmation, name=f"{self.name}/{req.name}")

    def parameterization(self) -> Any:
        """The samplers' input parameterization built from the ``[inputs.*]`` tables."""
        from . import parameterization as par
        return _build_parameterization(par, self)

    def strategy_options(self, method: str | None = None) -> dict[str, Any]:
        """The options :func:`~fmu_falsifier.search.registry.make_strategy` gets for ``method``.

        ``[search] options`` apply to the spec's own method only; every method except ``gd``
        (which searches the full grid signal) gets the parameterization of ``[inputs.*]``.
        """
        method = method or self.method
        opts = dict(self.method_options) if method == self.method else {}
        if "parameterization" not in opts and method.strip().lower() != "gd":
            opts["parameterization"] = self.parameterization()
        return opts

    def strategy(self, method_override: str | None = None, **options: Any) -> Strategy:
        """The search strategy of ``[search]`` (or ``method_override``), with its options."""
        from .search.registry import make_strategy
        method = method_override or self.method
        return make_strategy(method, **{**self.strategy_options(method), **options})

    def budget(self, max_simulations: int | None = None, max_seconds: float | None = None,
               max_linearizations: int | None = None) -> Budget:
        """The ``[budget]`` of the spec; each argument given overrides its field."""
        return Budget(max_simulations=(max_simulations if max_simulations is not None
                                       else self.max_simulations),
                      max_seconds=max_seconds if max_seconds is not None else self.max_seconds,
                      max_linearizations=(max_linearizations if max_linearizations is not None
                                          else self.max_linearizations))

    def describe(self) -> dict[str, Any]:
        """The spec as stored in result files: its path, its resolved FMU and its TOML data."""
        return {"path": str(self.path), "name": self.name, "fmu": str(self.fmu_path), "data": self.data}


def _build_parameterization(par: Any, spec: Spec) -> Any:
    """Map the ``[inputs.*]`` tables onto :mod:`fmu_falsifier.parameterization` objects."""
    builder = getattr(par, "from_spec", None)
    if builder is not None:
        return builder(spec)
    kwargs_list = [dict(name=i.name, kind=i.parameterization, control_points=i.control_points,
                        varying_times=i.varying_times, min_step=i.min_step) for i in spec.inputs]
    make = getattr(par, "make_parameterization", None)
    if make is None:
        raise FalsifierError("fmu_falsifier.parameterization has no builder the spec loader knows")
    return make(kwargs_list, spec.input_space())


# ---------------------------------------------------------------------------------------------------------
# Loading and validation
# ---------------------------------------------------------------------------------------------------------

def _did_you_mean(name: str, candidates: Iterable[str]) -> str:
    """`` (did you mean 'x'?)`` for the closest candidate, or an empty string."""
    cands = list(candidates)
    lower = {c.lower(): c for c in cands}
    if name.lower() in lower and lower[name.lower()] != name:
        return f" (did you mean {lower[name.lower()]!r}?)"
    close = difflib.get_close_matches(name, cands, n=1, cutoff=0.6)
    if not close:
        limit = 1 if len(name) <= 4 else 2
        near = sorted((d, c) for c in cands if (d := _edit_distance(name.lower(), c.lower())) <= limit)
        close = [near[0][1]] if near else []
    return f" (did you mean {close[0]!r}?)" if close else ""


def _edit_distance(a: str, b: str) -> int:
    prev = list(range(len(b) + 1))
    for i, ca in enumerate(a, start=1):
        cur = [i]
        for j, cb in enumerate(b, start=1):
            cur.append(min(prev[j] + 1, cur[j - 1] + 1, prev[j - 1] + (ca != cb)))
        prev = cur
    return prev[-1]


def _fmt(value: Any) -> str:
    """A value as it would be written in TOML (for messages)."""
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, str):
        return '"' + value.replace('"', '\\"') + '"'
    if isinstance(value, float):
        if math.isnan(value):
            return "nan"
        if math.isinf(value):
            return "inf" if value > 0 else "-inf"
        return repr(value)
    if isinstance(value, list):
        return "[" + ", ".join(_fmt(v) for v in value) + "]"
    if isinstance(value, dict):
        return "{" + ", ".join(f"{k} = {_fmt(v)}" for k, v in value.items()) + "}"
    return str(value)


def _kind(value: Any) -> str:
    return {bool: "a boolean", int: "an integer", float: "a number", str: "a string", list: "an array",
            dict: "a table"}.get(type(value), type(value).__name__)


def _is_number(v: Any) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool)


class _Locator:
    """Best-effort line numbers of tables and keys in the TOML text (for messages)."""

    _header = re.compile(r"^\s*\[\s*([^\]\[]+?)\s*\]\s*(#.*)?$")
    _key = re.compile(r"^\s*([A-Za-z0-9_\-\"'.]+)\s*=")

    def __init__(self, text: str) -> None:
        self.lines = text.splitlines()
        self.index: dict[tuple[str, str | None], int] = {}
        table = ""
        for no, line in enumerate(self.lines, start=1):
            m = self._header.match(line)
            if m:
                table = ".".join(p.strip().strip('"\'') for p in m.group(1).split("."))
                self.index.setdefault((table, None), no)
                continue
            k = self._key.match(line)
            if k:
                parts = [p.strip().strip('"\'') for p in k.group(1).split(".")]
                full = ".".join([table, *parts[:-1]]) if table or len(parts) > 1 else ""
                full = full.strip(".")
                self.index.setdefault((full, parts[-1]), no)
                # a dotted key also defines its sub-table
                if len(parts) > 1:
                    self.index.setdefault((".".join([table, *parts[:-1]]).strip("."), None), no)

    def line(self, table: str, key: str | None = None) -> int | None:
        return self.index.get((table, key)) or (self.index.get((table, None)) if key is not None else None)


class _Checker:
    """Collects every problem of one spec file."""

    def __init__(self, text: str) -> None:
        self.problems: list[str] = []
        self.locator = _Locator(text)

    def add(self, table: str, key: str | None, message: str, value: Any = ...,
            line: int | None = None) -> None:
        where = f"[{table}]" if table else ""
        if key is not None:
            where = f"{where} {key}".strip()
            if value is not ...:
                where += f" = {_fmt(value)}"
        ln = line if line is not None else self.locator.line(table, key)
        first, nl, rest = message.partition("\n")
        text = f"{first} (line {ln})" if ln else first
        text = f"{where}: {text}" if where else text
        self.problems.append(text + nl + rest)

    def keys(self, table: str, data: Mapping[str, Any], allowed: Iterable[str]) -> None:
        allowed = tuple(allowed)
        for k in data:
            if k not in allowed:
                hint = _did_you_mean(k, allowed)
                self.add(table, k, f"unknown key{hint}; expected one of {', '.join(allowed)}")

    def table(self, table: str, data: Mapping[str, Any], key: str) -> dict[str, Any]:
        v = data.get(key, {})
        if not isinstance(v, dict):
            self.add(table, key, f"expected a table, found {_kind(v)}", v)
            return {}
        return v

    def number(self, table: str, data: Mapping[str, Any], key: str, default: float | None = None, *,
               required: bool = False, positive: bool = False, integer: bool = False) -> float | None:
        if key not in data:
            if required:
                self.add(table, key, "missing (required)")
            return default
        v = data[key]
        if integer:
            if not isinstance(v, int) or isinstance(v, bool):
                self.add(table, key, f"expected an integer, found {_kind(v)}", v)
                return default
        elif not _is_number(v):
            self.add(table, key, f"expected a number, found {_kind(v)}", v)
            return default
        if not math.isfinite(v):
            self.add(table, key, "expected a finite number", v)
            return default
        if positive and not v > 0:
            self.add(table, key, "expected a positive number", v)
            return default
        return v

    def string(self, table: str, data: Mapping[str, Any], key: str, default: str | None = None, *,
               required: bool = False, choices: Iterable[str] | None = None) -> str | None:
        if key not in data:
            if required:
                self.add(table, key, "missing (required)")
            return default
        v = data[key]
        if not isinstance(v, str):
            self.add(table, key, f"expected a string, found {_kind(v)}", v)
            return default
        if choices is not None and v not in tuple(choices):
            choices = tuple(choices)
            self.add(table, key, f"expected one of {', '.join(choices)}{_did_you_mean(v, choices)}", v)
            return default
        return v

    def interval(self, table: str, key: str, v: Any) -> tuple[float, float] | None:
        """``[lower, upper]``: two finite numbers, lower strictly below upper."""
        if not isinstance(v, list) or len(v) != 2:
            self.add(table, key, f"expected [lower, upper], found {_kind(v)}"
                     + (f" of {len(v)} item(s)" if isinstance(v, list) else ""), v)
            return None
        if not all(_is_number(x) for x in v):
            self.add(table, key, "expected two numbers [lower, upper]", v)
            return None
        lo, hi = float(v[0]), float(v[1])
        if not (math.isfinite(lo) and math.isfinite(hi)):
            self.add(table, key, "bounds must be finite numbers (no nan or inf)", v)
            return None
        if not lo < hi:
            self.add(table, key, "lower bound must be below upper", v)
            return None
        return lo, hi


def load_spec(path: str | Path, *, system: FmuSystem | None = None, opener: Any = None) -> Spec:
    """Read and validate a spec file; raise :class:`SpecError` listing every problem found.

    ``system`` lets a caller pass an already opened FMU (then ``fmu`` is still resolved, but not
    reopened); ``opener(path)`` opens the FMU instead of ``FmuSystem`` (e.g.
    ``functools.partial(IsolatedSystem, timeout=60)`` to run it in a supervised worker process).
    """
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise SpecError(str(path), ["no such spec file"]) from None
    except (OSError, UnicodeDecodeError) as exc:
        raise SpecError(str(path), [f"cannot read the spec file: {exc}"]) from None
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise SpecError(str(path), [f"not valid TOML: {exc}"]) from None
    return _validate(path, text, data, system, opener)


def _validate(path: Path, text: str, data: dict[str, Any], system: Any, opener: Any = None) -> Spec:
    c = _Checker(text)
    c.keys("", data, _TOP_KEYS)

    name = c.string("", data, "name", path.stem) or path.stem
    description = c.string("", data, "description", "") or ""

    # -- the FMU ---------------------------------------------------------------------------------------
    fmu_rel = c.string("", data, "fmu", required=True)
    fmu_path = (path.parent / fmu_rel).resolve() if fmu_rel else path.parent
    if fmu_rel is not None and system is None:
        if not fmu_path.is_file():
            c.add("", "fmu", f"no such file {fmu_path} (the path is relative to the spec file)", fmu_rel)
        else:
            try:
                from .fmu import FmuSystem
                system = (opener or FmuSystem)(str(fmu_path))
            except FalsifierError as exc:
                c.add("", "fmu", f"cannot open the FMU: {exc}", fmu_rel)
    inputs_known: tuple[str, ...] = tuple(system.input_names) if system is not None else ()
    variables: tuple[str, ...] = tuple(system.variable_names) if system is not None else ()

    # -- horizon and grid ------------------------------------------------------------------------------
    horizon = c.number("", data, "horizon", required=True, positive=True)
    grid = c.number("", data, "grid", 0.01, positive=True)
    if horizon is not None and grid is not None and not horizon / grid <= 10_000_000:
        c.add("", "grid", f"{_fmt(horizon / grid)} grid steps is too many (at most 10000000)", grid)
        horizon = None
    if horizon is not None and grid is not None:
        n = round(horizon / grid)
        if grid > horizon:
            c.add("", "grid", f"the grid step must not exceed the horizon ({_fmt(horizon)})", grid)
        elif abs(n * grid - horizon) > 1e-9 * max(1.0, horizon):
            c.add("", "horizon", f"must be a whole number of grid steps (grid = {_fmt(grid)}; "
                  f"{_fmt(n * grid)} would be)", horizon)
        elif n + 1 > 10_000_000:
            c.add("", "grid", f"{n + 1} grid points is too many", grid)

    seed = None
    if "seed" in data:
        s = data["seed"]
        if not isinstance(s, int) or isinstance(s, bool) or s < 0:
            c.add("", "seed", f"expected a non-negative integer, found {_kind(s)}", s)
        else:
            seed = s
    else:
        seed = 0

    simulation = _sim_options(c, data, "simulation", SimulationOptions())
    confirmation = _sim_options(c, data, "confirmation", TIGHT)

    # -- inputs ----------------------------------------------------------------------------------------
    inputs: list[InputSpec] = []
    inputs_table = c.table("", data, "inputs")
    if "inputs" not in data:
        c.add("", None, "missing [inputs.NAME] table(s): the inputs to search")
    for iname, idata in inputs_table.items():
        tname = f"inputs.{iname}"
        if not isinstance(idata, dict):
            c.add("inputs", iname, f"expected a table [inputs.{iname}], found {_kind(idata)}", idata)
            continue
        if system is not None and iname not in inputs_known:
            if iname in variables:
                c.add(tname, None, f"{iname!r} is not an input of the FMU (its causality is "
                      f"{_causality(system, iname)}); inputs are {', '.join(inputs_known) or 'none'}",
                      line=c.locator.line(tname))
            else:
                c.add(tname, None, f"the FMU has no input {iname!r}{_did_you_mean(iname, inputs_known)}; "
                      f"its inputs are {', '.join(inputs_known) or 'none'}", line=c.locator.line(tname))
        inputs.append(_input(c, tname, iname, idata, grid, horizon))

    # -- start values and parameters -------------------------------------------------------------------
    fixed: dict[str, float] = {}
    searched: list[InputRange] = []
    for table in ("initial", "parameters"):
        tdata = c.table("", data, table)
        allowed = (tuple(system.state_names) if table == "initial" else tuple(system.parameter_names)) \
            if system is not None else ()
        for vname, v in tdata.items():
            if system is not None and vname not in variables:
                c.add(table, vname, f"the FMU has no variable {vname!r}"
                      f"{_did_you_mean(vname, allowed or variables)}")
            elif system is not None and table == "parameters" and vname not in allowed:
                c.add(table, vname, f"{vname!r} is not a parameter of the FMU (its causality is "
                      f"{_causality(system, vname)}); set states under [initial]")
            if _is_number(v):
                if not math.isfinite(v):
                    c.add(table, vname, "expected a finite number", v)
                else:
                    fixed[vname] = float(v)
            elif isinstance(v, list):
                iv = c.interval(table, vname, v)
                if iv is not None:
                    searched.append(InputRange(vname, iv[0], iv[1]))
            else:
                c.add(table, vname, f"expected a number (fixed) or [lower, upper] (searched), "
                      f"found {_kind(v)}", v)

    # -- requirements ----------------------------------------------------------------------------------
    requirements = _requirements(c, data, variables if system is not None else None, horizon, grid)

    _check_markers(c, data)

    # -- search and budget -----------------------------------------------------------------------------
    search = c.table("", data, "search")
    c.keys("search", search, _SEARCH_KEYS)
    method = c.string("search", search, "method", "sa+gd", choices=_known_methods()) or "sa+gd"
    options = search.get("options", {})
    if not isinstance(options, dict):
        c.add("search", "options", f"expected a table, found {_kind(options)}", options)
        options = {}

    budget = c.table("", data, "budget")
    c.keys("budget", budget, _BUDGET_KEYS)
    max_sims = c.number("budget", budget, "max_simulations", None, positive=True, integer=True)
    max_secs = c.number("budget", budget, "max_seconds", None, positive=True)
    max_lins = c.number("budget", budget, "max_linearizations", None, positive=True, integer=True)
    if "max_simulations" not in budget and "max_seconds" not in budget:
        max_sims = 1000

    if c.problems:
        raise SpecError(str(path), c.problems)
    assert horizon is not None and grid is not None and fmu_rel is not None
    return Spec(path=path, name=name, description=description, fmu_path=fmu_path, horizon=float(horizon),
                grid=float(grid), inputs=tuple(inputs), fixed_start=fixed, searched_start=tuple(searched),
                requirements=tuple(requirements), simulation=simulation, confirmation=confirmation,
                method=method, method_options=dict(options), max_simulations=_int(max_sims),
                max_seconds=None if max_secs is None else float(max_secs), max_linearizations=_int(max_lins),
                seed=seed, data=data, text=text, _system=system)


# -- pytest markers (for fmu_falsifier.pytest_plugin; the Spec keeps them in spec.data["markers"]) ----------
_MARKER_NAME = re.compile(r"^[A-Za-z_][A-Za-z0-9_]*$")


def _check_markers(c: _Checker, data: dict[str, Any]) -> None:
    """``markers = ["nightly", ...]``: pytest marker names given to every requirement of the spec."""
    if "markers" not in data:
        return
    value = data["markers"]
    if not isinstance(value, list):
        c.add("", "markers", f'expected an array of marker names such as ["nightly"], found {_kind(value)}', value)
        return
    for m in value:
        if not (isinstance(m, str) and _MARKER_NAME.match(m)):
            c.add("", "markers", f"expected marker names (letters, digits, underscores; not starting with a "
                  f"digit), found {_fmt(m)}", value)


def _int(v: float | None) -> int | None:
    return None if v is None else int(v)


def _causality(system: Any, name: str) -> str:
    info = system.variables.get(name) if hasattr(system, "variables") else None
    return str(getattr(info, "causality", None) or (info.get("causality") if isinstance(info, dict) else "?"))


def _known_methods() -> tuple[str, ...]:
    try:
        from .search import registry
    except ImportError:
        return METHODS
    names = getattr(registry, "METHODS", None) or getattr(registry, "STRATEGIES", None)
    if callable(getattr(registry, "available", None)):
        names = registry.available()
    return tuple(dict.fromkeys([*METHODS, *(names or ())]))


def _sim_options(c: _Checker, data: dict[str, Any], table: str,
                 default: SimulationOptions) -> SimulationOptions:
    t = c.table("", data, table)
    c.keys(table, t, _SIM_KEYS)
    solver = c.string(table, t, "solver", default.solver, choices=SOLVERS) or default.solver
    rtol = c.number(table, t, "rtol", default.rtol, positive=True)
    atol = c.number(table, t, "atol", default.atol, positive=True)
    substeps = c.number(table, t, "substeps", default.substeps, positive=True, integer=True)
    return SimulationOptions(solver=solver, rtol=float(rtol or default.rtol),
                             atol=float(atol or default.atol),
                             substeps=int(substeps or default.substeps))


def _input(c: _Checker, table: str, name: str, d: dict[str, Any], grid: float | None,
           horizon: float | None) -> InputSpec:
    c.keys(table, d, _INPUT_KEYS)
    lo, hi, valid = 0.0, 1.0, False
    if "range" not in d:
        c.add(table, "range", "missing (required): [lower, upper]")
    else:
        iv = c.interval(table, "range", d["range"])
        if iv is not None:
            (lo, hi), valid = iv, True
    nominal = c.number(table, d, "nominal", None)
    if nominal is not None and valid and not lo <= nominal <= hi:
        c.add(table, "nominal", f"must lie in the range [{_fmt(lo)}, {_fmt(hi)}]", nominal)
        nominal = None
    kind = c.string(table, d, "parameterization", "grid", choices=PARAMETERIZATIONS) or "grid"
    cps = c.number(table, d, "control_points", None, positive=True, integer=True)
    varying = d.get("varying_times", False)
    if not isinstance(varying, bool):
        c.add(table, "varying_times", f"expected true or false, found {_kind(varying)}", varying)
        varying = False
    min_step = c.number(table, d, "min_step", None, positive=True)
    if kind == "grid":
        for k in ("control_points", "varying_times", "min_step"):
            if k in d:
                c.add(table, k, 'only for parameterization = "hold", "linear" or "pchip" (the "grid" '
                      "input has one value per grid step)", d[k])
    else:
        if "control_points" not in d:
            c.add(table, "control_points",
                  f'missing: parameterization = "{kind}" needs a number of control points')
        elif cps is not None and grid is not None and horizon is not None and cps > round(horizon / grid) + 1:
            c.add(table, "control_points",
                  f"more control points than grid points ({round(horizon / grid) + 1})",
                  cps)
        if min_step is not None and not varying:
            c.add(table, "min_step", "only with varying_times = true", min_step)
        if (min_step is not None and cps is not None and horizon is not None and kind == "hold"
                and (cps - 1) * min_step > horizon):
            c.add(table, "min_step", f"{cps} pieces at least {_fmt(min_step)} s apart do not fit in the "
                  f"horizon of {_fmt(horizon)} s", min_step)
    desc = c.string(table, d, "description", "") or ""
    return InputSpec(name, lo, hi, None if nominal is None else float(nominal), kind,
                     None if cps is None else int(cps), bool(varying),
                     None if min_step is None else float(min_step), desc)


def _requirements(c: _Checker, data: dict[str, Any], variables: tuple[str, ...] | None,
                  horizon: float | None, grid: float | None) -> list[RequirementSpec]:
    reqs: list[RequirementSpec] = []
    table = c.table("", data, "requirements")
    if "requirements" not in data:
        c.add("", None, "missing [requirements.NAME] table(s): at least one requirement")
    elif not table:
        c.add("requirements", None, "no requirement: add a [requirements.NAME] table with a formula")
    for rname, rd in table.items():
        tname = f"requirements.{rname}"
        if not isinstance(rd, dict):
            c.add("requirements", rname, f"expected a table [requirements.{rname}] with a formula, "
                  f"found {_kind(rd)}", rd)
            continue
        c.keys(tname, rd, _REQ_KEYS)
        text = c.string(tname, rd, "formula", required=True)
        desc = c.string(tname, rd, "description", "") or ""
        if text is None:
            continue
        parsed = _check_formula(c, tname, text, variables, horizon, grid)
        reqs.append(RequirementSpec(rname, text, desc, parsed))
    return reqs


def _check_formula(c: _Checker, table: str, text: str, variables: tuple[str, ...] | None,
                   horizon: float | None, grid: float | None) -> Any:
    from . import stl
    try:
        formula = stl.parse(text)
    except StlSyntaxError as exc:
        first = str(exc).splitlines()[0]
        detail = "\n      ".join(str(exc).splitlines()[1:])
        c.add(table, "formula", f"STL syntax error at {first}" + (f"\n      {detail}" if detail else ""))
        return None
    except FalsifierError as exc:
        c.add(table, "formula", f"invalid STL: {exc}")
        return None
    if variables is not None:
        for sig in _formula_signals(formula):
            if sig not in variables:
                c.add(table, "formula", f"unknown signal {sig!r}{_did_you_mean(sig, variables)}; the FMU's "
                      f"variables are {_few(variables)}")
    if horizon is not None:
        from .stl.ast import horizon as formula_horizon
        need = float(formula_horizon(formula))
        if math.isfinite(need) and need > horizon + 1e-9:
            c.add(table, "formula", f"the formula needs a horizon of {need:g} s but the spec's horizon is "
                  f"{horizon:g} s")
    return formula


def _few(names: tuple[str, ...], n: int = 12) -> str:
    return ", ".join(names[:n]) + (f", ... ({len(names)} in all)" if len(names) > n else "")


def _formula_signals(formula: Any) -> list[str]:
    """The signal names a formula reads, in order of first appearance."""
    from .stl import ast
    return list(ast.signal_names(formula))


def load_specs(paths: Iterable[str | Path]) -> list[Spec]:
    """Load several specs; raise one :class:`SpecError` per file with problems (the first)."""
    return [load_spec(p) for p in paths]

