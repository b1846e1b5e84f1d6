"""The ``fmu-falsify`` command line.

Every bad input ends with exit status 2 and a short message on standard error (no traceback
unless ``--debug``). ``check`` is the CI gate: exit 0 when every requirement held within its
budget, 1 when one was falsified, 2 on error. Progress is shown with rich when standard output
and standard error are terminals; otherwise output is quiet and machine-readable.
See ``docs/getting-started.md`` and ``docs/ci-integration.md``.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import sys
import time
import warnings
from collections.abc import Callable, Sequence
from contextlib import AbstractContextManager, nullcontext
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from .errors import FalsifierError, SignalError, SpecError

if TYPE_CHECKING:
    from .fmu import FmuSystem
    from .problem import Evaluation
    from .spec import Spec

PROG = "fmu-falsify"
EXIT_OK, EXIT_FALSIFIED, EXIT_ERROR = 0, 1, 2


class UsageError(FalsifierError, ValueError):
    """A bad command line (the CLI prints it as one line, exit 2)."""


class _Parser(argparse.ArgumentParser):
    """argparse, but a usage error is one line on stderr and exit status 2."""

    def error(self, message: str) -> None:  # type: ignore[override]
        self.exit(EXIT_ERROR, f"{PROG}: error: {message} (see {self.prog} --help)\n")


# ---------------------------------------------------------------------------------------------------------
# Small helpers
# ---------------------------------------------------------------------------------------------------------

class _Out:
    """Where the command's own output goes: the real standard output.

    While a command runs, file descriptor 1 points at standard error, so whatever an FMU or a
    library prints (C ``printf``, FMI log messages, Python ``print``) cannot corrupt the JSON or the
    tab-separated lines on standard output.
    """

    stream: Any = None

    @classmethod
    def get(cls) -> Any:
        return cls.stream if cls.stream is not None else sys.stdout


def _stdout() -> Any:
    return _Out.get()


class _GuardStdout:
    """Point fd 1 at stderr for the duration of a command; our output keeps the real stdout."""

    def __enter__(self) -> _GuardStdout:
        self.saved: int | None = None
        try:
            _stdout().flush()
            self.saved = os.dup(1)
            os.dup2(2, 1)
            _Out.stream = os.fdopen(os.dup(self.saved), "w", encoding="utf-8", buffering=1)
        except (OSError, ValueError, AttributeError):
            self.saved, _Out.stream = None, None
        return self

    def __exit__(self, *exc: Any) -> None:
        if self.saved is None:
            return
        try:
            _stdout().flush()
            if _Out.stream is not None:
                _Out.stream.flush()
                _Out.stream.close()
        finally:
            _Out.stream = None
            os.dup2(self.saved, 1)
            os.close(self.saved)


def _interactive() -> bool:
    return _stdout().isatty() and sys.stderr.isatty()


def _print_json(data: Any) -> None:
    _stdout().write(json.dumps(_jsonable(data), indent=2) + "\n")


def _jsonable(v: Any) -> Any:
    if isinstance(v, dict):
        return {str(k): _jsonable(x) for k, x in v.items()}
    if isinstance(v, (list, tuple)):
        return [_jsonable(x) for x in v]
    if isinstance(v, np.ndarray):
        return _jsonable(v.tolist())
    if isinstance(v, (np.floating, float)):
        f = float(v)
        return f if math.isfinite(f) else ("inf" if f > 0 else "-inf" if f < 0 else None)
    if isinstance(v, np.integer):
        return int(v)
    if isinstance(v, Path):
        return str(v)
    return v


def _assignments(option: str, items: Sequence[str] | None) -> list[tuple[str, str]]:
    out = []
    for item in items or ():
        name, sep, value = item.partition("=")
        if not sep or not name.strip() or not value.strip():
            raise UsageError(f"{option} {item!r}: expected NAME=VALUE")
        out.append((name.strip(), value.strip()))
    return out


def _number(option: str, name: str, value: str) -> float:
    try:
        v = float(value)
    except ValueError:
        raise UsageError(f"{option} {name}={value}: expected a number") from None
    if not math.isfinite(v):
        raise UsageError(f"{option} {name}={value}: expected a finite number")
    return v


def _check_names(option: str, names: Sequence[str], known: Sequence[str], what: str) -> None:
    from .spec import _did_you_mean
    for n in names:
        if n not in known:
            raise UsageError(f"{option} {n}=...: the FMU has no {what} {n!r}{_did_you_mean(n, known)}; "
                             f"its {what}s are {', '.join(known) or 'none'}")


def _open_fmu(path: str) -> FmuSystem:
    from .fmu import FmuSystem
    if not Path(path).is_file():
        raise UsageError(f"{path}: no such FMU file")
    return FmuSystem(path)


def _grid(stop: float, dt: float, extra: Sequence[float] = ()) -> np.ndarray:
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


def _input_values(system: FmuSystem, items: Sequence[str] | None, times: np.ndarray) -> dict[str, Any]:
    """``--input NAME=VALUE`` or ``--input NAME=FILE.csv`` (a ``time`` column and a ``NAME`` column)."""
    from .report import sample_table
    out: dict[str, Any] = {}
    pairs = _assignments("--input", items)
    _check_names("--input", [n for n, _ in pairs], system.input_names, "input")
    for name, value in pairs:
        try:
            out[name] = _number("--input", name, value)
            continue
        except UsageError:
            if not (value.lower().endswith(".csv") or Path(value).is_file()):
                raise UsageError(f"--input {name}={value}: expected a number or a CSV file") from None
        t, cols, table = _read_csv_table(Path(value))
        col = name if name in cols else (cols[0] if len(cols) == 1 else None)
        if col is None:
            raise SignalError(f"{value}: row 1: no column {name!r} (columns: {', '.join(['time', *cols])})")
        if t[0] > times[0] + 1e-9 or t[-1] < times[-1] - 1e-9:
            raise SignalError(f"{value}: the signal covers [{t[0]:g}, {t[-1]:g}] s but the simulation needs "
                              f"[{times[0]:g}, {times[-1]:g}] s")
        out[name] = sample_table(t, table, times, [cols.index(col)])[0]
    return out


def _read_csv_table(path: Path) -> tuple[np.ndarray, list[str], np.ndarray]:
    """A numeric CSV with a header whose first column is ``time``."""
    import csv
    try:
        with path.open(newline="", encoding="utf-8") as fh:
            rows = [r for r in csv.reader(fh) if r]
    except OSError as exc:
        raise SignalError(f"{path}: cannot read: {exc.strerror or exc}") from None
    if len(rows) < 2 or rows[0][0].strip() != "time":
        raise SignalError(f"{path}: row 1: expected a header whose first column is 'time' and data rows")
    header = [h.strip() for h in rows[0]]
    data = np.empty((len(rows) - 1, len(header)))
    for i, r in enumerate(rows[1:], start=2):
        if len(r) != len(header):
            raise SignalError(f"{path}: row {i}: {len(r)} cell(s), expected {len(header)}")
        for j, cell in enumerate(r):
            try:
                data[i - 2, j] = float(cell)
            except ValueError:
                raise SignalError(f"{path}: row {i}, column {j + 1} ({header[j]!r}): expected a number, "
                                  f"found {cell!r}") from None
    t = data[:, 0]
    bad = np.flatnonzero(np.diff(t) < 0)
    if bad.size:
        raise SignalError(f"{path}: row {bad[0] + 3}, column 1 ('time'): times must not decrease")
    return t, header[1:], data[:, 1:].T


def _start_values(system: FmuSystem, items: Sequence[str] | None) -> dict[str, float]:
    pairs = _assignments("--start", items)
    _check_names("--start", [n for n, _ in pairs], system.variable_names, "variable")
    return {n: _number("--start", n, v) for n, v in pairs}


ProgressCallback = Callable[['Evaluation'], None]


def _progress(total: int | None, label: str) -> tuple[AbstractContextManager[Any], ProgressCallback | None]:
    """A rich progress bar on a terminal (and its callback); nothing otherwise."""
    if not _interactive():
        return nullcontext(), None
    from rich.console import Console
    from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn

    progress = Progress(TextColumn("[bold]{task.description}"), BarColumn(), MofNCompleteColumn(),
                        TextColumn("best robustness {task.fields[best]}"), TimeElapsedColumn(),
                        console=Console(stderr=True), transient=True)
    task = progress.add_task(label, total=total, best="-")
    best = [math.inf]

    def callback(ev: Evaluation) -> None:
        if not ev.failed and ev.value < best[0]:
            best[0] = ev.value
        progress.update(task, advance=1, best=f"{best[0]:.4g}" if math.isfinite(best[0]) else "-")

    return progress, callback


# ---------------------------------------------------------------------------------------------------------
# Commands
# ---------------------------------------------------------------------------------------------------------

def cmd_info(args: argparse.Namespace) -> int:
    """Describe an FMU: name, SHA-256, capabilities, inputs, outputs, states, parameters."""
    system = _open_fmu(args.fmu)
    variables = {n: _var_dict(v) for n, v in system.variables.items()}
    doc = {"name": system.name, "path": str(args.fmu), "sha256": system.sha256,
           "capabilities": _as_dict(system.capabilities), "inputs": list(system.input_names),
           "outputs": list(system.output_names), "states": list(system.state_names),
           "parameters": list(system.parameter_names), "variables": variables}
    if args.json:
        _print_json(doc)
        return EXIT_OK
    from rich.console import Console
    from rich.table import Table
    tty = _stdout().isatty()
    console = Console(file=_stdout(), no_color=not tty, width=None if tty else 160)
    console.print(f"[bold]{system.name}[/bold]  {args.fmu}")
    console.print(f"sha256 {system.sha256}")
    caps = _as_dict(system.capabilities)
    console.print("capabilities: " + ", ".join(f"{k}={'yes' if v else 'no'}" for k, v in caps.items()))
    for title, names in (("inputs", system.input_names), ("outputs", system.output_names),
                         ("states", system.state_names), ("parameters", system.parameter_names)):
        if not names:
            console.print(f"{title}: none")
            continue
        table = Table(title=title, title_justify="left", box=None, pad_edge=False)
        for col in ("name", "start", "min", "max", "unit", "description"):
            table.add_column(col)
        for n in names:
            v = variables.get(n, {})
            table.add_row(n, *(_cell(v.get(k)) for k in ("start", "min", "max", "unit", "description")))
        console.print(table)
    return EXIT_OK


def _as_dict(obj: Any) -> dict[str, Any]:
    if hasattr(obj, "as_dict"):
        return obj.as_dict()
    if isinstance(obj, dict):
        return obj
    return dict(vars(obj))


def _var_dict(v: Any) -> dict[str, Any]:
    d = _as_dict(v)
    return {k: d.get(k) for k in ("causality", "variability", "start", "min", "max", "nominal", "unit",
                                  "description", "type") if k in d}


def _cell(v: Any) -> str:
    return "" if v is None else (f"{v:g}" if isinstance(v, float) else str(v))


def cmd_simulate(args: argparse.Namespace) -> int:
    """Simulate with constant or tabulated inputs; CSV of time and every output."""
    system = _open_fmu(args.fmu)
    times = _grid(args.stop, args.grid)
    inputs = _input_values(system, args.input, times)
    start = _start_values(system, args.start)
    trace = system.simulate(inputs, times, start=start, solver=args.solver, rtol=args.rtol, atol=args.atol)
    header = ["time", *trace.output_names]
    lines = [",".join(header)]
    for k, t in enumerate(trace.times):
        lines.append(",".join([repr(float(t)), *(repr(float(trace.outputs[i, k]))
                                                 for i in range(len(trace.output_names)))]))
    text = "\n".join(lines) + "\n"
    if args.csv:
        Path(args.csv).parent.mkdir(parents=True, exist_ok=True)
        Path(args.csv).write_text(text, encoding="utf-8")
        if _interactive():
            sys.stderr.write(f"wrote {len(trace.times)} rows to {args.csv}\n")
    else:
        _stdout().write(text)
    return EXIT_OK


def cmd_linearize(args: argparse.Namespace) -> int:
    """A, B, C, D at the given times along the trajectory of constant inputs."""
    system = _open_fmu(args.fmu)
    at = [float(t) for t in (args.at or [0.0])]
    for t in at:
        if not (math.isfinite(t) and t >= 0):
            raise UsageError(f"--at {t:g}: expected a non-negative time")
    stop = max(max(at), args.grid)
    times = _grid(stop, args.grid, at)
    inputs = _input_values(system, args.input, times)
    start = _start_values(system, args.start)
    trace = system.simulate(inputs, times, start=start)
    lin = system.linearize(trace, times=at, method=args.method)
    doc = {"times": [float(t) for t in lin.times], "states": list(lin.state_names),
           "inputs": list(lin.input_names), "outputs": list(lin.output_names),
           "A": lin.A.tolist(), "B": lin.B.tolist(), "C": lin.C.tolist(), "D": lin.D.tolist(),
           "method": getattr(lin, "method", args.method)}
    if args.json:
        _print_json(doc)
        return EXIT_OK
    np.set_printoptions(precision=6, suppress=False, linewidth=110)
    out = [f"states {', '.join(lin.state_names)}; inputs {', '.join(lin.input_names)}; "
           f"outputs {', '.join(lin.output_names)}; method {doc['method']}"]
    for k, t in enumerate(lin.times):
        out.append(f"\nt = {t:g}")
        for m in ("A", "B", "C", "D"):
            out.append(f"{m} =\n{np.array2string(getattr(lin, m)[k])}")
    _stdout().write("\n".join(out) + "\n")
    return EXIT_OK


def _robustness_doc(rob: Any) -> dict[str, Any]:
    from .report import _critical_point
    return {"robustness": float(rob.value), "critical_time": _json_num(rob.critical_time),
            "critical_predicate": rob.critical_predicate_text, "critical_point": _critical_point(rob)}


def _json_num(v: Any) -> float | None:
    try:
        f = float(v)
    except (TypeError, ValueError):
        return None
    return f if math.isfinite(f) else None


def _robustness_line(rob: Any) -> str:
    t = _json_num(rob.critical_time)
    s = f"robustness {float(rob.value):.6g}"
    if t is not None:
        s += f" (critical time {t:g} s"
        s += f", predicate {rob.critical_predicate_text})" if rob.critical_predicate_text else ")"
    return s


def cmd_robustness(args: argparse.Namespace) -> int:
    """Robustness of an STL formula on a CSV trace (``time`` column, then one column per signal)."""
    from . import stl
    if not Path(args.trace).is_file():
        raise UsageError(f"--trace {args.trace}: no such file")
    rob = stl.robustness_from_csv(args.formula, args.trace)
    if args.json:
        _print_json(_robustness_doc(rob))
    else:
        _stdout().write(_robustness_line(rob) + "\n")
    return EXIT_OK


def _load(path: str, args: argparse.Namespace | None = None) -> Spec:
    from .spec import load_spec

    isolate = getattr(args, "isolate", None) if args is not None else None
    if isolate is None:
        return load_spec(path)
    import functools

    from .fmu.isolated import IsolatedSystem
    return load_spec(path, opener=functools.partial(IsolatedSystem, timeout=isolate))


def _requirements(spec: Spec, names: Sequence[str] | None) -> list[str]:
    if not names:
        return list(spec.requirement_names)
    for n in names:
        spec.requirement(n)  # raises with a suggestion
    return list(names)


def _run_one(spec: Spec, requirement: str, args: argparse.Namespace, out: str | None) -> dict[str, Any]:
    """Falsify one requirement of a spec; write artifacts under ``out``; the run --json object."""
    from .report import hold_rows, write_artifacts
    from .search.base import falsify

    problem = spec.problem(requirement)
    strategy = spec.strategy(args.method)
    budget = spec.budget(max_simulations=args.max_sims, max_seconds=args.time_limit)
    seed = spec.seed if args.seed is None else args.seed
    margin = None if getattr(args, "no_margin", False) else _margin(spec, problem)
    progress, callback = _progress(budget.max_simulations, f"{spec.name}/{requirement}")
    with progress:
        result = falsify(problem, search=strategy, budget=budget, seed=seed, callback=callback)
    if result.best is None:
        first = next((h.error for h in result.history if h.error), None)
        why = f"; the first failed with: {first}" if first else ""
        raise FalsifierError(f"{spec.path}: requirement {requirement!r}: none of the {result.simulations} "
                             f"simulation(s) succeeded{why}")
    doc = {k: result.summary().get(k) for k in ("falsified", "robustness", "critical_time",
                                               "critical_predicate", "simulations", "linearizations",
                                               "wall_seconds")}
    doc.update(requirement=requirement, spec=str(spec.path), method=result.method, seed=seed,
               stop_reason=result.stop_reason, confirmed_robustness=result.confirmed_robustness,
               counterexample=None, margin=None if margin is None else margin.summary(),
               unconfirmed=[{"index": e.index, "value": float(e.value),
                             "confirmed_value": None if e.confirmed_value is None else float(e.confirmed_value)}
                            for e in result.unconfirmed])
    if out is not None:
        art = write_artifacts(out, spec, requirement, problem, result)
        doc["counterexample"] = str(art.counterexample) if art.counterexample else None
        doc["artifacts"] = str(art.directory)
    elif result.falsified and result.best is not None:
        t, v = hold_rows(problem.times, result.best.candidate.w)
        doc["counterexample"] = {"time": t.tolist(),
                                 **{n: v[i].tolist() for i, n in enumerate(problem.inputs.names)}}
    return doc


def _margin(spec: Spec, problem):
    """The linearized worst case over the input box (two simulations), or ``None`` if it cannot be had."""
    from .margin import worst_case_margin

    try:
        return worst_case_margin(problem)
    except FalsifierError as exc:
        _stderr_note(f"worst-case margin not available: {exc}")
    except ValueError as exc:  # e.g. a co-simulation FMU cannot be linearized
        _stderr_note(f"worst-case margin not available: {exc}")
    return None


def _show_warning(message, category, filename, lineno, file=None, line=None) -> None:
    sys.stderr.write(f"{PROG}: warning: {message}\n")


def _stderr_note(text: str) -> None:
    sys.stderr.write(f"{PROG}: note: {text}\n")


def _verdict_line(doc: dict[str, Any]) -> str:
    verdict = "FALSIFIED" if doc["falsified"] else "held"
    parts = [f"{verdict}\t{Path(doc['spec']).stem}/{doc['requirement']}"]
    rob = doc.get("robustness")
    if rob is not None:
        parts.append(f"robustness={rob:.6g}")
    if doc.get("confirmed_robustness") is not None:
        parts.append(f"confirmed={doc['confirmed_robustness']:.6g}")
    if doc.get("critical_time") is not None:
        parts.append(f"critical_time={doc['critical_time']:g}")
    parts.append(f"simulations={doc['simulations']}")
    parts.append(f"seconds={doc['wall_seconds']:.1f}")
    cex = doc.get("counterexample")
    if isinstance(cex, str):
        parts.append(f"counterexample={cex}")
    if not doc["falsified"]:
        parts.append(f"stop={doc.get('stop_reason', '')!r}")
        rejected = doc.get("unconfirmed") or []
        if rejected:  # negative with the search's solver, not when re-simulated at tight tolerance
            tight = [e["confirmed_value"] for e in rejected if e.get("confirmed_value") is not None]
            parts.append(f"unconfirmed={len(rejected)} (negative with the search's solver only"
                         + (f"; best at tight tolerance {min(tight):.6g}" if tight else "") + ")")
    m = doc.get("margin")
    if m:
        parts.append(f"worst_case_margin={m['estimate']:.6g} (vertex simulated: {m['vertex_robustness']:.6g}"
                     + ("; holds with room to spare" if m["holds_with_room"] else "") + ")")
    return "\t".join(parts)


def cmd_run(args: argparse.Namespace) -> int:
    """Search for a falsifying input of each requirement of a spec."""
    spec = _load(args.spec, args)
    names = _requirements(spec, args.requirement)
    docs = [_run_one(spec, n, args, args.out) for n in names]
    if args.json:
        if len(docs) == 1:
            _print_json(docs[0])
        else:
            worst = min(docs, key=lambda d: math.inf if d["robustness"] is None else d["robustness"])
            keys = ("robustness", "critical_time", "critical_predicate", "counterexample")
            agg = {k: worst[k] for k in keys}
            _print_json({"falsified": any(d["falsified"] for d in docs), **agg,
                         "simulations": sum(d["simulations"] for d in docs),
                         "linearizations": sum(d["linearizations"] for d in docs),
                         "wall_seconds": sum(d["wall_seconds"] for d in docs),
                         "requirement": worst["requirement"],
                         "requirements": {d["requirement"]: d for d in docs}})
    else:
        for d in docs:
            _stdout().write(_verdict_line(d) + "\n")
    return EXIT_OK


def cmd_check(args: argparse.Namespace) -> int:
    """The CI gate: every requirement of every spec; exit 0 held, 1 falsified, 2 error."""
    from .report import CaseOutcome, write_junit
    cases: list[CaseOutcome] = []
    errors = 0
    for path in args.specs:
        suite = Path(path).stem
        try:
            spec = _load(path, args)
        except FalsifierError as exc:
            errors += 1
            _error(exc, args)
            cases.append(CaseOutcome(suite, "spec", "error", message=str(exc).splitlines()[0],
                                     details=str(exc)))
            continue
        suite = spec.name
        for req in spec.requirement_names:
            t0 = time.perf_counter()
            try:
                doc = _run_one(spec, req, args, args.out)
            except FalsifierError as exc:
                errors += 1
                _error(exc, args)
                cases.append(CaseOutcome(suite, req, "error", time.perf_counter() - t0,
                                         message=str(exc).splitlines()[0], details=str(exc)))
                continue
            _stdout().write(_verdict_line(doc) + "\n")
            _stdout().flush()
            props = {"formula": spec.requirement(req).formula, "robustness": f"{doc['robustness']}",
                     "simulations": str(doc["simulations"]), "method": str(doc["method"]),
                     "seed": str(doc["seed"])}
            if isinstance(doc.get("counterexample"), str):
                props["counterexample"] = doc["counterexample"]
            if doc.get("artifacts"):
                props["artifacts"] = doc["artifacts"]
            rob, tc = doc.get("robustness"), doc.get("critical_time")
            if doc["falsified"]:
                conf = doc.get("confirmed_robustness")
                msg = (f"falsified: robustness {rob:.6g}"
                       + (f" (confirmed at tight tolerance: {conf:.6g})" if conf is not None else "")
                       + (f" at t = {tc:g} s" if tc is not None else "")
                       + (f" ({doc['critical_predicate']})" if doc.get("critical_predicate") else ""))
                details = (f"{spec.requirement(req).formula}\n{msg}\n"
                           + (f"replay: {PROG} replay {spec.path} {doc['counterexample']}\n"
                              if isinstance(doc.get("counterexample"), str) else ""))
                cases.append(CaseOutcome(suite, req, "falsified", doc["wall_seconds"], msg, details, props))
            else:
                details = (f"held within budget: best robustness {rob}, {doc['simulations']} simulations "
                           f"({doc.get('stop_reason')})")
                cases.append(CaseOutcome(suite, req, "held", doc["wall_seconds"], "", details, props))
    if args.junit:
        write_junit(args.junit, cases)
    if any(c.status == "falsified" for c in cases):
        return EXIT_FALSIFIED
    return EXIT_ERROR if errors else EXIT_OK


def cmd_replay(args: argparse.Namespace) -> int:
    """Re-simulate a counterexample CSV at tight tolerance and print each requirement's robustness."""
    from .problem import Candidate
    from .report import RESULT_FILE, read_counterexample

    spec = _load(args.spec, args)
    names = _requirements(spec, args.requirement)
    problem = spec.problem(names[0])
    w = read_counterexample(args.counterexample, problem.inputs.names, problem.times)
    _check_in_ranges(args.counterexample, problem, w)
    start = _replay_start(args, spec, Path(args.counterexample).with_name(RESULT_FILE))
    x0 = np.array([start.get(r.name, r.start) for r in problem.initial.ranges], dtype=float)
    cand = Candidate(x0, w, origin="replay")
    trace = problem.simulate(cand, spec.confirmation)
    from . import stl
    results = {}
    for n in names:
        req = spec.requirement(n).requirement()
        results[n] = stl.robustness(req.formula, trace)
    worst = min(results, key=lambda n: float(results[n].value))
    if args.plot:
        from .plots import plot_signals
        Path(args.plot).parent.mkdir(parents=True, exist_ok=True)
        plot_signals(args.plot, trace, spec.requirement(worst).requirement().formula, results[worst],
                     title=f"{spec.name}/{worst} replayed from {Path(args.counterexample).name}")
    if args.json:
        per = {n: {**_robustness_doc(r), "falsified": float(r.value) < 0} for n, r in results.items()}
        _print_json({**per[worst], "falsified": any(p["falsified"] for p in per.values()),
                     "requirement": worst, "requirements": per,
                     "solver": {"solver": spec.confirmation.solver, "rtol": spec.confirmation.rtol,
                                "atol": spec.confirmation.atol}})
    else:
        for n, r in results.items():
            verdict = "FALSIFIED" if float(r.value) < 0 else "held"
            _stdout().write(f"{verdict}\t{spec.name}/{n}\t{_robustness_line(r)}\n")
    return EXIT_OK


