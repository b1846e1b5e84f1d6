"""``replay SPEC COUNTEREXAMPLE.csv``: re-simulate a counterexample at tight tolerance."""

from __future__ import annotations

import argparse
import json
from pathlib import Path
from typing import TYPE_CHECKING, Any

from ..errors import SignalError
from .arguments import add_isolate_option, assignments, number
from .output import EXIT_OK, print_json, stdout
from .robustness import robustness_line
from .run_commands import load, requirements

if TYPE_CHECKING:
    import numpy as np

    from ..spec import Spec


def replay_start(args: argparse.Namespace, csv_path: Path) -> tuple[dict[str, float], str]:
    """Start values and where they came from: ``--start-file``, else ``X.start.json`` beside the CSV
    ``X.csv``, else the ``start`` of a ``result.json`` beside it; ``--start NAME=VALUE`` on top."""
    from ..report import RESULT_FILE, read_start_values, start_file

    start: dict[str, float] = {}
    source = ""
    beside = start_file(csv_path)
    if args.start_file:
        start.update(read_start_values(args.start_file))
        source = args.start_file
    elif beside.is_file():
        start.update(read_start_values(beside))
        source = str(beside)
    elif csv_path.with_name(RESULT_FILE).is_file():
        result_file = csv_path.with_name(RESULT_FILE)
        try:
            stored = json.loads(result_file.read_text(encoding="utf-8")).get("start", {})
            start.update({k: float(v) for k, v in stored.items() if isinstance(v, (int, float))})
            source = str(result_file)
        except (OSError, ValueError, AttributeError):
            pass
    for n, v in assignments("--start", args.start):
        start[n] = number("--start", n, v)
        source = source or "--start"
    return start, source


def searched_start(path: str, problem: Any, start: dict[str, float], source: str) -> np.ndarray:
    """The searched start values of a counterexample, checked: none missing (the FMU's defaults
    would replay another trajectory), none outside the spec's box."""
    import numpy as np

    from ..report import start_file

    missing = [r.name for r in problem.initial.ranges if r.name not in start]
    if missing:
        where = f"{source} has no value for them" if source else f"no {start_file(path).name} beside it"
        raise SignalError(f"{path}: the spec searches start value(s) {', '.join(missing)} but {where}; "
                          f"pass --start-file FILE or --start NAME=VALUE")
    for r in problem.initial.ranges:
        v = start[r.name]
        if not r.lower - 1e-9 * max(1.0, abs(r.lower)) <= v <= r.upper + 1e-9 * max(1.0, abs(r.upper)):
            raise SignalError(f"{source or path}: start value {r.name} = {v:g} lies outside the spec's range "
                              f"[{r.lower:g}, {r.upper:g}]")
    return np.array([start[r.name] for r in problem.initial.ranges], dtype=float)


def _plot(path: str, spec: Spec, trace: Any, requirement: str, rob: Any, source: str) -> None:
    from ..plots import plot_signals
    Path(path).parent.mkdir(parents=True, exist_ok=True)
    plot_signals(path, trace, spec.requirement(requirement).requirement().formula, rob,
                 title=f"{spec.name}/{requirement} replayed from {Path(source).name}")


def cmd_replay(args: argparse.Namespace) -> int:
    """Re-simulate a counterexample CSV at tight tolerance and print each requirement's robustness."""
    from .. import stl
    from ..report import check_in_ranges, read_counterexample, robustness_document
    from ..signals import Candidate

    spec = load(args.spec, args)
    names = requirements(spec, args.requirement)
    problem = spec.problem(names[0])
    w = read_counterexample(args.counterexample, problem.inputs.names, problem.times)
    check_in_ranges(args.counterexample, problem, w)
    start, source = replay_start(args, Path(args.counterexample))
    x0 = searched_start(args.counterexample, problem, start, source)
    trace = problem.simulate(Candidate(x0, w, origin="replay"), spec.confirmation)
    results = {n: stl.robustness(spec.requirement(n).requirement().formula, trace) for n in names}
    worst = min(results, key=lambda n: float(results[n].value))
    if args.plot:
        _plot(args.plot, spec, trace, worst, results[worst], args.counterexample)
    if args.json:
        per = {n: {**robustness_document(r), "falsified": float(r.value) < 0} for n, r in results.items()}
        print_json({**per[worst], "falsified": any(p["falsified"] for p in per.values()),
                    "requirement": worst, "requirements": per, "start": problem.start_values(
                        Candidate(x0, w)), "start_file": source or None,
                    "solver": {"solver": spec.confirmation.solver, "rtol": spec.confirmation.rtol,
                               "atol": spec.confirmation.atol}})
    else:
        values = ",".join(f"{k}={v:.6g}" for k, v in problem.initial.as_dict(x0).items())
        started = f"\tstart={values}" if values else ""
        for n, r in results.items():
            verdict = "FALSIFIED" if float(r.value) < 0 else "held"
            stdout().write(f"{verdict}\t{spec.name}/{n}\t{robustness_line(r)}{started}\n")
    return EXIT_OK


def register(sub: Any, common: argparse.ArgumentParser) -> None:
    p = sub.add_parser("replay", parents=[common], help="re-simulate a counterexample at tight tolerance")
    p.add_argument("spec", metavar="SPEC", help="the spec file (.toml) the counterexample was found for")
    p.add_argument("counterexample", metavar="COUNTEREXAMPLE.csv",
                   help="the input signals: a time column and one column per searched input")
    p.add_argument("--requirement", action="append", metavar="NAME", help="only this requirement")
    p.add_argument("--start", action="append", metavar="NAME=VALUE", help="a searched start value")
    p.add_argument("--start-file", metavar="FILE",
                   help="the counterexample's start values (default: X.start.json beside X.csv)")
    p.add_argument("--json", action="store_true",
                   help="print a JSON document (robustness, critical time and predicate) on standard output")
    p.add_argument("--plot", metavar="FILE", help="PNG of the requirement's signals")
    add_isolate_option(p)
    p.set_defaults(func=cmd_replay)
