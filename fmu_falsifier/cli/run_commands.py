"""``run`` and ``check``: falsify the requirements of specs (``check`` is the CI gate)."""

from __future__ import annotations

import argparse
import math
import time
from collections.abc import Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

from ..errors import FalsifierError
from ..report import CaseOutcome, inline_counterexample, run_document, write_artifacts, write_junit
from .arguments import add_search_options
from .output import EXIT_ERROR, EXIT_FALSIFIED, EXIT_OK, PROG, note, print_json, progress_bar, report_error, stdout

if TYPE_CHECKING:
    from ..spec import Spec


def load(path: str, args: argparse.Namespace | None = None) -> Spec:
    """The spec at ``path``; with ``--isolate`` its FMU runs in a supervised worker process."""
    from ..spec import load_spec

    isolate = getattr(args, "isolate", None) if args is not None else None
    if isolate is None:
        return load_spec(path)
    import functools

    from ..fmu.isolated import IsolatedSystem
    return load_spec(path, opener=functools.partial(IsolatedSystem, timeout=isolate))


def requirements(spec: Spec, names: Sequence[str] | None) -> list[str]:
    """``--requirement`` names (checked, with a suggestion), or every requirement of the spec."""
    if not names:
        return list(spec.requirement_names)
    for n in names:
        spec.requirement(n)  # raises with a suggestion
    return list(names)


def run_one(spec: Spec, requirement: str, args: argparse.Namespace, out: str | None) -> dict[str, Any]:
    """Falsify one requirement of a spec; write artifacts under ``out``; the run --json object."""
    from ..search.base import falsify

    spec = with_gradient_memory(spec, getattr(args, "gradient_memory", None))
    problem = spec.problem(requirement)
    strategy = spec.strategy(args.method)
    budget = spec.budget(max_simulations=args.max_sims, max_seconds=args.time_limit)
    seed = spec.seed if args.seed is None else args.seed
    margin = None if getattr(args, "no_margin", False) else _margin(problem)
    progress, callback = progress_bar(budget.max_simulations, f"{spec.name}/{requirement}")
    with progress:
        result = falsify(problem, search=strategy, budget=budget, seed=seed, callback=callback)
    if result.best is None:
        first = next((h.error for h in result.history if h.error), None)
        why = f"; the first failed with: {first}" if first else ""
        raise FalsifierError(f"{spec.path}: requirement {requirement!r}: none of the {result.simulations} "
                             f"simulation(s) succeeded{why}")
    doc = run_document(result, spec=spec.path, requirement=requirement, seed=seed, margin=margin)
    if out is not None:
        art = write_artifacts(out, spec, requirement, problem, result)
        doc["counterexample"] = str(art.counterexample) if art.counterexample else None
        doc["artifacts"] = str(art.directory)
    elif result.falsified:
        doc["counterexample"] = inline_counterexample(problem.times, problem.inputs.names, result.best.candidate.w)
    return doc


def with_gradient_memory(spec: Spec, memory_mb: float | None) -> Spec:
    """``spec`` with ``--gradient-memory`` in its simulation options (issue 15), if given."""
    if memory_mb is None:
        return spec
    import dataclasses

    return dataclasses.replace(spec, simulation=dataclasses.replace(spec.simulation, gradient_memory_mb=memory_mb))


def _margin(problem: Any) -> Any:
    """The linearized worst case over the input box (two simulations), or ``None`` if it cannot be had."""
    from ..margin import worst_case_margin

    try:
        return worst_case_margin(problem)
    except (FalsifierError, ValueError) as exc:  # ValueError: e.g. a co-simulation FMU cannot be linearized
        note(f"worst-case margin not available: {exc}")
    return None


def verdict_line(doc: dict[str, Any]) -> str:
    """One tab-separated line per requirement: verdict, spec/requirement, robustness, counts, ..."""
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
    spec = load(args.spec, args)
    names = requirements(spec, args.requirement)
    docs = [run_one(spec, n, args, args.out) for n in names]
    if args.json:
        print_json(docs[0] if len(docs) == 1 else _aggregate(docs))
    else:
        for d in docs:
            stdout().write(verdict_line(d) + "\n")
    return EXIT_OK


