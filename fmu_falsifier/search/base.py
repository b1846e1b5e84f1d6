"""The search protocol: the driver owns the loop, the budget and the verdict.

Strategies are immutable configuration objects. ``falsify`` builds a :class:`SearchContext`
(budget counters, seeded RNG, the best evaluation so far) and calls ``strategy.run(ctx)``.
A strategy asks the context to evaluate candidates; the context counts every simulation,
confirms a negative robustness by a re-simulation at tight tolerance, and ends the search by
raising :class:`~fmu_falsifier.errors.Falsified` or :class:`~fmu_falsifier.errors.BudgetExhausted`
— which the driver catches. So every strategy respects the budget and stops at the first
confirmed falsification without code of its own for it. The confirmation is an ensemble of
settings (:meth:`Problem.confirm <fmu_falsifier.problem.Problem.confirm>`): a counterexample counts
when it holds under the first; with ``problem.robust`` every candidate is scored by its worst
(largest) robustness over the search's setting and the ensemble; with ``problem.confirm_below``
a near miss (a robustness below that margin under the search's fast setting) is re-simulated
under the primary setting too and counts when it is violated there.

Samplers (uniform random, simulated annealing, CMA-ES, ...) implement the :class:`Sampler`
ask/tell protocol so that hybrids can interleave them with the local search.
"""

from __future__ import annotations

import abc
import math
import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from ..budget import Budget, Counters
from ..errors import BudgetExhausted, Falsified, FmuError
from ..fmu.loops.sampled import DiscreteStructure, simulate_sampled
from ..gradients import Gradient, gradient, searched_inputs
from ..gradients.sampled import sampled_gradient
from ..gradients.self_check import SelfCheck
from ..problem import Candidate, Evaluation, Problem, Witnesses
from .warm import evaluate_warm_starts


@dataclass
class HistoryEntry:
    index: int
    value: float
    best: float
    seconds: float
    origin: str
    error: str | None = None


