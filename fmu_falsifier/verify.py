"""Search one requirement of a spec: check support, margin, falsify, artifacts (the gate's engine).

``fmu-falsify run``/``check`` and the pytest plugin both call :func:`search_requirement`, so a
requirement gets the same verdict whichever way it is run:

1. :func:`~fmu_falsifier.support.require_supported` refuses, in one line, what the harness cannot do
   for this FMU and spec; :func:`~fmu_falsifier.support.notes` gives the lines worth saying;
2. the linearized worst-case margin over the spec's *own* input class (its ``[inputs.*]``
   parameterization, :func:`input_class`), two simulations; with ``stop_on_margin = M`` the search
   stops after its first simulation when that margin (estimate and simulated vertex) is at least M;
3. the search (:func:`~fmu_falsifier.search.base.falsify`) within the budget;
4. the artifacts under ``out_dir`` (when given).
"""

from __future__ import annotations

import warnings
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

from . import timing
from .errors import BudgetExhausted, FalsifierError
from .gradient_modes import discrete_state_policy
from .gradients.impulse import IMPULSE
from .problem import Witnesses
from .support import notes, require_supported

if TYPE_CHECKING:
    from .gradients.self_check import SelfCheck
    from .margin import MarginEstimate
    from .problem import Evaluation, Problem
    from .report import Artifacts
    from .search.base import Result
    from .spec import Spec

#: The stop reason's start when ``stop_on_margin`` ended the search.
STOPPED_ON_MARGIN = "stopped early on the worst-case margin"


@dataclass
class Verdict:
    """One requirement searched: the problem, the result, the margin and the artifacts."""

    spec: Spec
    requirement: str
    problem: Problem
    result: Result
    seed: int | None
    artifacts: Artifacts | None = None
    margin: MarginEstimate | None = None
    margin_note: str = ""
    input_class: str = ""
    #: the margin was not taken because the budget is smaller than it (``margin_note`` says so; no line)
    margin_skipped: bool = False
    stopped_on_margin: bool = False
    notes: list[str] = field(default_factory=list)
    #: the counterexample CSVs the run simulated first and started from
    warm_start: tuple[str, ...] = ()

    @property
    def falsified(self) -> bool:
        return self.result.falsified

    def gradient_check_document(self) -> dict[str, Any] | None:
        """The run's check of its gradient (or of the margin's linearization); ``None``: none was used."""
        check = self.result.gradient_check
        if check is None and self.margin is not None:
            check = self.margin.gradient_check
        return None if check is None else check.as_dict()

    @property
    def gradient_failure(self) -> str:
        """The one line a failed gradient check prints (empty when it passed or none was taken)."""
        check = self.result.gradient_check
        return check.failure if check is not None else ""

    @property
    def label(self) -> str:
        """``<spec name>/<requirement>``: the one naming of verdict lines, JUnit and artifact folders."""
        return f"{self.spec.name}/{self.requirement}"

    @property
    def termination(self) -> str | None:
        """Why the best candidate's simulation ended early (the FMU called terminateSimulation)."""
        best = self.result.best
        trace = getattr(best, "trace", None) if best is not None else None
        return getattr(trace, "termination", None)

    def document(self) -> dict[str, Any]:
        """The ``run --json`` object of this requirement (see :func:`~fmu_falsifier.report.run_document`)."""
        from .report import run_document

        doc = run_document(self.result, spec=self.spec.path, requirement=self.requirement, seed=self.seed,
                           margin=self.margin, problem=self.problem)
        doc["name"] = self.spec.name
        if doc.get("margin") is not None:
            doc["margin"]["input_class"] = self.input_class
        elif self.margin_note:
            doc["margin_note"] = self.margin_note
        doc["stopped_on_margin"] = self.stopped_on_margin
        if self.warm_start:
            doc["warm_start"] = list(self.warm_start)
        doc["input_class"] = self.input_class   # the class the search ranged over (the counterexample's)
        best = self.result.best
        doc["found_by"] = best.candidate.origin if self.falsified and best is not None else None
        doc["gradient_check"] = self.gradient_check_document()
        doc["termination"] = self.termination
        doc["notes"] = list(self.notes)
        if self.artifacts is not None:
            cex = self.artifacts.counterexample
            doc["counterexample"] = str(cex) if cex else None
            start = self.artifacts.start
            doc["start_file"] = str(start) if cex and start else None  # X.start.json beside X.csv
            doc["artifacts"] = str(self.artifacts.directory)
        return doc


