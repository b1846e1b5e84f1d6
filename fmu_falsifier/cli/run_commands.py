"""``run`` and ``check``: falsify the requirements of specs (``check`` is the CI gate)."""

from __future__ import annotations

import argparse
import math
import sys
import time
from collections.abc import Callable, Iterator, Sequence
from contextlib import contextmanager
from pathlib import Path
from typing import TYPE_CHECKING, Any

from .. import timing
from ..errors import FalsifierError
from ..names import did_you_mean
from .arguments import add_search_options
from .output import (
    EXIT_ERROR,
    EXIT_FALSIFIED,
    EXIT_OK,
    PROG,
    UsageError,
    note,
    print_json,
    progress_bar,
    report_error,
    stdout,
)

if TYPE_CHECKING:
    from ..report import CaseOutcome
    from ..spec import Spec


def load(path: str, args: argparse.Namespace | None = None) -> Spec:
    """The spec at ``path``; with ``--isolate`` its FMU runs in a supervised worker process."""
    from ..spec import load_spec

    if Path(path).is_dir():
        command = getattr(args, "command", None) or "this command"
        raise UsageError(f"{path}: is a directory; {command} takes one spec file ({PROG} check {path} "
                         "checks every spec in it)")
    isolate = getattr(args, "isolate", False) if args is not None else False
    with timing.phase("spec"):
        if not isolate:
            return load_spec(path)
        import functools

        from ..errors import SpecError
        from ..fmu.state.isolated import IsolatedSystem
        spec = load_spec(path, opener=functools.partial(IsolatedSystem, timeout=args.isolate_timeout))
        storage = spec.simulation.gradient_storage
        if storage in ("adjoint", "recompute"):
            raise SpecError(str(path), [f'[simulation] gradient_storage = "{storage}" asks the FMU\'s instance '
                                        f'again after each run, which --isolate keeps in a worker process; '
                                        f'expected auto, dense or sparse with --isolate'])
        return spec


def spec_paths(paths: Sequence[str], say: Callable[[str], None] = note) -> list[str]:
    """``check``'s specs: each file as given, each directory as its ``*.toml`` files, sorted by name
    (said in one note per directory); a directory without any is a usage error."""
    out: list[str] = []
    for path in paths:
        if not Path(path).is_dir():
            out.append(path)
            continue
        found = sorted(p for p in Path(path).glob("*.toml") if p.is_file())
        if not found:
            raise UsageError(f"{path}: no spec files (*.toml) in this directory")
        say(f"{path}: {len(found)} spec file{'s' if len(found) > 1 else ''}: {', '.join(p.name for p in found)}")
        out.extend(str(p) for p in found)
    return out


def requirements(spec: Spec, names: Sequence[str] | None) -> list[str]:
    """``--requirement`` names (checked, with a suggestion), or every requirement of the spec."""
    if not names:
        return list(spec.requirement_names)
    for n in names:
        spec.requirement(n)  # raises with a suggestion
    return list(names)


def once(say: Callable[[str], None] = note) -> Callable[[str], None]:
    """``say``, but each distinct line only the first time (a note about the FMU, not about one
    requirement, is said once per command, not once per requirement)."""
    said: set[str] = set()

    def say_once(line: str) -> None:
        if line not in said:
            said.add(line)
            say(line)

    return say_once