class SearchContext:
    """What a running strategy sees: evaluate, differentiate (:meth:`gradient`), the RNG, the best."""

    def __init__(self, problem: Problem, budget: Budget, seed: int | None,
                 callback: Callable[[Evaluation], None] | None = None, confirm: bool = True,
                 check_gradient: bool = True, gradient_check: SelfCheck | None = None,
                 witnesses: Witnesses | None = None, warm_start: Sequence[Candidate] = ()) -> None:
        self.problem = problem
        #: candidates simulated before the search (:mod:`~fmu_falsifier.search.warm`), and the best of them
        self.warm_start = tuple(warm_start)
        self.warm_best: Evaluation | None = None
        #: the run's other violating simulations (:class:`~fmu_falsifier.problem.Witnesses`), taken and
        #: confirmed like the search's own candidates (:meth:`take_witnesses`)
        self.witnesses = witnesses if witnesses is not None else Witnesses()
        #: violating simulations that were not counterexamples: outside the declared input class
        self.outside_class = 0
        #: check a gradient against differences of the simulation before its first use (``False``:
        #: trust it unchecked, for a user who ran ``gradcheck``)
        self.check_gradient = check_gradient
        #: the run's check of its gradient (:mod:`fmu_falsifier.gradients.self_check`; ``None``: none yet)
        self.gradient_check = gradient_check
        self.counters = Counters(budget)
        if witnesses is not None and witnesses.runs:   # what ran before the search (the margin: its nominal,
            self.counters.simulations += witnesses.runs   # check and vertex), on this run's bill
            self.counters.linearizations += witnesses.linearized
        elif gradient_check is not None:   # a check taken before the search, on this run's bill
            self.counters.simulations += gradient_check.simulations
        self.rng = np.random.default_rng(seed)
        self.best: Evaluation | None = None
        self.history: list[HistoryEntry] = []
        self.unconfirmed: list[Evaluation] = []
        self.callback = callback
        self.confirm = confirm
        self.falsification: Evaluation | None = None
        #: what strategies report beyond the counters (``Result.extra``), e.g. the gradient used
        self.extra: dict[str, Any] = {}

    # -- evaluation ---------------------------------------------------------------------------
    def evaluate(self, candidate: Candidate, linearize: str | None = None, stride: int = 1) -> Evaluation:
        """Simulate one candidate (counted); raise when the budget is spent or it falsifies.

        ``linearize`` (``"grid"`` or ``"stages"``) also takes the Jacobians during the run (counted
        as one linearization) so that the local search can differentiate it.
        """
        self.take_witnesses()
        self.counters.check()
        reused = self.witnesses.reused
        ev = self.problem.evaluate(candidate, linearize=linearize, stride=stride, record=False)
        fresh = self.witnesses.reused == reused   # a run handed over (the margin's) is counted already
        self.counters.simulations += fresh
        if self.problem.robust and not ev.failed:
            self._worst_over_ensemble(ev)
        if linearize is not None:
            self.counters.linearizations += fresh
            storage = ev.trace.info.get("gradient_storage") if ev.trace is not None else None
            if storage and storage not in self.counters.gradient_storage:
                self.counters.gradient_storage.append(storage)
        self._record(ev)
        return ev

    def _record(self, ev: Evaluation) -> None:
        """Count an evaluation into the history and the best, and confirm it when it violates (or
        nearly does, ``confirm_below``). A candidate outside the declared input class is never the
        best nor a counterexample (:meth:`Problem.in_class <fmu_falsifier.problem.Problem.in_class>`)."""
        ev.index = self.counters.simulations
        member = ev.failed or self.problem.in_class(ev.candidate)
        if ev.failed:
            self.counters.failed_simulations += 1
        elif not member:
            self.outside_class += 1
        elif self.best is None or ev.value < self.best.value:
            self.best = ev
        best = self.best.value if self.best is not None else math.nan
        self.history.append(HistoryEntry(ev.index, ev.value, best, self.counters.seconds,
                                         ev.candidate.origin, ev.error))
        if self.callback is not None:
            self.callback(ev)
        if not member:
            return
        if ev.falsifying:
            self._confirm(ev)
        elif self.confirm and not ev.failed and not self.problem.robust and ev.value < self.problem.confirm_below:
            self._confirm_near_miss(ev)

    def take_witnesses(self) -> None:
        """Take the run's other simulations (:class:`~fmu_falsifier.problem.Witnesses`: a margin's nominal
        run and vertex, a gradient's identification runs, ...) like the search's own candidates, the
        most negative first, confirming those that violate (each was counted by whoever simulated it)."""
        for ev in self.witnesses.take():
            if not ev.falsifying and self.problem.offered(ev.candidate):
                continue   # handed over to the search's next evaluation of it: taken there, once
            if self.problem.robust:
                self._worst_over_ensemble(ev)
            self._record(ev)

    def _worst_over_ensemble(self, ev: Evaluation) -> None:
        """Solver-robust search: the score becomes the worst robustness for the falsifier, the
        largest over the search's setting and every confirmation setting (each a simulation, counted
        as one), so a negative score is negative under every setting."""
        entries, runs = self.problem.confirm(ev)
        self.counters.simulations += runs
        ev.confirmations = entries
        failed = [e["note"] for e in entries if e["robustness"] is None and e["note"].startswith("the simulation")]
        if failed:
            ev.value, ev.error = math.nan, failed[0]
            return
        ev.value = max([ev.value, *(e["robustness"] for e in entries if e["robustness"] is not None)])

    def _confirm(self, ev: Evaluation) -> None:
        """A negative robustness counts when its primary (first) confirmation setting holds too;
        every setting of the ensemble is simulated (counted as confirmations) and reported."""
        if not self.confirm:
            ev.confirmed = True
            ev.confirmed_value = ev.value
            ev.confirmations = []
            self.falsification = ev
            raise Falsified()
        if ev.confirmations is None:  # a robust search has them already
            ev.confirmations, runs = self.problem.confirm(ev)
            self.counters.confirmations += runs
        primary = ev.confirmations[0]
        ev.confirmed_value = primary["robustness"]
        ev.confirmed = primary["holds"] is True
        if ev.confirmed:
            self.falsification = ev
            raise Falsified()
        self.unconfirmed.append(ev)

    def _confirm_near_miss(self, ev: Evaluation) -> None:
        """A candidate within ``problem.confirm_below`` of violation under the search's setting:
        re-simulated under the primary setting first (one confirmation), under the rest of the
        ensemble only when it is violated there; then it counts like a confirmed negative."""
        settings = self.problem.confirmation_settings()
        entries, runs = self.problem.confirm(ev, settings[:1])
        self.counters.confirmations += runs
        if entries[0]["holds"] is True and len(settings) > 1:
            more, runs = self.problem.confirm(ev, settings[1:])
            self.counters.confirmations += runs
            entries += more
        ev.confirmations = entries
        ev.confirmed_value = entries[0]["robustness"]
        ev.confirmed = entries[0]["holds"] is True
        if ev.confirmed:
            self.falsification = ev
            raise Falsified()

    def check(self) -> None:
        """Raise if the budget is spent (for strategies doing work between evaluations); first confirm
        what the run's other simulations witnessed (:meth:`take_witnesses`)."""
        self.take_witnesses()
        self.counters.check()

    # -- differentiation ----------------------------------------------------------------------
    def gradient(self, ev: Evaluation, *, mode: str = "sampled", cost: str = "robustness",
                 memory: float | None = None, structure: DiscreteStructure | Mapping | None = None,
                 initial: bool = True) -> Gradient:
        """The gradient at an evaluated (plainly simulated) candidate, by one more run with the probes.

        A search that simulates its candidates plainly and differentiates only the accepted ones
        calls this: the re-run (counted as a linearization, not a simulation) is checked to repeat the
        evaluated trajectory bit for bit. ``mode="sampled"`` simulates only up to t* and probes only
        where the sweep goes (back to t* - ``memory``, or to t_0); ``"discrete"`` records the stage
        Jacobians (frozen z). ``initial``: also differentiate with respect to the searched start values.
        """
        problem = self.problem
        self.check()
        if isinstance(structure, Mapping):  # from a spec: {derivatives = [...], update = [...], outputs = [...]}
            structure = DiscreteStructure(**{k: tuple(v) for k, v in structure.items()})
        inits = problem.initial.names if initial else ()
        if mode == "sampled":
            ks = int(ev.robustness.critical_index)
            times = problem.times[: max(ks, 1) + 1]
            lo = 0 if memory is None else int(np.searchsorted(times, times[ks] - memory - 1e-12))
            if inits:
                lo = 0  # the start values act through the whole sweep
            inputs = dict(zip(problem.inputs.names, ev.candidate.w[:, : len(times)], strict=True))
            tr = simulate_sampled(problem.system, inputs, times, start=problem.start_values(ev.candidate),
                                  substeps=problem.options.substeps, initial_states=inits, structure=structure,
                                  window=(lo, ks))
        else:
            tr = problem.simulate(ev.candidate, linearize="stages", record=False)   # a re-run of ev
        self.counters.linearizations += 1
        if not np.array_equal(tr.outputs, ev.trace.outputs[:, : tr.outputs.shape[1]]):
            raise FmuError("the linearizing re-simulation differs from the evaluated one "
                           "(the FMU is not deterministic)", fmu=problem.system.name)
        if mode == "sampled":
            g = searched_inputs(sampled_gradient(tr, ev.robustness, cost=cost, initial_states=inits,
                                                 memory=None if inits else memory, scaled=True),
                                tr, problem.inputs.names)
            dw = np.zeros_like(ev.candidate.w)
            dw[:, : g.dw.shape[1]] = g.dw
            dx0 = g.dx0 if inits else np.zeros(0)
            return Gradient(g.cost, dx0, dw, g.mode, g.cost_kind, g.critical_index)
        return searched_inputs(gradient(tr, ev.robustness, mode=mode, cost=cost, initial_states=inits),
                               tr, problem.inputs.names)

    def stagnation_tracker(self, patience: int) -> StagnationTracker:
        return StagnationTracker(patience)