def _safe_name(name: str) -> str:
    """A spec name as one path component (a name like ``../x`` must not leave the output folder)."""
    from .report import _safe

    return _safe(name)


def _check_in_ranges(path: str, problem, w: np.ndarray) -> None:
    """A counterexample must lie in the spec's input box: one outside it proves nothing."""
    from .errors import SignalError

    lo, hi = problem.inputs.lower, problem.inputs.upper
    tol = 1e-9 * np.maximum(1.0, np.maximum(np.abs(lo), np.abs(hi)))
    for i, name in enumerate(problem.inputs.names):
        bad = np.nonzero((w[i] < lo[i] - tol[i]) | (w[i] > hi[i] + tol[i]))[0]
        if len(bad):
            k = int(bad[0])
            raise SignalError(f"{path}: input {name!r} at t={problem.times[k]:g} is {w[i, k]:g}, which lies "
                              f"outside the spec's range [{lo[i]:g}, {hi[i]:g}]")


def _replay_start(args: argparse.Namespace, spec: Spec, result_file: Path) -> dict[str, float]:
    """Searched start values: ``--start``, else those of a ``result.json`` beside the CSV."""
    start: dict[str, float] = {}
    if result_file.is_file():
        try:
            stored = json.loads(result_file.read_text(encoding="utf-8")).get("start", {})
            start.update({k: float(v) for k, v in stored.items() if isinstance(v, (int, float))})
        except (OSError, ValueError, AttributeError):
            pass
    for n, v in _assignments("--start", args.start):
        start[n] = _number("--start", n, v)
    return start