def run_one(spec: Spec, requirement: str, args: argparse.Namespace, out: str | None,
            say: Callable[[str], None] = note) -> dict[str, Any]:
    """Falsify one requirement of a spec (:func:`~fmu_falsifier.verify.search_requirement`); the
    run --json object, with the artifacts under ``out`` or the counterexample inline; its ``timing``
    says where this requirement's seconds went (:mod:`fmu_falsifier.timing`). Notes go to ``say``
    (give several calls one :func:`once` to say each note once)."""
    with timing.recording() as spent:
        with timing.phase("import"):
            from ..verify import search_requirement

        spec = with_gradient_memory(spec, getattr(args, "gradient_memory", None))
        progress, callback = progress_bar(spec.budget(max_simulations=args.max_sims).max_simulations,
                                          f"{spec.name}/{requirement}")
        with progress:
            verdict = search_requirement(
                spec, requirement, method=args.method, max_simulations=args.max_sims, max_seconds=args.time_limit,
                seed=args.seed, out_dir=out, margin=not getattr(args, "no_margin", False),
                stop_on_margin=getattr(args, "stop_on_margin", None), callback=callback, note=say,
                check_gradient=not getattr(args, "no_gradient_check", False),
                warm_start=getattr(args, "warm_start", []))
    if verdict.gradient_failure:
        say(f"{verdict.label}: {verdict.gradient_failure}")
    if verdict.margin is None and verdict.margin_note and not verdict.margin_skipped:
        say(f"worst-case margin not available: {verdict.margin_note}")
    if verdict.termination:
        say(f"{verdict.label}: the best candidate's simulation ended early: {verdict.termination}")
    doc = verdict.document()
    doc["timing"] = spent.document()
    if out is None and verdict.falsified and verdict.result.best is not None:
        problem = verdict.problem
        from ..report import inline_counterexample

        doc["counterexample"] = inline_counterexample(problem.times, problem.inputs.names,
                                                      verdict.result.best.candidate.w)
    return doc


def with_gradient_memory(spec: Spec, memory_mb: float | None) -> Spec:
    """``spec`` with ``--gradient-memory`` in its simulation options (issue 15), if given."""
    if memory_mb is None:
        return spec
    import dataclasses

    return dataclasses.replace(spec, simulation=dataclasses.replace(spec.simulation, gradient_memory_mb=memory_mb))


def verdict_line(doc: dict[str, Any]) -> str:
    """One tab-separated line per requirement: verdict, spec/requirement, robustness, counts, ..."""
    verdict = "FALSIFIED" if doc["falsified"] else "held"
    parts = [f"{verdict}\t{doc.get('name') or Path(doc['spec']).stem}/{doc['requirement']}"]
    rob = doc.get("robustness")
    if rob is not None:
        parts.append(f"robustness={rob:.6g}")
    if doc.get("confirmed_robustness") is not None:
        parts.append(f"confirmed={doc['confirmed_robustness']:.6g}")
    if doc.get("confirmations"):  # which confirmation(s) ran and under which the violation is confirmed
        from ..report import confirmation_text

        parts.append(confirmation_text(doc["confirmations"]))
    if doc.get("critical_time") is not None:
        parts.append(f"critical_time={doc['critical_time']:g}")
    parts.extend(start_part(doc))
    if doc.get("interface"):
        parts.append(f"interface={doc['interface']}")
    parts.append(f"simulations={doc['simulations']}")
    parts.append(f"linearizations={doc.get('linearizations', 0)}")
    parts.append(f"seconds={doc['wall_seconds']:.1f}")
    if doc["falsified"] and doc.get("input_class"):   # the class the counterexample lies in
        parts.append(f"class={doc['input_class']!r}")
    if doc["falsified"] and doc.get("found_by"):
        parts.append(f"found_by={doc['found_by']}")
    cex = doc.get("counterexample")
    if isinstance(cex, str):
        parts.append(f"counterexample={cex}")
    if not doc["falsified"]:
        parts.append(f"stop={doc.get('stop_reason', '')!r}")
        rejected = doc.get("unconfirmed") or []
        if rejected:  # negative with the search's solver, not when re-simulated for confirmation
            tight = [e["confirmed_value"] for e in rejected if e.get("confirmed_value") is not None]
            parts.append(f"unconfirmed={len(rejected)} (negative with the search's solver only"
                         + (f"; best when re-simulated {min(tight):.6g}" if tight else "") + ")")
    m = doc.get("margin")
    if m:
        parts.append(margin_part(m))
    if doc.get("stopped_on_margin"):
        parts.append("stopped_on_margin=yes (the search stopped early: the margin over the input class is "
                     "positive with room to spare)")
    if doc.get("termination"):
        parts.append(f"terminated={doc['termination']!r}")
    return "\t".join(parts)