@dataclass
class StagnationTracker:
    """Counts evaluations since the last improvement of the best robustness (for hybrids)."""

    patience: int
    best: float = math.inf
    since: int = 0

    def update(self, value: float) -> bool:
        """Record one value; True when ``patience`` values in a row did not improve."""
        if math.isfinite(value) and value < self.best:
            self.best, self.since = value, 0
        else:
            self.since += 1
        return self.since >= self.patience


class Strategy(abc.ABC):
    """A search strategy: immutable configuration; ``run`` does the search through ``ctx``."""

    name: str = "strategy"

    @abc.abstractmethod
    def run(self, ctx: SearchContext) -> None:
        """Search until done; ``ctx.evaluate`` raises to end the run early."""


class Sampler(abc.ABC):
    """An ask/tell global sampler over the problem's parameterized input space."""

    name: str = "sampler"

    @abc.abstractmethod
    def start(self, ctx: SearchContext) -> SamplerState:
        """A fresh sampler state for one run (seeded from ``ctx.rng``)."""


class SamplerState(abc.ABC):
    @abc.abstractmethod
    def ask(self) -> Candidate:
        """The next candidate to evaluate."""

    @abc.abstractmethod
    def tell(self, candidate: Candidate, evaluation: Evaluation) -> None:
        """Its evaluation (failed evaluations have ``value`` NaN)."""


@dataclass(frozen=True)
class SamplerSearch(Strategy):
    """Run a sampler alone until the budget is spent or it falsifies."""

    sampler: Sampler

    @property
    def name(self) -> str:  # type: ignore[override]
        return self.sampler.name

    def run(self, ctx: SearchContext) -> None:
        state = self.sampler.start(ctx)
        while True:
            cand = state.ask()
            state.tell(cand, ctx.evaluate(cand))


