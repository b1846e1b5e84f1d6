"""Loading a spec file: read the TOML, check every section, report every problem at once.

Each section has its own reader below (the FMU, the horizon and grid, the seed, ``[simulation]``
and ``[confirmation]``, ``[inputs.*]``, ``[initial]`` and ``[parameters]``, ``[requirements.*]``,
``[search]``, ``[budget]``); they all write their problems into one :class:`Checker`, and
:func:`load_spec` raises one :class:`~fmu_falsifier.errors.SpecError` listing them all.
"""

from __future__ import annotations

import math
import re
from collections.abc import Iterable, Sequence
from dataclasses import replace
from pathlib import Path
from typing import TYPE_CHECKING, Any

import tomllib

from ..errors import FalsifierError, SpecError, StlSyntaxError
from ..fmu.linear.jacobian_storage import STORAGES
from ..fmu.system import SOLVERS as FMU_SOLVERS
from ..fmu.variables import integer_limits_problem, structural_refusal
from ..names import did_you_mean, listing
from ..problem import TIGHT, SimulationOptions
from ..signals import InputRange
from .checker import Checker, is_number, toml_text, type_name
from .model import InputSpec, RequirementSpec, Spec

if TYPE_CHECKING:
    from ..fmu import FmuSystem

#: The search methods the CLI documents; the registry may know more (they are accepted too).
METHODS = ("ur", "sa", "gd", "ur+gd", "sa+gd", "cmaes", "cmaes+gd")
#: Input parameterizations: ``grid`` is the free-form signal on the simulation grid (held per step).
PARAMETERIZATIONS = ("grid", "hold", "linear", "pchip")
SOLVERS = FMU_SOLVERS  # the runtime's list: a solver that loads is one that runs

TOP_KEYS = ("name", "description", "fmu", "horizon", "grid", "seed", "simulation", "confirmation",
            "inputs", "initial", "parameters", "requirements", "search", "budget", "markers")
SIM_KEYS = ("solver", "rtol", "atol", "substeps", "gradient_memory_mb", "gradient_storage", "interface")
#: ``[simulation] interface``: the spec's word -> FmuSystem's (default: model exchange where offered)
INTERFACES = {"model-exchange": "me", "co-simulation": "cs"}
CONFIRM_KEYS = ("solver", "rtol", "atol", "substeps", "step", "interface")
INPUT_KEYS = ("range", "nominal", "parameterization", "control_points", "varying_times", "min_step",
              "class", "description")
#: ``[inputs.NAME] class``: ``declared`` (the default: the parameterization is the input class, every
#: counterexample a member of it) or ``free`` (any signal on the grid within the range; the
#: parameterization only shapes the samplers: the paper's whole-signal descent)
INPUT_CLASSES = ("declared", "free")
REQ_KEYS = ("formula", "description")
SEARCH_KEYS = ("method", "options", "robust", "confirm_below", "margin", "warm_start")
BUDGET_KEYS = ("max_simulations", "max_seconds", "max_linearizations")
#: Most grid points a spec may ask for.
MAX_GRID_POINTS = 10_000_000


def load_spec(path: str | Path, *, system: FmuSystem | None = None, opener: Any = None) -> Spec:
    """Read and validate a spec file; raise :class:`SpecError` listing every problem found.

    ``system`` lets a caller pass an already opened FMU (then ``fmu`` is still resolved, but not
    reopened); ``opener(path)`` opens the FMU instead of ``FmuSystem`` (e.g.
    ``functools.partial(IsolatedSystem, timeout=60)`` to run it in a supervised worker process).
    """
    path = Path(path)
    try:
        raw = path.read_bytes()
    except FileNotFoundError:
        raise SpecError(str(path), ["no such spec file"]) from None
    except OSError as exc:
        raise SpecError(str(path), [f"cannot read the spec file: {exc}"]) from None
    if raw.startswith(b"PK\x03\x04") or path.suffix.lower() == ".fmu":
        raise SpecError(str(path), [
            f"this is an FMU (a zip archive), not a spec: a spec is a .toml file that names it, e.g. "
            f"fmu = \"{path.name}\" with horizon, [inputs.NAME] and [requirements.NAME] tables "
            f"(docs/spec-reference.md); `fmu-falsify info {path}` lists its inputs and outputs"])
    try:
        text = raw.decode("utf-8")
    except UnicodeDecodeError as exc:
        raise SpecError(str(path), [f"cannot read the spec file: not UTF-8 text ({exc.reason} at byte "
                                    f"{exc.start}); a spec is a TOML text file"]) from None
    return load_spec_text(text, path, system=system, opener=opener)