def margin_part(m: dict[str, Any]) -> str:
    """``worst_case_margin=...``: the margin as checked against its simulated vertex (``value``),
    with the linearized estimate named where the vertex overrules it (``checked``)."""
    value = m.get("value", m["estimate"])
    where = f"over {m.get('input_class') or m['space']}"
    if m.get("checked"):
        return f"worst_case_margin={value:.6g} ({where}; {m['checked']})"
    return (f"worst_case_margin={value:.6g} ({where}; vertex simulated: {m['vertex_robustness']:.6g}"
            + ("; holds with room to spare" if m["holds_with_room"] else "") + ")")


def start_part(doc: dict[str, Any]) -> list[str]:
    """``start=x0=0.5,mu=1.2``: the searched start values of the best candidate (none searched: nothing)."""
    start, searched = doc.get("start") or {}, doc.get("searched_start") or []
    values = [f"{n}={start[n]:.6g}" for n in searched if n in start]
    return ["start=" + ",".join(values)] if values else []


@contextmanager
def profiled(args: argparse.Namespace) -> Iterator[None]:
    """With ``--profile``: the whole command's seconds by phase (:mod:`fmu_falsifier.timing`) as one table
    on standard error at its end; ``import`` is the command line's own import and parser, then the
    engine's; ``total`` counts from the import of the CLI."""
    if not getattr(args, "profile", False):
        yield
        return
    with timing.recording(start=timing.IMPORTED) as spent:
        timing.add("import", time.perf_counter() - timing.IMPORTED)
        try:
            yield
        finally:
            spent.end = time.perf_counter()
            sys.stderr.write(f"{PROG}: where the time went (--profile):\n{timing.table(spent.document())}\n")


def cmd_run(args: argparse.Namespace) -> int:
    """Search for a falsifying input of each requirement of a spec."""
    with profiled(args):
        return _run(args)


def _run(args: argparse.Namespace) -> int:
    spec = load(args.spec, args)
    names = requirements(spec, args.requirement)
    say = once()
    docs = [run_one(spec, n, args, args.out, say) for n in names]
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
    from ..report import CaseOutcome

    props = {"formula": spec.requirement(req).formula, "robustness": f"{doc['robustness']}",
             "simulations": str(doc["simulations"]), "method": str(doc["method"]), "seed": str(doc["seed"])}
    if isinstance(doc.get("counterexample"), str):
        props["counterexample"] = doc["counterexample"]
    if doc.get("artifacts"):
        props["artifacts"] = doc["artifacts"]
    m = doc.get("margin")
    if m:
        props["worst_case_margin"] = f"{m.get('value', m['estimate'])}"
        props["worst_case_margin_trusted"] = str(m.get("trusted", True)).lower()
        props["worst_case_input_class"] = str(m.get("input_class") or m["space"])
    if doc.get("termination"):
        props["termination"] = doc["termination"]
    for key, value in (doc.get("gradient_check") or {}).items():
        props[f"gradient_check_{key}"] = str(value)
    if start_part(doc):
        props["start"] = start_part(doc)[0].removeprefix("start=")
    rob, tc = doc.get("robustness"), doc.get("critical_time")
    if not doc["falsified"]:
        details = (f"held within budget: best robustness {rob}, {doc['simulations']} simulations "
                   f"({doc.get('stop_reason')})")
        return CaseOutcome(suite, req, "held", doc["wall_seconds"], "", details, props)
    conf = doc.get("confirmed_robustness")
    msg = (f"falsified: robustness {rob:.6g}"
           + (f" (confirmed robustness: {conf:.6g})" if conf is not None else "")
           + (f" at t = {tc:g} s" if tc is not None else "")
           + (f" ({doc['critical_predicate']})" if doc.get("critical_predicate") else ""))
    details = (f"{spec.requirement(req).formula}\n{msg}\n"
               + (f"replay: {PROG} replay {spec.path} {doc['counterexample']}\n"
                  if isinstance(doc.get("counterexample"), str) else ""))
    return CaseOutcome(suite, req, "falsified", doc["wall_seconds"], msg, details, props)


def _error_case(exc: FalsifierError, suite: str, name: str, seconds: float = 0.0) -> CaseOutcome:
    from ..report import CaseOutcome

    return CaseOutcome(suite, name, "error", seconds, message=str(exc).splitlines()[0], details=str(exc))