@dataclass
class Result:
    """The outcome of one falsification run."""

    falsified: bool
    best: Evaluation | None
    simulations: int
    failed_simulations: int
    linearizations: int
    wall_seconds: float
    seed: int | None
    method: str
    stop_reason: str
    history: list[HistoryEntry] = field(default_factory=list)
    unconfirmed: list[Evaluation] = field(default_factory=list)
    confirmed_robustness: float | None = None
    extra: dict[str, Any] = field(default_factory=dict)
    gradient_storage: str | None = None   # dense, sparse, recompute (joined by + if several ran)
    #: the re-simulations under the confirmation settings (not in ``simulations``)
    confirmation_simulations: int = 0
    #: the run's check of its gradient (``None``: no gradient was used, or the check was switched off)
    gradient_check: SelfCheck | None = None

    @property
    def robustness(self) -> float:
        return self.best.value if self.best is not None else math.nan

    @property
    def confirmations(self) -> list[dict[str, Any]]:
        """One entry per confirmation setting: the counterexample's, else the most negative
        unconfirmed candidate's, else none (nothing was re-simulated)."""
        if self.falsified and self.best is not None:
            return list(self.best.confirmations or [])
        if self.unconfirmed:
            return list(min(self.unconfirmed, key=lambda e: e.value).confirmations or [])
        return []

    @property
    def counterexample(self) -> Candidate | None:
        return self.best.candidate if self.falsified and self.best is not None else None

    def summary(self) -> dict[str, Any]:
        """The JSON contract of ``fmu-falsify run --json``."""
        rob = self.best.robustness if self.best is not None else None
        return {
            "falsified": self.falsified,
            "robustness": None if self.best is None else float(self.best.value),
            "confirmed_robustness": self.confirmed_robustness,
            "confirmations": self.confirmations,
            "critical_time": None if rob is None or rob.critical_time is None else float(rob.critical_time),
            "critical_predicate": None if rob is None else rob.critical_predicate_text,
            "simulations": self.simulations,
            "failed_simulations": self.failed_simulations,
            "linearizations": self.linearizations,
            "confirmation_simulations": self.confirmation_simulations,
            "wall_seconds": self.wall_seconds,
            "method": self.method,
            "seed": self.seed,
            "stop_reason": self.stop_reason,
            "gradient_storage": self.gradient_storage,
            "gradient_check": None if self.gradient_check is None else self.gradient_check.as_dict(),
        }


def falsify(problem: Problem, *, search: Strategy, budget: Budget | None = None, seed: int | None = 0,
            callback: Callable[[Evaluation], None] | None = None, confirm: bool = True,
            check_gradient: bool = True, gradient_check: SelfCheck | None = None,
            witnesses: Witnesses | None = None, warm_start: Sequence[Candidate] = ()) -> Result:
    """Search for a falsifying candidate of ``problem`` with ``search`` within ``budget``.

    Stops at the first negative robustness that a re-simulation under the primary confirmation
    setting confirms (with ``problem.confirm_below``, also at the first near miss that is violated
    there). A gray-box strategy checks its gradient before its first use (``check_gradient``);
    ``gradient_check`` is a check already taken for this problem (the margin's), reused and counted.

    Every whole simulation the run makes through ``problem`` besides the search's own evaluations (a
    gradient's difference runs, a vertex jump, ...) is watched too: one that violates the requirement is
    confirmed and, confirmed, is the counterexample. ``witnesses``: what was recorded before the search
    (the margin's runs, :meth:`Problem.watch <fmu_falsifier.problem.Problem.watch>`), taken first.
    ``warm_start``: candidates simulated before the search, the best of them where it starts
    (:mod:`~fmu_falsifier.search.warm`).
    """
    budget = budget or Budget()
    ctx = SearchContext(problem, budget, seed, callback, confirm, check_gradient, gradient_check, witnesses,
                        warm_start)
    t0 = time.perf_counter()
    before = problem.watch(ctx.witnesses)
    try:
        try:
            ctx.take_witnesses()
            evaluate_warm_starts(ctx)
            search.run(ctx)
            reason = "search converged"
        except Falsified:
            reason = "falsified"
        except BudgetExhausted as exc:
            reason = str(exc)
        if ctx.falsification is None:   # what the search's last steps witnessed, confirmed past its budget
            try:
                ctx.take_witnesses()
            except Falsified:
                reason = "falsified"
    finally:
        problem.watch(before)
    if ctx.outside_class:
        ctx.extra["outside_class"] = ctx.outside_class
    best = ctx.falsification or ctx.best
    return Result(
        falsified=ctx.falsification is not None, best=best, simulations=ctx.counters.simulations,
        failed_simulations=ctx.counters.failed_simulations, linearizations=ctx.counters.linearizations,
        wall_seconds=time.perf_counter() - t0, seed=seed, method=getattr(search, "name", "search"),
        stop_reason=reason, history=ctx.history, unconfirmed=ctx.unconfirmed,
        confirmed_robustness=None if ctx.falsification is None else ctx.falsification.confirmed_value,
        gradient_storage="+".join(ctx.counters.gradient_storage) or None,
        confirmation_simulations=ctx.counters.confirmations, gradient_check=ctx.gradient_check,
        extra=ctx.extra)
