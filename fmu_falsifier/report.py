"""Artifacts of a falsification: the result JSON, the replayable counterexample CSV, JUnit XML.

Counterexample CSV (fmpy's input format: a ``time`` column, then one column per FMU input).
The searched signal is held constant over each grid step (``w(t) = w[k]`` for
``t_k <= t < t_{k+1}``). FMI importers interpolate input tables linearly between rows and treat
two rows with the *same* time as a step, so the file holds the signal exactly by writing, at each
time the value changes, two rows: the old value and then the new one::

    time,Fs
    0.0,4.0
    2.5,4.0      <- the value just before the step at t = 2.5
    2.5,3.995    <- the value from t = 2.5 on
    35.0,3.995

``fmpy.simulate_fmu(fmu, input=fmpy.read_csv(path))`` therefore replays the counterexample, and
:func:`read_counterexample` reads it back onto the grid (the value *after* a step at a grid time).
An FMU without inputs gets a CSV with the ``time`` column only.

The start values travel beside the CSV, in ``counterexample.start.json`` (:func:`start_file`): one
JSON object, variable name to number, of every start value the harness set (the spec's fixed
ones and the searched ones), usable as is as ``fmpy.simulate_fmu(..., start_values=...)``::

    {"x0": -0.8125, "x1": 1.0, "mu": 1.5}
"""

from __future__ import annotations

import platform
import xml.etree.ElementTree as ET
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from . import timing
from .errors import SignalError
from .jsonio import json_float, write_json
from .names import did_you_mean
from .trace import read_csv, write_csv

if TYPE_CHECKING:
    from .problem import Problem
    from .search.base import Result
    from .signals import Candidate
    from .spec import Spec

RESULT_FILE = "result.json"
COUNTEREXAMPLE_FILE = "counterexample.csv"
BEST_INPUT_FILE = "best-input.csv"
#: The start values of a counterexample ``X.csv`` are in ``X.start.json`` beside it.
START_SUFFIX = ".start.json"


# ---------------------------------------------------------------------------------------------------------
# Counterexample CSV
# ---------------------------------------------------------------------------------------------------------