def cmd_check(args: argparse.Namespace) -> int:
    """The CI gate: every requirement (or each ``--requirement``) of every spec; exit 0 held, 1
    falsified, 2 error. ``--json``: one document of every verdict on standard output."""
    with profiled(args):
        return _check(args)


def _check(args: argparse.Namespace) -> int:
    cases: list[CaseOutcome] = []
    verdicts: list[dict[str, Any]] = []
    failures: list[dict[str, Any]] = []
    specs: list[Spec] = []

    def failed(exc: FalsifierError, case: CaseOutcome, spec: str, requirement: str | None) -> None:
        report_error(exc, args)
        cases.append(case)
        failures.append({"spec": spec, "requirement": requirement, "error": str(exc)})

    for path in spec_paths(args.specs):
        try:
            specs.append(load(path, args))
        except FalsifierError as exc:
            failed(exc, _error_case(exc, Path(path).stem, "spec"), str(path), None)
    chosen = _chosen(specs, args.requirement)
    say = once()
    for spec in specs:
        for req in [r for r in spec.requirement_names if chosen is None or r in chosen]:
            t0 = time.perf_counter()
            try:
                doc = run_one(spec, req, args, args.out, say)
            except FalsifierError as exc:
                failed(exc, _error_case(exc, spec.name, req, time.perf_counter() - t0), str(spec.path), req)
                continue
            if not args.json:
                stdout().write(verdict_line(doc) + "\n")
                stdout().flush()
            verdicts.append(doc)
            cases.append(_case(spec, spec.name, req, doc))
    if args.junit:
        from ..report import write_junit

        write_junit(args.junit, cases)
    status = (EXIT_FALSIFIED if any(c.status == "falsified" for c in cases)
              else EXIT_ERROR if failures else EXIT_OK)
    if args.json:
        print_json({"exit_status": status, "falsified": status == EXIT_FALSIFIED, "verdicts": verdicts,
                    "errors": failures})
    return status


def _chosen(specs: list[Spec], names: Sequence[str] | None) -> set[str] | None:
    """``check --requirement`` names; each must be a requirement of at least one of the (loaded)
    specs, else a usage error with the closest name, before anything is searched."""
    if not names:
        return None
    known = {r for s in specs for r in s.requirement_names}
    for n in names:
        if specs and n not in known:
            where = specs[0].path if len(specs) == 1 else "any of the specs"
            raise UsageError(f"--requirement {n}: no requirement {n!r} in {where}"
                             f"{did_you_mean(n, sorted(known))}; the requirements are {', '.join(sorted(known))}")
    return set(names)


def register(sub: Any, common: argparse.ArgumentParser) -> None:
    """Add ``run`` and ``check`` to the subcommands ``sub``."""
    p = sub.add_parser("run", parents=[common], help="falsify the requirements of a spec")
    p.add_argument("spec", metavar="SPEC", help="the spec file (.toml): FMU, inputs, requirements, search, budget")
    add_search_options(p)
    p.add_argument("--requirement", action="append", metavar="NAME",
                   help="only this requirement (repeat for several; default: every requirement)")
    p.add_argument("--json", action="store_true",
                   help="print a JSON document of the verdict on standard output instead of the verdict line")
    p.add_argument("--profile", action="store_true",
                   help="print where the time went (import, simulation, Jacobians, ...) as a table on stderr")
    p.set_defaults(func=cmd_run)

    p = sub.add_parser("check", parents=[common], help="CI gate: exit 0 held, 1 falsified, 2 error")
    p.add_argument("specs", nargs="+", metavar="SPEC",
                   help="the spec files (.toml) whose requirements are searched; a directory: every *.toml in it")
    add_search_options(p)
    p.add_argument("--requirement", action="append", metavar="NAME",
                   help="only this requirement, in every spec that has it (repeat for several; default: every "
                   "requirement)")
    p.add_argument("--json", action="store_true",
                   help="print one JSON document of every verdict on standard output instead of the verdict "
                   "lines: {exit_status, falsified, verdicts: [one run --json object per requirement], errors}")
    p.add_argument("--junit", metavar="FILE", help="write a JUnit XML report")
    p.add_argument("--profile", action="store_true",
                   help="print where the time went (import, simulation, Jacobians, ...) as a table on stderr")
    p.set_defaults(func=cmd_check)