def load_spec_text(text: str, path: str | Path, *, fmu_path: str | Path | None = None,
                   warm_start: Sequence[str | Path] | None = None, system: FmuSystem | None = None,
                   opener: Any = None) -> Spec:
    """A spec from its TOML ``text``, as if read from ``path`` (which need not exist here).

    ``fmu_path`` replaces the spec's ``fmu`` and ``warm_start`` its ``[search] warm_start`` files (in order):
    a campaign worker rebuilds a spec shipped from the client this way, with its cached copies of them."""
    path = Path(path)
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise SpecError(str(path), [f"not valid TOML: {exc}"]) from None
    return _validate(path, text, data, system, opener, fmu_path, warm_start)


def _validate(path: Path, text: str, data: dict[str, Any], system: Any, opener: Any = None,
              fmu_override: str | Path | None = None, warm_override: Sequence[str | Path] | None = None) -> Spec:
    """Every section checked into one :class:`Checker`; the :class:`Spec`, or a SpecError listing all."""
    c = Checker(text)
    c.keys("", data, TOP_KEYS)
    name = c.string("", data, "name", path.stem) or path.stem
    description = c.string("", data, "description", "") or ""
    interface = _interface(c, data)
    fmu_rel, fmu_path, system = _fmu(c, path, data, system, opener, fmu_override, interface)
    horizon, grid = _horizon_and_grid(c, data)
    seed = _seed(c, data)
    simulation = _sim_options(c, data, "simulation", SimulationOptions())
    confirmations = _confirmations(c, data, grid, system)
    robust = _flag(c, data, "robust")
    margin = _flag(c, data, "margin", True)
    confirm_below = _confirm_below(c, data)
    warm = _warm_start(c, data, path, warm_override)
    inputs = _inputs(c, data, system, grid, horizon)
    fixed, searched = _start_values(c, data, system)
    if system is not None and not inputs and not searched:
        c.add("", None, "nothing to search: add [inputs.NAME] table(s), or [lower, upper] ranges under "
              "[initial] or [parameters]")
    variables = tuple(system.variable_names) if system is not None else None
    requirements = _requirements(c, data, variables, horizon, grid, _formula_groups(system))
    markers = _markers(c, data)
    method, options = _search(c, data)
    max_sims, max_secs, max_lins = _budget(c, data)
    if c.problems:
        raise SpecError(str(path), c.problems)
    assert horizon is not None and grid is not None and fmu_rel is not None
    return Spec(path=path, name=name, description=description, fmu_path=fmu_path, horizon=float(horizon),
                grid=float(grid), inputs=tuple(inputs), fixed_start=fixed, searched_start=tuple(searched),
                requirements=tuple(requirements), simulation=simulation,
                confirmation=confirmations[0] if confirmations else TIGHT, confirmations=confirmations,
                robust=robust, confirm_below=confirm_below, margin=margin, warm_start=warm,
                method=method, method_options=dict(options), max_simulations=_int(max_sims),
                max_seconds=None if max_secs is None else float(max_secs), max_linearizations=_int(max_lins),
                seed=seed, markers=markers, data=data, text=text, interface=interface, _system=system)


MARKER_NAME = re.compile(r"^[A-Za-z_][A-Za-z0-9_]*$")


def _markers(c: Checker, data: dict[str, Any]) -> tuple[str, ...]:
    """``markers = ["nightly", ...]``: pytest marker names for every requirement of the spec
    (read by :mod:`fmu_falsifier.pytest_plugin`)."""
    value = data.get("markers", [])
    if not isinstance(value, list):
        c.add("", "markers", f'expected an array of marker names such as ["nightly"], found {type_name(value)}',
              value)
        return ()
    bad = [m for m in value if not (isinstance(m, str) and MARKER_NAME.match(m))]
    for m in bad:
        c.add("", "markers", "expected marker names (letters, digits, underscores; not starting with a digit), "
              f"found {toml_text(m)}", value)
    return () if bad else tuple(value)