def _aggregate(docs: list[dict[str, Any]]) -> dict[str, Any]:
    """The ``run --json`` document of several requirements: the worst one's fields, summed counts."""
    worst = min(docs, key=lambda d: math.inf if d["robustness"] is None else d["robustness"])
    keys = ("robustness", "critical_time", "critical_predicate", "counterexample")
    return {"falsified": any(d["falsified"] for d in docs), **{k: worst[k] for k in keys},
            "simulations": sum(d["simulations"] for d in docs),
            "linearizations": sum(d["linearizations"] for d in docs),
            "wall_seconds": sum(d["wall_seconds"] for d in docs),
            "requirement": worst["requirement"],
            "requirements": {d["requirement"]: d for d in docs}}


def _case(spec: Spec, suite: str, req: str, doc: dict[str, Any]) -> CaseOutcome:
    """The JUnit testcase of one requirement that ran."""
    props = {"formula": spec.requirement(req).formula, "robustness": f"{doc['robustness']}",
             "simulations": str(doc["simulations"]), "method": str(doc["method"]), "seed": str(doc["seed"])}
    if isinstance(doc.get("counterexample"), str):
        props["counterexample"] = doc["counterexample"]
    if doc.get("artifacts"):
        props["artifacts"] = doc["artifacts"]
    rob, tc = doc.get("robustness"), doc.get("critical_time")
    if not doc["falsified"]:
        details = (f"held within budget: best robustness {rob}, {doc['simulations']} simulations "
                   f"({doc.get('stop_reason')})")
        return CaseOutcome(suite, req, "held", doc["wall_seconds"], "", details, props)
    conf = doc.get("confirmed_robustness")
    msg = (f"falsified: robustness {rob:.6g}"
           + (f" (confirmed at tight tolerance: {conf:.6g})" if conf is not None else "")
           + (f" at t = {tc:g} s" if tc is not None else "")
           + (f" ({doc['critical_predicate']})" if doc.get("critical_predicate") else ""))
    details = (f"{spec.requirement(req).formula}\n{msg}\n"
               + (f"replay: {PROG} replay {spec.path} {doc['counterexample']}\n"
                  if isinstance(doc.get("counterexample"), str) else ""))
    return CaseOutcome(suite, req, "falsified", doc["wall_seconds"], msg, details, props)


def _error_case(exc: FalsifierError, suite: str, name: str, seconds: float = 0.0) -> CaseOutcome:
    return CaseOutcome(suite, name, "error", seconds, message=str(exc).splitlines()[0], details=str(exc))


def cmd_check(args: argparse.Namespace) -> int:
    """The CI gate: every requirement of every spec; exit 0 held, 1 falsified, 2 error."""
    cases: list[CaseOutcome] = []
    errors = 0
    for path in args.specs:
        try:
            spec = load(path, args)
        except FalsifierError as exc:
            errors += 1
            report_error(exc, args)
            cases.append(_error_case(exc, Path(path).stem, "spec"))
            continue
        for req in spec.requirement_names:
            t0 = time.perf_counter()
            try:
                doc = run_one(spec, req, args, args.out)
            except FalsifierError as exc:
                errors += 1
                report_error(exc, args)
                cases.append(_error_case(exc, spec.name, req, time.perf_counter() - t0))
                continue
            stdout().write(verdict_line(doc) + "\n")
            stdout().flush()
            cases.append(_case(spec, spec.name, req, doc))
    if args.junit:
        write_junit(args.junit, cases)
    if any(c.status == "falsified" for c in cases):
        return EXIT_FALSIFIED
    return EXIT_ERROR if errors else EXIT_OK


def register(sub: Any, common: argparse.ArgumentParser) -> None:
    """Add ``run`` and ``check`` to the subcommands ``sub``."""
    p = sub.add_parser("run", parents=[common], help="falsify the requirements of a spec")
    p.add_argument("spec", metavar="SPEC")
    add_search_options(p)
    p.add_argument("--requirement", action="append", metavar="NAME", help="only this requirement")
    p.add_argument("--json", action="store_true")
    p.set_defaults(func=cmd_run)

    p = sub.add_parser("check", parents=[common], help="CI gate: exit 0 held, 1 falsified, 2 error")
    p.add_argument("specs", nargs="+", metavar="SPEC")
    add_search_options(p)
    p.add_argument("--junit", metavar="FILE", help="write a JUnit XML report")
    p.set_defaults(func=cmd_check)