def input_class(spec: Spec, problem: Problem) -> tuple[Any, str]:
    """The bound parameterization of the spec's ``[inputs.*]`` tables and the one-line name of
    what the search ranges over (the input class, and the searched start values if any).

    ``None`` (and "free-form input on the grid") when every input is the free grid signal: then
    the margin is over every input sample on the grid.
    """
    par, name = _inputs_class(spec, problem)
    if problem.initial.names:
        start = "searched start values " + ", ".join(problem.initial.names)
        name = start if not problem.inputs.names else f"{name}; {start}"
    return par, name


def _inputs_class(spec: Spec, problem: Problem) -> tuple[Any, str]:
    from .parameterization import bind

    if not problem.inputs.names:
        return None, "no inputs"
    par = bind(spec.input_class(), problem)
    shapes = dict(zip(problem.inputs.names, par.shapes, strict=True))
    counts = dict(zip(problem.inputs.names, par.counts, strict=True))
    if all(s.kind == "grid" for s in shapes.values()):
        return None, "free-form input on the grid"
    horizon = float(problem.times[-1] - problem.times[0])
    parts = []
    for name, s in shapes.items():
        n = counts[name]
        if s.kind == "grid":
            parts.append(f"{name}: free-form on the grid")
        elif s.kind == "hold" and not s.varying_times:
            parts.append(f"{name}: {n} piece{'s' if n != 1 else ''} of {horizon / n:g} s")
        else:
            parts.append(f"{name}: {s.kind}, {n} control point{'s' if n != 1 else ''}"
                         + (" at searched times" if s.varying_times else " at fixed times")
                         + (f" at least {s.min_step:g} s apart" if s.min_step else ""))
    return par, "; ".join(parts)


def gradient_mode(strategy: Any, problem: Problem) -> str | None:
    """The gradient mode of the strategy's local search (``None``: it has none)."""
    local = strategy if hasattr(strategy, "mode") else getattr(strategy, "local", None)
    mode = getattr(local, "mode", None)
    if mode == "auto" and problem.system.structure.n_event_indicators:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            return discrete_state_policy(problem).mode
    return mode


def resolved_gradient_mode(strategy: Any, problem: Problem) -> str | None:
    """The gradient mode the strategy's local search will really use on ``problem`` ("auto" made concrete)."""
    local = strategy if hasattr(strategy, "mode") else getattr(strategy, "local", None)
    resolve = getattr(local, "resolved", None)
    if callable(resolve):
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")   # the search says its own warnings
            return getattr(resolve(problem), "mode", None)
    return getattr(local, "mode", None)


def preflight(spec: Spec, requirement: str, method: str | None = None) -> list[str]:
    """Refuse (:class:`~fmu_falsifier.support.UnsupportedError`) what the harness cannot do for this
    requirement with ``method``; the notes worth a line otherwise. No simulation (but the one probe
    of :func:`~fmu_falsifier.gradient_modes.discrete_state_policy` on an FMU with event indicators)."""
    problem = spec.problem(requirement)
    require_supported(problem, gradient_mode=gradient_mode(spec.strategy(method), problem))
    return notes(problem)


def class_margin(spec: Spec, problem: Problem, check: bool = True
                 ) -> tuple[MarginEstimate | None, str, str, SelfCheck | None]:
    """The worst-case margin over the spec's input class, the class's name, a note if none, and the
    check of its linearization (``None``: not taken)."""
    from .margin import UncheckedLinearization, worst_case_margin

    try:
        par, name = input_class(spec, problem)
        margin = worst_case_margin(problem, parameterization=par, check=check)
    except UncheckedLinearization as exc:
        return None, "", str(exc), exc.check
    except (FalsifierError, ValueError) as exc:  # e.g. a co-simulation FMU cannot be linearized
        return None, "", str(exc).splitlines()[0] if str(exc) else type(exc).__name__, None
    except (KeyError, IndexError) as exc:  # e.g. a nominal trace the FMU terminated early: an estimate
        return None, "", f"the margin failed on this FMU ({type(exc).__name__}: {exc})", None  # is not a verdict
    margin.space = name   # (its basis, e.g. "from identified impulse responses", stays with it)
    return margin, name, "", margin.gradient_check


def margin_cost(problem: Problem) -> int:
    """The most simulations the margin takes (it counts against the run's budget): the nominal run, the
    vertex, the check's four and one per searched parameter (a co-simulation FMU: its identification's
    raises too, one per searched input and start value and raise)."""
    from .gradients.self_check import DIRECTIONS
    from .margin import RESPONSE_IMPULSES

    runs = 2 + 2 * DIRECTIONS + len(problem.initial.names)
    if problem.system.interface == "cs":
        runs += RESPONSE_IMPULSES * len(problem.inputs.names) + len(problem.initial.names)
    return runs