def hold_rows(times: np.ndarray, w: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Rows ``(t, values)`` whose linear interpolation is the zero-order hold of ``w`` on ``times``.

    ``w`` has shape ``(nw, n)``. Rows are written at the first and last grid time and, wherever
    any input changes at ``t_k``, twice at ``t_k`` (the value before, then after).
    """
    times = np.asarray(times, dtype=float)
    w = np.atleast_2d(np.asarray(w, dtype=float))
    t_rows: list[float] = [float(times[0])]
    v_rows: list[np.ndarray] = [w[:, 0]]
    for k in range(1, len(times)):
        if not np.array_equal(w[:, k], w[:, k - 1]):
            t_rows += [float(times[k]), float(times[k])]
            v_rows += [w[:, k - 1], w[:, k]]
    if t_rows[-1] != float(times[-1]) or len(t_rows) == 1:
        t_rows.append(float(times[-1]))
        v_rows.append(w[:, -1])
    return np.array(t_rows), np.array(v_rows).T


def write_counterexample(path: str | Path, times: np.ndarray, names: Sequence[str], w: np.ndarray) -> Path:
    """Write ``w`` (shape ``(len(names), len(times))``) as a replayable input CSV (:func:`hold_rows`)."""
    t_rows, v_rows = hold_rows(times, w)
    return write_csv(path, t_rows, names, v_rows)


def read_counterexample(path: str | Path, names: Sequence[str], times: np.ndarray) -> np.ndarray:
    """Read an input CSV back onto the grid ``times``: an array of shape ``(len(names), len(times))``.

    Accepts any fmpy-style input table (rows linearly interpolated, repeated times as steps); the
    value taken at a grid time is the one just after a step there. Raises :class:`SignalError`
    naming the file, row and column of the first problem: missing or unknown columns, cells that
    are not numbers, decreasing times, or times that do not cover ``[times[0], times[-1]]``.
    """
    table = read_csv(path, steps=True, expected=f"time,{','.join(names)}")
    for j, h in enumerate(table.names, start=2):
        if h not in names:
            raise SignalError(f"{table.path}: row {table.header_line}, column {j}: {h!r} is not an input of "
                              f"the FMU{did_you_mean(h, names)}; expected columns time,{','.join(names)}")
    missing = [n for n in names if n not in table.names]
    if missing:
        raise SignalError(f"{table.path}: row {table.header_line}: missing column(s) {', '.join(missing)}; "
                          f"expected time,{','.join(names)}")
    table.require_span(float(times[0]), float(times[-1]))
    return table.sample(times, names)


def check_in_ranges(path: str, problem: Problem, w: np.ndarray) -> None:
    """A counterexample must lie in the spec's input box: one outside it proves nothing."""
    lo, hi = problem.inputs.lower, problem.inputs.upper
    tol = 1e-9 * np.maximum(1.0, np.maximum(np.abs(lo), np.abs(hi)))
    for i, name in enumerate(problem.inputs.names):
        bad = np.nonzero((w[i] < lo[i] - tol[i]) | (w[i] > hi[i] + tol[i]))[0]
        if len(bad):
            k = int(bad[0])
            raise SignalError(f"{path}: input {name!r} at t={problem.times[k]:g} is {w[i, k]:g}, which lies "
                              f"outside the spec's range [{lo[i]:g}, {hi[i]:g}]")


def read_warm_start(path: str | Path, problem: Problem) -> Candidate:
    """A counterexample CSV (``X.csv``, and the start values of ``X.start.json`` beside it when the spec
    searches some) as a candidate of ``problem``, for a run to start from
    (:mod:`fmu_falsifier.search.warm`); without start values the searched ones are their nominals."""
    from .signals import Candidate

    w = read_counterexample(path, problem.inputs.names, problem.times)
    check_in_ranges(str(path), problem, w)
    x0 = problem.initial.nominal()
    beside = start_file(path)
    if problem.initial.ranges and beside.is_file():
        values = read_start_values(beside)
        for i, r in enumerate(problem.initial.ranges):
            if r.name in values:
                v = float(values[r.name])
                if not r.lower - 1e-9 * max(1.0, abs(r.lower)) <= v <= r.upper + 1e-9 * max(1.0, abs(r.upper)):
                    raise SignalError(f"{beside}: start value {r.name} = {v:g} lies outside the spec's range "
                                      f"[{r.lower:g}, {r.upper:g}]")
                x0[i] = v
    return Candidate(x0, w, origin="warm-start")


def start_file(csv_path: str | Path) -> Path:
    """Where the start values of the counterexample CSV ``csv_path`` are: ``X.csv`` → ``X.start.json``."""
    p = Path(csv_path)
    return p.with_name(p.stem + START_SUFFIX)


def write_start_values(path: str | Path, values: dict[str, float]) -> Path:
    """Write start values as one JSON object (name → number): fmpy's ``start_values`` as is."""
    return write_json(Path(path), {k: float(v) for k, v in values.items()})


def read_start_values(path: str | Path) -> dict[str, float]:
    """Read a start-values file; :class:`SignalError` naming the file and what was expected."""
    import json
    try:
        data = json.loads(Path(path).read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise SignalError(f"{path}: no such start-values file") from None
    except (OSError, UnicodeDecodeError, ValueError) as exc:
        raise SignalError(f"{path}: not a JSON start-values file ({exc})") from None
    if not isinstance(data, dict):
        raise SignalError(f"{path}: expected a JSON object of start values such as {{\"x0\": 1.5}}, "
                          f"found {type(data).__name__}")
    bad = [k for k, v in data.items() if isinstance(v, bool) or not isinstance(v, (int, float))]
    if bad:
        raise SignalError(f"{path}: start value {bad[0]!r} is {data[bad[0]]!r}; expected a number")
    return {k: float(v) for k, v in data.items()}


def inline_counterexample(times: np.ndarray, names: Sequence[str], w: np.ndarray) -> dict[str, list[float]]:
    """The counterexample CSV's columns as JSON (``run --json`` without ``--out``)."""
    t, v = hold_rows(times, w)
    return {"time": t.tolist(), **{n: v[i].tolist() for i, n in enumerate(names)}}


# ---------------------------------------------------------------------------------------------------------
# Result JSON
# ---------------------------------------------------------------------------------------------------------

def versions() -> dict[str, str]:
    """Versions of the packages a result depends on."""
    from importlib import metadata  # here: importlib.metadata is slow to import and only result.json needs it

    out = {"python": platform.python_version()}
    for pkg in ("fmu-falsifier", "fmpy", "numpy", "scipy"):
        try:
            out[pkg] = metadata.version(pkg)
        except metadata.PackageNotFoundError:
            out[pkg] = "unknown"
    if out["fmu-falsifier"] == "unknown":
        from . import __version__
        out["fmu-falsifier"] = __version__
    return out


def critical_point_json(rob: Any) -> Any:
    """The critical point of a robustness result as JSON (signal → value, numbers made JSON-safe)."""
    p = getattr(rob, "critical_point", None)
    if p is None:
        return None
    if isinstance(p, dict):
        return {k: json_float(v) if isinstance(v, (int, float, np.floating)) else v for k, v in p.items()}
    if isinstance(p, (list, tuple, np.ndarray)):
        return [json_float(v) for v in np.asarray(p, dtype=float).ravel()]
    return json_float(p) if isinstance(p, (int, float, np.floating)) else str(p)


def robustness_document(rob: Any) -> dict[str, Any]:
    """The ``fmu-falsify robustness --json`` document of a robustness result (also per requirement of
    ``replay --json``)."""
    return {"robustness": float(rob.value), "critical_time": json_float(rob.critical_time, "null"),
            "critical_predicate": rob.critical_predicate_text, "critical_point": critical_point_json(rob)}


def _unconfirmed(result: Result) -> list[dict[str, Any]]:
    """The negatives that the re-simulation under the primary confirmation setting did not confirm."""
    return [{"index": e.index, "value": json_float(e.value), "confirmed_value": json_float(e.confirmed_value),
             "confirmations": e.confirmations or []}
            for e in result.unconfirmed]


def setting_label(entry: dict[str, Any]) -> str:
    """``cvode rtol=1e-12 atol=1e-14``, ``rk4 step=0.001``, ``co-simulation step=0.001``."""
    return " ".join([str(entry["solver"])] + [f"{k}={entry[k]:g}" for k in ("rtol", "atol", "step")
                                               if entry.get(k) is not None])


def confirmation_text(confirmations: list[dict[str, Any]]) -> str:
    """The verdict line's word on the confirmation: which setting(s) ran, under which the requirement
    is violated there too (``violated there`` / ``not violated there``: the JSON key ``holds``
    says whether the counterexample holds up, i.e. the requirement is violated), ``robust`` when
    violated under all, ``not confirmed`` when the primary setting could not (or did not) confirm
    it. Empty when nothing was re-simulated. "held" stays the word of a satisfied requirement."""
    if not confirmations:
        return ""
    def one(e: dict[str, Any]) -> str:
        rob = "" if e.get("robustness") is None else f"{e['robustness']:.6g}"
        if e.get("holds") is None:
            return f"{setting_label(e)}: {rob + ' ' if rob else ''}not confirmed ({e.get('note')})"
        said = f"; {e['note']}" if e.get("note") else ""   # e.g. exact: nothing to integrate
        return f"{setting_label(e)}: {rob} ({'violated there' if e['holds'] else 'not violated there'}{said})"
    if len(confirmations) == 1:
        return "confirmation=" + one(confirmations[0])
    held = [setting_label(e) for e in confirmations if e.get("holds")]
    primary = confirmations[0]
    head = ("robust (violated under all settings)" if len(held) == len(confirmations)
            else "confirmed" if primary.get("holds") else "not confirmed")
    where = f"violated under {', '.join(held)}" if held else "violated under none"
    return f"confirmations={head}; {where}; " + "; ".join(one(e) for e in confirmations)


#: The keys of :func:`run_document` taken from :meth:`Result.summary <fmu_falsifier.search.base.Result.summary>`.
RUN_SUMMARY_KEYS = ("falsified", "robustness", "critical_time", "critical_predicate", "simulations",
                    "failed_simulations", "linearizations", "confirmation_simulations", "wall_seconds",
                    "stop_reason", "confirmed_robustness", "confirmations", "gradient_storage", "gradient_check")
#: the FMI interface a run simulated through, in the spec's words
INTERFACE_NAMES = {"me": "model-exchange", "cs": "co-simulation"}


def run_document(result: Result, *, spec: str | Path, requirement: str, seed: int | None,
                 margin: Any = None, problem: Problem | None = None) -> dict[str, Any]:
    """The ``fmu-falsify run --json`` document of one requirement; campaign rows are made from it too.

    ``counterexample`` is ``None`` here: the caller says where it went (a CSV path, or
    :func:`inline_counterexample`). ``margin`` is a worst-case margin result (or ``None``). With
    ``problem``, ``start`` holds every start value of the best candidate (fixed and searched, as
    fmpy's ``start_values``) and ``searched_start`` the names of the searched ones.
    """
    summary = result.summary()
    doc: dict[str, Any] = {k: summary.get(k) for k in RUN_SUMMARY_KEYS}
    doc.update(requirement=requirement, spec=str(spec), method=result.method, seed=seed,
               confirmed_robustness=result.confirmed_robustness, counterexample=None,
               margin=None if margin is None else margin.summary(), unconfirmed=_unconfirmed(result))
    if problem is not None:
        iface = getattr(problem.system, "interface", None)
        doc["interface"] = INTERFACE_NAMES.get(iface, iface)
    if problem is not None and result.best is not None:
        doc.update(start=problem.start_values(result.best.candidate), searched_start=list(problem.initial.names))
    doc["gradient"] = result.extra.get("gradient")   # which gradient the descent used, and its cost
    doc["smooth_gradient"] = result.extra.get("smooth")   # the smooth robustness's gradient where it was blind
    return doc


def result_document(spec: Spec, requirement: str, problem: Problem, result: Result) -> dict[str, Any]:
    """Everything worth keeping of one falsification run (``result.json``), as JSON-serializable data."""
    summary = result.summary()
    best = result.best
    rob = best.robustness if best is not None else None
    start = problem.start_values(best.candidate) if best is not None else dict(problem.fixed_start)
    req = spec.requirement(requirement)
    doc: dict[str, Any] = {
        "verdict": "falsified" if result.falsified else "not falsified",
        **{k: json_float(v) if isinstance(v, float) else v for k, v in summary.items()},
        "critical_point": None if rob is None else critical_point_json(rob),
        "requirement": {"name": req.name, "formula": req.formula, "description": req.description},
        "spec": spec.describe(),
        "fmu": {"path": str(spec.fmu_path), "name": getattr(problem.system, "name", spec.fmu_path.stem),
                "sha256": getattr(problem.system, "sha256", None)},
        "versions": versions(),
        "start": start,
        "searched_start": list(problem.initial.names),
        "inputs": list(problem.inputs.names),
        "unconfirmed": _unconfirmed(result),
        "history": [[h.index, json_float(h.value), json_float(h.best), round(h.seconds, 4), h.origin]
                    for h in result.history],
        "counterexample": None,
        # seconds by phase so far (fmu_falsifier.timing; the artifacts are being written): None outside a recording
        "timing": timing.current().document() if timing.current() is not None else None,
    }
    return doc


@dataclass
class Artifacts:
    """Where :func:`write_artifacts` put things (paths as given, ``None`` when not written)."""

    directory: Path
    result: Path
    counterexample: Path | None = None
    best_input: Path | None = None
    start: Path | None = None
    plots: dict[str, Path] = field(default_factory=dict)
    document: dict[str, Any] = field(default_factory=dict)


def artifact_dir(out_dir: str | Path, spec: Spec, requirement: str) -> Path:
    """``OUT/<spec name>/<requirement>``: one directory per falsification."""
    return Path(out_dir) / safe_name(spec.name) / safe_name(requirement)


def safe_name(name: str) -> str:
    """A name as one path component (a name like ``../x`` must not leave the output folder)."""
    return "".join(ch if ch.isalnum() or ch in "-_.+" else "_" for ch in name) or "_"


def write_artifacts(out_dir: str | Path, spec: Spec, requirement: str, problem: Problem, result: Result,
                    *, plots: bool = True) -> Artifacts:
    """Write the result JSON, the counterexample (or best input) CSV and the plots of one run."""
    d = artifact_dir(out_dir, spec, requirement)
    d.mkdir(parents=True, exist_ok=True)
    doc = result_document(spec, requirement, problem, result)
    art = Artifacts(directory=d, result=d / RESULT_FILE, document=doc)
    best = result.best
    if best is not None:
        name = COUNTEREXAMPLE_FILE if result.falsified else BEST_INPUT_FILE
        path = write_counterexample(d / name, problem.times, problem.inputs.names, best.candidate.w)
        art.start = write_start_values(start_file(path), problem.start_values(best.candidate))
        doc["start_file"] = art.start.name
        if result.falsified:
            art.counterexample = path
            doc["counterexample"] = name
        else:
            art.best_input = path
            doc["best_input"] = name
    if plots:
        from . import plots as plotting
        art.plots = plotting.plot_run(d, problem, result)
        doc["plots"] = {k: p.name for k, p in art.plots.items()}
    write_json(art.result, doc)
    return art


# ---------------------------------------------------------------------------------------------------------
# JUnit XML
# ---------------------------------------------------------------------------------------------------------

@dataclass
class CaseOutcome:
    """One JUnit testcase: a requirement of a spec, or a spec that could not be run."""

    suite: str
    name: str
    status: str  # "held", "falsified" or "error"
    seconds: float = 0.0
    message: str = ""
    details: str = ""
    properties: dict[str, str] = field(default_factory=dict)


def write_junit(path: str | Path, cases: Iterable[CaseOutcome]) -> Path:
    """Write a JUnit XML report: one ``testsuite`` per spec, one ``testcase`` per requirement."""
    cases = list(cases)
    root = ET.Element("testsuites", name="fmu-falsify check")
    suites: dict[str, list[CaseOutcome]] = {}
    for case in cases:
        suites.setdefault(case.suite, []).append(case)
    tot = {"tests": 0, "failures": 0, "errors": 0}
    total_time = 0.0
    for suite_name, members in suites.items():
        failures = sum(c.status == "falsified" for c in members)
        errors = sum(c.status == "error" for c in members)
        seconds = sum(c.seconds for c in members)
        suite = ET.SubElement(root, "testsuite", name=suite_name, tests=str(len(members)),
                              failures=str(failures), errors=str(errors), skipped="0",
                              time=f"{seconds:.3f}")
        for c in members:
            tc = ET.SubElement(suite, "testcase", classname=suite_name, name=c.name, time=f"{c.seconds:.3f}")
            if c.properties:
                props = ET.SubElement(tc, "properties")
                for k, v in c.properties.items():
                    ET.SubElement(props, "property", name=k, value=str(v))
            if c.status == "falsified":
                el = ET.SubElement(tc, "failure", message=c.message, type="Falsified")
                el.text = c.details
            elif c.status == "error":
                el = ET.SubElement(tc, "error", message=c.message, type="Error")
                el.text = c.details
            elif c.details:
                ET.SubElement(tc, "system-out").text = c.details
        tot["tests"] += len(members)
        tot["failures"] += failures
        tot["errors"] += errors
        total_time += seconds
    for k, v in tot.items():
        root.set(k, str(v))
    root.set("time", f"{total_time:.3f}")
    ET.indent(root)
    path = Path(path)
    if path.parent and not path.parent.exists():
        path.parent.mkdir(parents=True, exist_ok=True)
    ET.ElementTree(root).write(path, encoding="utf-8", xml_declaration=True)
    return path