def cmd_experiment(args: argparse.Namespace) -> int:
    """Repeated runs of several methods on a spec (a campaign), with statistics."""
    from . import campaign
    spec = _load(args.spec, args)
    methods = [m.strip() for m in args.methods.split(",") if m.strip()]
    if not methods:
        raise UsageError("--methods: expected a comma-separated list such as ur,sa+gd")
    from .spec import _known_methods
    known = _known_methods()
    for m in methods:
        if m not in known:
            from .spec import _did_you_mean
            raise UsageError(f"--methods: unknown method {m!r}{_did_you_mean(m, known)}; "
                             f"expected {', '.join(known)}")
    if args.runs < 1:
        raise UsageError(f"--runs {args.runs}: expected a positive number")
    if args.workers is not None and args.workers < 1:
        raise UsageError(f"--workers {args.workers}: expected a positive number")
    reqs = list(spec.requirement_names)
    refs = [str(spec.path) if len(reqs) == 1 else f"{spec.path}#{r}" for r in reqs]
    budget = spec.budget(max_simulations=args.max_sims, max_seconds=args.time_limit)
    jobs = campaign.make_jobs(refs, methods, args.runs, budget=budget,
                              base_seed=spec.seed if args.seed is None else args.seed,
                              options={m: spec.strategy_options(m) for m in methods})
    out = args.out or str(Path("out") / "experiments" / _safe_name(spec.name))
    progress_cb = None
    if _interactive():
        def progress_cb(row: dict[str, Any], done: int, total: int) -> None:
            rob = row.get("robustness")
            sys.stderr.write(f"\r[{done}/{total}] {row.get('method')} run {row.get('run')}: "
                             f"{'falsified' if row.get('falsified') else 'not falsified'}"
                             f"{f', robustness {rob:.4g}' if isinstance(rob, float) else ''}\033[K")
            sys.stderr.flush()
    result = campaign.run_campaign(jobs, out, workers=args.workers, dask_scheduler=args.dask_scheduler,
                                   resume=args.resume, progress=progress_cb)
    if progress_cb is not None:
        sys.stderr.write("\n")
    if args.json:
        _print_json({"table": result.table, "runs": len(result.rows), "jobs": len(jobs),
                     "interrupted": result.interrupted, "skipped": result.skipped, "out": str(result.out_dir),
                     "results": str(result.results_path)})
    else:
        _stdout().write(result.markdown())
        _stdout().write(f"results: {result.results_path}\n")
    if result.interrupted:
        sys.stderr.write(f"{PROG}: interrupted by {result.interrupted}; run again with --resume to finish\n")
        return 130
    return EXIT_OK