def _interface(c: Checker, data: dict[str, Any]) -> str:
    """``[simulation] interface``: ``"auto"`` (model exchange where the FMU offers it), ``"me"`` or ``"cs"``."""
    table = data.get("simulation")
    if not isinstance(table, dict) or "interface" not in table:
        return "auto"
    word = c.string("simulation", table, "interface", None, choices=tuple(INTERFACES))
    return INTERFACES.get(word or "", "auto")


def _fmu(c: Checker, path: Path, data: dict[str, Any], system: Any, opener: Any,
         override: str | Path | None = None, interface: str = "auto") -> tuple[str | None, Path, Any]:
    """``fmu``: the path (relative to the spec file, or ``override``) and the opened FMU (``None`` if it
    cannot open), through ``interface``."""
    fmu_rel = c.string("", data, "fmu", required=True)
    fmu_path = (path.parent / fmu_rel).resolve() if fmu_rel else path.parent
    if fmu_rel and override is not None:
        fmu_path = Path(override).resolve()
    if fmu_rel is not None and system is None:
        if not fmu_path.is_file():
            relative = "" if Path(fmu_rel).is_absolute() else " (the path is relative to the spec file)"
            c.add("", "fmu", f"no such file {fmu_path}{relative}", fmu_rel)
        else:
            try:
                from ..fmu import FmuSystem
                system = (opener or FmuSystem)(str(fmu_path), interface=interface)
            except FalsifierError as exc:
                if "interface" in str(exc) and interface != "auto":   # the FMU lacks the interface asked for
                    c.add("simulation", "interface", f"cannot open {fmu_rel} through it: {exc}",
                          data["simulation"]["interface"])
                else:
                    c.add("", "fmu", f"cannot open the FMU: {exc}", fmu_rel)
    return fmu_rel, fmu_path, system


def _horizon_and_grid(c: Checker, data: dict[str, Any]) -> tuple[float | None, float | None]:
    """``horizon`` and ``grid``: positive, a whole number of grid steps, not too many."""
    horizon = c.number("", data, "horizon", required=True, positive=True)
    grid = c.number("", data, "grid", 0.01, positive=True)
    if horizon is not None and grid is not None and not horizon / grid <= MAX_GRID_POINTS:
        c.add("", "grid", f"{toml_text(horizon / grid)} grid steps is too many (at most {MAX_GRID_POINTS})",
              grid)
        horizon = None
    if horizon is not None and grid is not None:
        n = round(horizon / grid)
        if grid > horizon:
            c.add("", "grid", f"the grid step must not exceed the horizon ({toml_text(horizon)})", grid)
        elif abs(n * grid - horizon) > 1e-9 * max(1.0, horizon):
            c.add("", "horizon", f"must be a whole number of grid steps (grid = {toml_text(grid)}; "
                  f"{toml_text(n * grid)} would be)", horizon)
        elif n + 1 > MAX_GRID_POINTS:
            c.add("", "grid", f"{n + 1} grid points is too many", grid)
    return horizon, grid


def _seed(c: Checker, data: dict[str, Any]) -> int | None:
    """``seed``: a non-negative integer (0 when absent)."""
    if "seed" not in data:
        return 0
    s = data["seed"]
    if not isinstance(s, int) or isinstance(s, bool) or s < 0:
        c.add("", "seed", f"expected a non-negative integer, found {type_name(s)}", s)
        return None
    return s