def _stopper(margin: MarginEstimate, level: float,
             callback: Callable[[Evaluation], None] | None) -> Callable[[Evaluation], None]:
    """A search callback that ends the search after its first non-falsifying simulation."""
    reason = (f"{STOPPED_ON_MARGIN}: {margin.estimate:+.6g} (simulated vertex {margin.vertex_robustness:+.6g}) "
              f">= {level:g} over {margin.space}")

    def stop(ev: Evaluation) -> None:
        if callback is not None:
            callback(ev)
        if not ev.failed and ev.value >= 0:
            raise BudgetExhausted(reason)

    return stop


def search_requirement(spec: Spec, requirement: str, *, method: str | None = None,
                       max_simulations: int | None = None, max_seconds: float | None = None,
                       seed: int | None = None, out_dir: str | Path | None = None, margin: bool = True,
                       stop_on_margin: float | None = None,
                       callback: Callable[[Evaluation], None] | None = None,
                       note: Callable[[str], None] | None = None, check_gradient: bool = True,
                       warm_start: Sequence[str | Path] = ()) -> Verdict:
    """Search one requirement of ``spec`` (see the module docstring for the steps).

    Raises :class:`~fmu_falsifier.support.UnsupportedError` before any simulation when the harness
    cannot run this FMU and spec faithfully, and :class:`~fmu_falsifier.errors.FalsifierError`
    when no simulation succeeded (an error, not a pass). ``note`` gets each of
    :func:`~fmu_falsifier.support.notes`' lines before the search. ``check_gradient``: the margin's
    linearization and the search's gradient are checked against differences of the simulation
    before they are used (the margin's check is reused by a search in the same gradient mode).
    ``warm_start``: counterexample CSVs simulated first and started from, besides the spec's own
    (``[search] warm_start``, :mod:`fmu_falsifier.search.warm`).
    """
    from .search.base import falsify

    if stop_on_margin is not None and not stop_on_margin > 0:
        raise FalsifierError(f"stop_on_margin {stop_on_margin:g}: expected a positive robustness level")
    problem = spec.problem(requirement)
    strategy = spec.strategy(method)
    require_supported(problem, gradient_mode=gradient_mode(strategy, problem))
    said = notes(problem)
    for line in said if note is not None else ():
        note(line)
    budget = spec.budget(max_simulations=max_simulations, max_seconds=max_seconds)
    seed = spec.seed if seed is None else seed
    from .report import read_warm_start
    warm_paths = tuple(str(p) for p in (*spec.warm_start, *warm_start))
    warm = [read_warm_start(p, problem) for p in warm_paths]
    witnesses = Witnesses()   # the margin's runs are the search's candidates too: a violating vertex counts
    want = (margin and spec.margin) or stop_on_margin is not None
    most = budget.max_simulations
    skipped = want and most is not None and margin_cost(problem) > most
    if margin and not want:
        skipped, found, name, checked = True, None, "", None
        why = "the spec turns the margin off ([search] margin = false)"
    elif skipped:
        found, name, why, checked = (None, "", f"the margin needs up to {margin_cost(problem)} simulations, more "
                                     f"than the budget's {most}: the budget goes to the search", None)
    else:
        before = problem.watch(witnesses)
        try:
            found, name, why, checked = (class_margin(spec, problem, check_gradient)
                                         if want else (None, "", "", None))
        finally:
            problem.watch(before)
    if checked is not None and (checked.mode == IMPULSE or checked.mode != resolved_gradient_mode(strategy, problem)):
        checked = None   # another gradient (or the impulse search's own escalation): the search checks its own
    stop = (found is not None and stop_on_margin is not None
            and found.trusted and found.value >= stop_on_margin)   # value: estimate and vertex, checked
    if stop and found is not None and stop_on_margin is not None:
        callback = _stopper(found, stop_on_margin, callback)
    result = falsify(problem, search=strategy, budget=budget, seed=seed, callback=callback,
                     check_gradient=check_gradient, gradient_check=checked, witnesses=witnesses,
                     warm_start=warm)
    if result.best is None:
        first = next((h.error for h in result.history if h.error), None)
        raise FalsifierError(f"{spec.path}: requirement {requirement!r}: none of the {result.simulations} "
                             f"simulation(s) succeeded" + (f"; the first failed with: {first}" if first else ""))
    verdict = Verdict(spec, requirement, problem, result, seed, margin=found if margin or stop else None,
                      margin_note=why, input_class=name or input_class(spec, problem)[1], margin_skipped=skipped,
                      stopped_on_margin=result.stop_reason.startswith(STOPPED_ON_MARGIN),
                      notes=said, warm_start=warm_paths)
    if out_dir is not None:
        from .report import write_artifacts
        with timing.phase("artifacts"):
            verdict.artifacts = write_artifacts(out_dir, spec, requirement, problem, result)
    return verdict