# ---------------------------------------------------------------------------------------------------------
# The parser and main
# ---------------------------------------------------------------------------------------------------------

def _positive_float(s: str) -> float:
    try:
        v = float(s)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a number, got {s!r}") from None
    if not (math.isfinite(v) and v > 0):
        raise argparse.ArgumentTypeError(f"expected a positive number, got {s!r}")
    return v


def _positive_int(s: str) -> int:
    try:
        v = int(s)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a whole number, got {s!r}") from None
    if v < 1:
        raise argparse.ArgumentTypeError(f"expected a positive whole number, got {s!r}")
    return v


def _seed(s: str) -> int:
    try:
        v = int(s)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a whole number, got {s!r}") from None
    if v < 0:
        raise argparse.ArgumentTypeError(f"expected a non-negative whole number, got {s!r}")
    return v


def build_parser() -> argparse.ArgumentParser:
    top = argparse.ArgumentParser(add_help=False)
    top.add_argument("--debug", action="store_true", help="show the traceback of an error")
    common = argparse.ArgumentParser(add_help=False)   # --debug after the command too (not resetting it)
    common.add_argument("--debug", action="store_true", default=argparse.SUPPRESS,
                        help="show the traceback of an error")
    parser = _Parser(prog=PROG, parents=[top],
                     description="Find falsifying inputs of STL requirements of FMI 2.0 closed loops.")
    from . import __version__
    parser.add_argument("--version", action="version", version=f"{PROG} {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", parser_class=_Parser)
    sub.required = True

    p = sub.add_parser("info", parents=[common], help="describe an FMU")
    p.add_argument("fmu", metavar="FMU")
    p.add_argument("--json", action="store_true")
    p.set_defaults(func=cmd_info)

    def sim_opts(p: argparse.ArgumentParser) -> None:
        p.add_argument("fmu", metavar="FMU")
        p.add_argument("--input", action="append", metavar="NAME=VALUE|NAME=FILE.csv",
                       help="a constant input, or a CSV with a time column and a NAME column")
        p.add_argument("--start", action="append", metavar="NAME=VALUE", help="a start value or parameter")
        p.add_argument("--grid", type=_positive_float, default=0.01, metavar="DT", help="grid step (0.01)")

    p = sub.add_parser("simulate", parents=[common], help="simulate an FMU; CSV of time and every output")
    sim_opts(p)
    p.add_argument("--stop", type=_positive_float, required=True, metavar="T", help="stop time (s)")
    p.add_argument("--csv", metavar="OUT", help="write the CSV here (default: standard output)")
    p.add_argument("--solver", choices=("rk4", "cvode"), default="cvode")
    p.add_argument("--rtol", type=_positive_float, default=1e-8)
    p.add_argument("--atol", type=_positive_float, default=1e-10)
    p.set_defaults(func=cmd_simulate)

    p = sub.add_parser("linearize", parents=[common], help="A, B, C, D along a trajectory")
    sim_opts(p)
    p.add_argument("--at", action="append", type=float, metavar="T", help="a time to linearize at (0)")
    p.add_argument("--method", choices=("auto", "directional", "fd"), default="auto")
    p.add_argument("--json", action="store_true")
    p.set_defaults(func=cmd_linearize)

    p = sub.add_parser("robustness", parents=[common], help="robustness of a formula on a CSV trace")
    p.add_argument("formula", metavar="FORMULA")
    p.add_argument("--trace", required=True, metavar="CSV")
    p.add_argument("--json", action="store_true")
    p.set_defaults(func=cmd_robustness)

    def search_opts(p: argparse.ArgumentParser, method: bool = True) -> None:
        if method:
            p.add_argument("--method", metavar="METHOD",
                           help="override the spec's method (ur, sa, gd, ur+gd, sa+gd, ...)")
        p.add_argument("--seed", type=_seed, help="override the spec's seed")
        p.add_argument("--max-sims", type=_positive_int, metavar="N", help="simulation budget")
        p.add_argument("--time-limit", type=_positive_float, metavar="S", help="time budget (s)")
        p.add_argument("--out", metavar="DIR", help="write the artifacts under DIR")
        isolate_opt(p)
        p.add_argument("--no-margin", action="store_true",
                       help="skip the linearized worst-case margin (two extra simulations)")

    def isolate_opt(p: argparse.ArgumentParser) -> None:
        p.add_argument("--isolate", nargs="?", type=_positive_float, const=60.0, default=None,
                       metavar="SECONDS", help="run the FMU in a supervised worker process; a crash or a call "
                       "longer than SECONDS (60) is a failed evaluation, not the end of the run")

    p = sub.add_parser("run", parents=[common], help="falsify the requirements of a spec")
    p.add_argument("spec", metavar="SPEC")
    search_opts(p)
    p.add_argument("--requirement", action="append", metavar="NAME", help="only this requirement")
    p.add_argument("--json", action="store_true")
    p.set_defaults(func=cmd_run)

    p = sub.add_parser("check", parents=[common], help="CI gate: exit 0 held, 1 falsified, 2 error")
    p.add_argument("specs", nargs="+", metavar="SPEC")
    search_opts(p)
    p.add_argument("--junit", metavar="FILE", help="write a JUnit XML report")
    p.set_defaults(func=cmd_check)

    p = sub.add_parser("replay", parents=[common], help="re-simulate a counterexample at tight tolerance")
    p.add_argument("spec", metavar="SPEC")
    p.add_argument("counterexample", metavar="COUNTEREXAMPLE.csv")
    p.add_argument("--requirement", action="append", metavar="NAME", help="only this requirement")
    p.add_argument("--start", action="append", metavar="NAME=VALUE", help="a searched start value")
    p.add_argument("--json", action="store_true")
    p.add_argument("--plot", metavar="FILE", help="PNG of the requirement's signals")
    isolate_opt(p)
    p.set_defaults(func=cmd_replay)

    p = sub.add_parser("experiment", parents=[common], help="repeated runs of several methods")
    p.add_argument("spec", metavar="SPEC")
    p.add_argument("--methods", required=True, metavar="M,M,...")
    p.add_argument("--runs", type=_positive_int, required=True, metavar="N")
    search_opts(p, method=False)
    p.add_argument("--workers", type=_positive_int, metavar="N")
    p.add_argument("--dask-scheduler", metavar="ADDRESS")
    p.add_argument("--resume", action="store_true")
    p.add_argument("--json", action="store_true")
    p.set_defaults(func=cmd_experiment)
    return parser