def _inputs(c: Checker, data: dict[str, Any], system: Any, grid: float | None,
            horizon: float | None) -> list[InputSpec]:
    """``[inputs.NAME]`` tables: each an input of the FMU, with its range and parameterization."""
    inputs: list[InputSpec] = []
    inputs_known: tuple[str, ...] = tuple(system.input_names) if system is not None else ()
    variables: tuple[str, ...] = tuple(system.variable_names) if system is not None else ()
    inputs_table = c.table("", data, "inputs")
    for iname, idata in inputs_table.items():
        tname = f"inputs.{iname}"
        if not isinstance(idata, dict):
            c.add("inputs", iname, f"expected a table [inputs.{iname}], found {type_name(idata)}", idata)
            continue
        if system is not None and iname not in inputs_known:
            if iname in variables:
                c.add(tname, None, f"{iname!r} is not an input of the FMU (its causality is "
                      f"{_causality(system, iname)}); inputs are {', '.join(inputs_known) or 'none'}",
                      line=c.locator.line(tname))
            else:
                c.add(tname, None, f"the FMU has no input {iname!r}{did_you_mean(iname, inputs_known)}; "
                      f"its inputs are {', '.join(inputs_known) or 'none'}", line=c.locator.line(tname))
        spec = _input(c, tname, iname, idata, grid, horizon)
        kind = _type(system, iname)
        if kind in INTEGER_TYPES:
            spec = replace(spec, integer=True)
            _check_integer_range(c, tname, "range", kind, *_exact(idata.get("range"), spec.lower, spec.upper),
                                 _fmi_type(system, iname))
        inputs.append(spec)
    return inputs


#: FMI 2.0 types searched over integers (the box projection rounds them)
INTEGER_TYPES = ("Integer", "Boolean", "Enumeration")


def _type(system: Any, name: str) -> str:
    """The FMI type of ``name`` (``Real`` when the system does not say)."""
    info = system.variables.get(name) if system is not None and hasattr(system, "variables") else None
    return str(getattr(info, "type", None) or (info.get("type") if isinstance(info, dict) else None) or "Real")


def _exact(bounds: Any, lo: float, hi: float) -> tuple[float, float]:
    """TOML's integers of ``bounds`` (exact beyond 2^53, unlike their floats ``lo``, ``hi``)."""
    if isinstance(bounds, list) and len(bounds) == 2 and all(type(b) is int for b in bounds):
        return bounds[0], bounds[1]
    return lo, hi


def _fmi_type(system: Any, name: str) -> str:
    """The declared FMI type of ``name`` (``Int8``, ``UInt64``, ...; empty when the system does not say)."""
    info = system.variables.get(name) if system is not None and hasattr(system, "variables") else None
    return str(getattr(info, "fmi_type", "") or "")


def _check_integer_range(c: Checker, table: str, key: str, kind: str, lo: float, hi: float,
                         fmi_type: str = "") -> None:
    why = integer_limits_problem(fmi_type, lo, hi) if kind == "Integer" else None
    if why:
        c.add(table, key, why)
    elif math.ceil(lo) > math.floor(hi):
        c.add(table, key, f"the {kind} variable takes integer values; [{toml_text(lo)}, {toml_text(hi)}] "
              "holds none")
    elif kind == "Boolean" and not (0 <= lo and hi <= 1):
        c.add(table, key, f"a Boolean takes 0 (false) or 1 (true); expected a range inside [0, 1], "
              f"found [{toml_text(lo)}, {toml_text(hi)}]")


def _start_values(c: Checker, data: dict[str, Any], system: Any) -> tuple[dict[str, float], list[InputRange]]:
    """``[initial]`` and ``[parameters]``: a number is fixed, ``[lower, upper]`` is searched."""
    fixed: dict[str, float] = {}
    searched: list[InputRange] = []
    variables: tuple[str, ...] = tuple(system.variable_names) if system is not None else ()
    for table in ("initial", "parameters"):
        tdata = c.table("", data, table)
        allowed = (tuple(system.state_names) if table == "initial" else tuple(system.parameter_names)) \
            if system is not None else ()
        for vname, v in tdata.items():
            if system is not None and vname not in variables:
                c.add(table, vname, f"the FMU has no variable {vname!r}"
                      f"{did_you_mean(vname, allowed or variables)}")
            elif system is not None and _causality(system, vname) == "structuralParameter":
                c.add(table, vname, structural_refusal(system.variables[vname]))
            elif system is not None and table == "parameters" and vname not in allowed:
                c.add(table, vname, f"{vname!r} is not a parameter of the FMU (its causality is "
                      f"{_causality(system, vname)}); set states under [initial]")
            kind = _type(system, vname)
            if isinstance(v, bool) and kind == "Boolean":
                fixed[vname] = float(v)
            elif kind == "String":
                c.add(table, vname, "String parameters cannot be set by a spec (set them with "
                      "`fmu-falsify simulate --start NAME=TEXT`)", v)
            elif is_number(v):
                if not math.isfinite(v):
                    c.add(table, vname, "expected a finite number", v)
                elif kind in INTEGER_TYPES and v != round(v):
                    c.add(table, vname, f"{vname!r} is an {kind}: expected a whole number", v)
                elif kind == "Integer" and (why := integer_limits_problem(_fmi_type(system, vname), v, v)):
                    c.add(table, vname, why, v)
                else:
                    fixed[vname] = float(v)
            elif isinstance(v, list):
                iv = c.interval(table, vname, v)
                if iv is not None:
                    integer = kind in INTEGER_TYPES
                    if integer:
                        _check_integer_range(c, table, vname, kind, *_exact(v, *iv), _fmi_type(system, vname))
                    if not integer or math.ceil(iv[0]) <= math.floor(iv[1]):
                        searched.append(InputRange(vname, iv[0], iv[1], integer=integer))
            else:
                c.add(table, vname, f"expected a number (fixed) or [lower, upper] (searched), "
                      f"found {type_name(v)}", v)
    return fixed, searched