def _error(exc: BaseException, args: argparse.Namespace | None) -> None:
    if args is not None and getattr(args, "debug", False):
        import traceback
        traceback.print_exception(exc)
        return
    if isinstance(exc, SpecError):
        sys.stderr.write(f"{PROG}: error: {exc}\n")
        return
    text = str(exc).strip() or type(exc).__name__
    lines = text.splitlines()
    rest = "".join(f"\n{ln}" for ln in lines[1:] if ln.strip())
    sys.stderr.write(f"{PROG}: error: {lines[0]}{rest}\n")


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of ``fmu-falsify``; returns the exit status."""
    parser = build_parser()
    args = parser.parse_args(argv)
    if not args.debug:  # library warnings as one line each, like the notes
        warnings.showwarning = _show_warning
    try:
        with _GuardStdout():
            return int(args.func(args))
    except FalsifierError as exc:
        _error(exc, args)
        return EXIT_ERROR
    except KeyboardInterrupt:
        sys.stderr.write(f"{PROG}: interrupted\n")
        return 130
    except BrokenPipeError:  # e.g. `fmu-falsify info X | head`: stop quietly, as Unix tools do
        return 141
    except (OSError, ValueError) as exc:
        if args.debug:
            raise
        what = f"{exc.filename}: {exc.strerror}" if isinstance(exc, OSError) and exc.filename else str(exc)
        sys.stderr.write(f"{PROG}: error: {what}\n")
        return EXIT_ERROR
    except Exception as exc:  # noqa: BLE001 - a bug: still no traceback without --debug
        if args.debug:
            raise
        sys.stderr.write(f"{PROG}: internal error: {type(exc).__name__}: {exc} (run with --debug for the "
                         f"traceback)\n")
        return EXIT_ERROR


if __name__ == "__main__":
    sys.exit(main())