def _search(c: Checker, data: dict[str, Any]) -> tuple[str, dict[str, Any]]:
    """``[search]``: the method (default ``sa+gd``) and its options."""
    search = c.table("", data, "search")
    c.keys("search", search, SEARCH_KEYS)
    method = c.string("search", search, "method", "sa+gd", choices=known_methods()) or "sa+gd"
    options = search.get("options", {})
    if not isinstance(options, dict):
        c.add("search", "options", f"expected a table, found {type_name(options)}", options)
        options = {}
    return method, options


def _budget(c: Checker, data: dict[str, Any]) -> tuple[float | None, float | None, float | None]:
    """``[budget]``: simulations, seconds, linearizations (1000 simulations when neither of the first two)."""
    budget = c.table("", data, "budget")
    c.keys("budget", budget, BUDGET_KEYS)
    max_sims = c.number("budget", budget, "max_simulations", None, positive=True, integer=True)
    max_secs = c.number("budget", budget, "max_seconds", None, positive=True)
    max_lins = c.number("budget", budget, "max_linearizations", None, positive=True, integer=True)
    if "max_simulations" not in budget and "max_seconds" not in budget:
        max_sims = 1000
    return max_sims, max_secs, max_lins


def _int(v: float | None) -> int | None:
    return None if v is None else int(v)


def _causality(system: Any, name: str) -> str:
    info = system.variables.get(name) if hasattr(system, "variables") else None
    return str(getattr(info, "causality", None) or (info.get("causality") if isinstance(info, dict) else "?"))


def known_methods() -> tuple[str, ...]:
    """The search methods a spec may name: the documented ones and whatever the registry knows."""
    try:
        from ..search import registry
    except ImportError:
        return METHODS
    names = getattr(registry, "METHODS", None) or getattr(registry, "STRATEGIES", None)
    if callable(getattr(registry, "available", None)):
        names = registry.available()
    return tuple(dict.fromkeys([*METHODS, *(names or ())]))


def _sim_options(c: Checker, data: dict[str, Any], table: str,
                 default: SimulationOptions, keys: tuple[str, ...] = SIM_KEYS) -> SimulationOptions:
    t = c.table("", data, table)
    c.keys(table, t, keys)
    solver = c.string(table, t, "solver", default.solver, choices=SOLVERS) or default.solver
    rtol = c.number(table, t, "rtol", default.rtol, positive=True)
    atol = c.number(table, t, "atol", default.atol, positive=True)
    substeps = c.number(table, t, "substeps", default.substeps, positive=True, integer=True)
    memory = c.number(table, t, "gradient_memory_mb", default.gradient_memory_mb, positive=True)
    storage = c.string(table, t, "gradient_storage", default.gradient_storage, choices=STORAGES) \
        if "gradient_storage" in keys else default.gradient_storage
    if storage == "adjoint" and solver != "rk4":
        c.add(table, "gradient_storage", f'"adjoint" keeps the RK4 stage points of the discrete gradient; '
              f'expected solver = "rk4" (found {solver!r}), or another gradient_storage')
    return SimulationOptions(solver=solver, rtol=float(rtol or default.rtol),
                             atol=float(atol or default.atol),
                             substeps=int(substeps or default.substeps),
                             gradient_memory_mb=None if memory is None else float(memory),
                             gradient_storage=storage or default.gradient_storage)


# -- [confirmation] -----------------------------------------------------------------------------------
def _confirmations(c: Checker, data: dict[str, Any], grid: float | None,
                   system: Any = None) -> tuple[SimulationOptions, ...] | None:
    """``[confirmation]`` (one setting) or ``[[confirmation]]`` (an ensemble, the first is primary);
    ``None`` when absent (the FMU's default, see ``Problem.confirmation_settings``). A setting's
    ``interface`` (``"model-exchange"``, ``"co-simulation"``) simulates it through that interface of the
    FMU, which must offer it."""
    if "confirmation" not in data:
        return None
    value = data["confirmation"]
    tables = [value] if isinstance(value, dict) else value if isinstance(value, list) else None
    if not tables or not all(isinstance(t, dict) for t in tables):
        c.add("", "confirmation", "expected a table ([confirmation]) or an array of tables ([[confirmation]]) "
              f"of solver settings, found {type_name(value)}", value)
        return None
    settings = []
    for i, t in enumerate(tables):
        name = "confirmation" if isinstance(value, dict) else f"confirmation[{i}]"
        opts = _sim_options(c, {name: t}, name, TIGHT, CONFIRM_KEYS)
        step = c.number(name, t, "step", None, positive=True)
        if step is not None and grid is not None and step > grid * (1 + 1e-9):
            c.add(name, "step", f"must not exceed the grid ({toml_text(grid)} s): inputs are held per grid step",
                  step)
            step = None
        iface = None
        if "interface" in t:
            word = c.string(name, t, "interface", None, choices=tuple(INTERFACES))
            iface = INTERFACES.get(word or "")
            caps = getattr(system, "capabilities", None)
            offered = None if caps is None else caps.model_exchange if iface == "me" else caps.co_simulation
            if iface is not None and offered is False:
                c.add(name, "interface", f"the FMU offers no {word} interface", word)
                iface = None
        settings.append(replace(opts, step=None if step is None else float(step), interface=iface))
    return tuple(settings)


def _flag(c: Checker, data: dict[str, Any], key: str, default: bool = False) -> bool:
    """A ``[search]`` switch: ``robust = true`` scores every candidate by its worst robustness over the
    ensemble; ``margin = false`` skips the worst-case margin before the search."""
    search = data.get("search")
    v = search.get(key, default) if isinstance(search, dict) else default
    if not isinstance(v, bool):
        c.add("search", key, f"expected true or false, found {type_name(v)}", v)
        return default
    return v


def _confirm_below(c: Checker, data: dict[str, Any]) -> float:
    """``[search] confirm_below = M``: near misses (robustness below M) are confirmed too."""
    search = data.get("search")
    v = search.get("confirm_below", 0.0) if isinstance(search, dict) else 0.0
    if isinstance(v, bool) or not isinstance(v, int | float) or not math.isfinite(v) or v < 0:
        c.add("search", "confirm_below", "expected a robustness margin, a finite number >= 0, found "
              f"{toml_text(v) if isinstance(v, int | float | str) else type_name(v)}", v)
        return 0.0
    return float(v)


def _warm_start(c: Checker, data: dict[str, Any], path: Path,
                override: Sequence[str | Path] | None = None) -> tuple[Path, ...]:
    """``[search] warm_start = "X.csv"`` (or a list): counterexample CSVs the run simulates first and
    starts from (relative to the spec file; ``override``: these files instead, one per entry)."""
    search = data.get("search")
    v = search.get("warm_start", []) if isinstance(search, dict) else []
    items = [v] if isinstance(v, str) else v
    if not isinstance(items, list) or not all(isinstance(x, str) for x in items):
        c.add("search", "warm_start", f"expected a CSV path or a list of them, found {type_name(v)}", v)
        return ()
    files = override if override is not None else [path.parent / x for x in items]   # zip below: one each
    found = tuple(Path(f).resolve() for f in files)
    for x, f in zip(items, found, strict=True):
        if not f.is_file():
            c.add("search", "warm_start", f"no such file {f} (paths are relative to the spec file)", x)
    return found


def _input(c: Checker, table: str, name: str, d: dict[str, Any], grid: float | None,
           horizon: float | None) -> InputSpec:
    c.keys(table, d, INPUT_KEYS)
    lo, hi, valid = 0.0, 1.0, False
    if "range" not in d:
        c.add(table, "range", "missing (required): [lower, upper]")
    else:
        iv = c.interval(table, "range", d["range"])
        if iv is not None:
            (lo, hi), valid = iv, True
    nominal = c.number(table, d, "nominal", None)
    if nominal is not None and valid and not lo <= nominal <= hi:
        c.add(table, "nominal", f"must lie in the range [{toml_text(lo)}, {toml_text(hi)}]", nominal)
        nominal = None
    kind = c.string(table, d, "parameterization", "grid", choices=PARAMETERIZATIONS) or "grid"
    cps = c.number(table, d, "control_points", None, positive=True, integer=True)
    varying = d.get("varying_times", False)
    if not isinstance(varying, bool):
        c.add(table, "varying_times", f"expected true or false, found {type_name(varying)}", varying)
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
            c.add(table, "min_step", f"{cps} pieces at least {toml_text(min_step)} s apart do not fit in the "
                  f"horizon of {toml_text(horizon)} s", min_step)
    desc = c.string(table, d, "description", "") or ""
    declared = c.string(table, d, "class", "declared", choices=INPUT_CLASSES) or "declared"
    return InputSpec(name, lo, hi, None if nominal is None else float(nominal), kind,
                     None if cps is None else int(cps), bool(varying),
                     None if min_step is None else float(min_step), desc, free=declared == "free")


def _requirements(c: Checker, data: dict[str, Any], variables: tuple[str, ...] | None,
                  horizon: float | None, grid: float | None,
                  groups: list[tuple[str, tuple[str, ...]]] | None = None) -> list[RequirementSpec]:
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
                  f"found {type_name(rd)}", rd)
            continue
        c.keys(tname, rd, REQ_KEYS)
        text = c.string(tname, rd, "formula", required=True)
        desc = c.string(tname, rd, "description", "") or ""
        if text is None:
            continue
        parsed = _check_formula(c, tname, text, variables, horizon, grid, groups or [])
        reqs.append(RequirementSpec(rname, text, desc, parsed))
    return reqs


def _check_formula(c: Checker, table: str, text: str, variables: tuple[str, ...] | None,
                   horizon: float | None, grid: float | None, groups: list[tuple[str, tuple[str, ...]]]) -> Any:
    from .. import stl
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
                usable = [n for _, names in groups for n in names]
                c.add(table, "formula", f"unknown signal {sig!r}{did_you_mean(sig, usable or variables)}; "
                      f"a formula can use {listing(groups)}")
    if horizon is not None:
        from ..stl.ast import horizon as formula_horizon
        need = float(formula_horizon(formula))
        if math.isfinite(need) and need > horizon + 1e-9:
            c.add(table, "formula", f"the formula needs a horizon of {need:g} s but the spec's horizon is "
                  f"{horizon:g} s")
    return formula


def _formula_groups(system: Any) -> list[tuple[str, tuple[str, ...]]]:
    """What a formula can read, most useful first: the signals a trace records (outputs, inputs,
    states, recorded discrete locals), never derivatives, parameters or other locals."""
    if system is None:
        return []
    local = tuple(getattr(getattr(system, "structure", None), "recorded_locals", ()))
    outputs = tuple(n for n in system.output_names if n not in local)
    return [("output", outputs), ("input", tuple(system.input_names)), ("state", tuple(system.state_names)),
            ("recorded local", local)]


def _formula_signals(formula: Any) -> list[str]:
    """The signal names a formula reads, in order of first appearance."""
    from ..stl import ast
    return list(ast.signal_names(formula))


def load_specs(paths: Iterable[str | Path]) -> list[Spec]:
    """Load several specs; raise one :class:`SpecError` per file with problems (the first)."""
    return [load_spec(p) for p in paths]

