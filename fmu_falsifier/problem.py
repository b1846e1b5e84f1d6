"""A falsification problem: a system, a requirement, and the boxes to search.

A :class:`Candidate` is one point of the search space: the searchable start values and the
whole input signal on the grid. :meth:`Problem.evaluate` simulates it and returns an
:class:`Evaluation` (robustness with its critical information, or the failure message).
Numerical failure is a result, not an exception: the search goes on.

>>> problem = Problem(system, Requirement.parse("always[30,35] (p >= 87 and p <= 87.5)"),
...                   InputSpace((InputRange("Fs", 3.99, 4.01, 4.0),), np.arange(3501) * 0.01))
>>> problem.evaluate(problem.nominal()).value                       # doctest: +SKIP
0.2063...
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np

from . import timing
from .errors import FalsifierError, FmuError
from .fmu.loops.sampled import simulate_sampled
from .fmu.protocol import System
from .signals import Candidate, InitialSpace, InputSpace, within
from .stl import Formula, Robustness, check_signals, horizon, parse, robustness
from .trace import Trace


def _first_non_finite(trace: Trace) -> tuple[str, float] | None:
    """The first signal (outputs, then states) with a NaN or infinite sample, and its time."""
    for names, arr in ((trace.output_names, trace.outputs), (trace.state_names, trace.states)):
        if arr.size and not np.isfinite(arr).all():
            i, k = np.argwhere(~np.isfinite(arr))[0]
            return names[i] if names else f"#{i}", float(trace.times[k])
    return None


@dataclass(frozen=True)
class Requirement:
    """A named STL requirement, parsed once."""

    name: str
    text: str
    formula: Formula
    description: str = ""

    @classmethod
    def parse(cls, text: str, name: str = "requirement", description: str = "") -> Requirement:
        return cls(name=name, text=text, formula=parse(text), description=description)


@dataclass(frozen=True)
class SimulationOptions:
    """How candidates are simulated: ``rk4`` (fixed step on the grid, exact discrete adjoint),
    ``dopri5`` (ode45's Dormand–Prince 5(4) with ``rtol``/``atol`` inside fixed pieces of the grid
    interval, no adjoint) or ``cvode`` (adaptive BDF with tolerances); the list is
    ``fmu_falsifier.fmu.system.SOLVERS``.

    ``step`` (seconds, optional): the RK4 step or dopri5's piece (either sets ``substeps`` per grid
    interval) or, for a co-simulation FMU, the communication step (the grid interval cut into equal pieces); a
    co-simulation FMU ignores ``solver``, ``rtol`` and ``atol`` (it integrates itself)."""

    solver: str = "rk4"
    rtol: float = 1e-6
    atol: float = 1e-8
    substeps: int = 1
    step: float | None = None
    # how the Jacobians of a gradient are kept, within this budget (fmu.linear.jacobian_storage; None: its default)
    gradient_memory_mb: float | None = None
    gradient_storage: str = "auto"
    #: ``"me"`` or ``"cs"``: simulate through that interface of the FMU; ``None``: the problem's. A search
    #: in co-simulation (fast, the FMU's own steps) is confirmed by integrating the model exchange twin
    #: of the same FMU with our solvers: an independent simulation, not a repetition of the FMU's steps
    interface: str | None = None


def _storage_options(opts: SimulationOptions, storage: str | None = None) -> dict:
    """The gradient-storage keywords for ``system.simulate`` (none when they are the defaults);
    ``storage`` replaces an ``auto`` gradient storage."""
    out = {}
    if opts.gradient_storage != "auto":
        out["gradient_storage"] = opts.gradient_storage
    elif storage is not None:
        out["gradient_storage"] = storage
    if opts.gradient_memory_mb is not None:
        out["gradient_memory_mb"] = opts.gradient_memory_mb
    return out


#: The solvers that step each grid interval in ``pieces()`` equal pieces (``step`` or ``substeps``).
FIXED_PIECES = ("rk4", "dopri5")
TIGHT = SimulationOptions(solver="cvode", rtol=1e-12, atol=1e-14)
#: How much finer than the search's the default confirmation of a co-simulation FMU steps.
CS_REFINEMENT = 10


def pieces(options: SimulationOptions, grid: float) -> int:
    """Into how many equal steps ``options`` cut one grid interval (``step``, else ``substeps``)."""
    if options.step is None:
        return max(1, int(options.substeps))
    return max(1, int(round(grid / options.step)))


def setting_document(options: SimulationOptions, interface: str, grid: float) -> dict[str, Any]:
    """What a setting really does with this FMU: ``{solver, rtol, atol, step}`` (JSON-ready).

    A co-simulation FMU integrates itself: the solver is ``"co-simulation"``, the tolerances are
    ``None`` and ``step`` is the communication step; dopri5's ``step`` is its piece (the longest step it
    takes), cvode's is ``None``."""
    h = grid / pieces(options, grid)
    interface = options.interface or interface
    if interface == "cs":
        return {"solver": "co-simulation", "rtol": None, "atol": None, "step": h}
    if options.solver == "rk4":
        return {"solver": "rk4", "rtol": None, "atol": None, "step": h}
    if options.solver == "dopri5":
        return {"solver": "dopri5", "rtol": options.rtol, "atol": options.atol, "step": h}
    return {"solver": options.solver, "rtol": options.rtol, "atol": options.atol, "step": None}


def _subsample(trace: Trace, m: int) -> Trace:
    """The samples of a trace on a grid refined ``m`` times, back on the coarse grid."""
    return Trace(times=trace.times[::m], states=trace.states[:, ::m], outputs=trace.outputs[:, ::m],
                 inputs=trace.inputs[:, ::m], state_names=trace.state_names, output_names=trace.output_names,
                 input_names=trace.input_names, info=trace.info, events=trace.events,
                 termination=trace.termination)


@dataclass(eq=False)
class Evaluation:
    """One simulated candidate: its robustness (NaN when the simulation failed)."""

    candidate: Candidate
    value: float
    robustness: Robustness | None = None
    trace: Trace | None = None
    error: str | None = None
    index: int = 0
    confirmed: bool | None = None
    confirmed_value: float | None = None
    #: one entry per confirmation setting: ``{solver, rtol, atol, step, robustness, holds, note}``
    confirmations: list[dict[str, Any]] | None = None

    @property
    def failed(self) -> bool:
        return self.error is not None

    @property
    def falsifying(self) -> bool:
        return not self.failed and self.value < 0


@dataclass(eq=False)
class Witnesses:
    """The simulations a run made besides its search's own evaluations.

    A margin's nominal run and vertex, the runs of a gradient's identification, a vertex jump: every
    whole simulation under the search's setting is recorded here by :meth:`Problem.watch`, so that the
    search takes it like its own candidates (its best, its history) and confirms it when it violates
    the requirement: no run says "held" after it saw a violation.

    The log also counts what the problem simulated while watched (``runs``) and how many runs it did
    not repeat because one was handed over (``reused``): the search counts the margin's simulations
    from it, and a handed-over run once."""

    pending: list[Evaluation] = field(default_factory=list)
    runs: int = 0
    linearized: int = 0   # of the runs, those that took Jacobians (a linearization each)
    reused: int = 0

    def add(self, ev: Evaluation) -> None:
        self.pending.append(ev)

    def take(self) -> list[Evaluation]:
        """The recorded evaluations, most negative first (the log is emptied)."""
        out = sorted(self.pending, key=lambda e: e.value)
        self.pending = []
        return out


#: The confirmation note of a re-simulation that repeats the search's trace exactly.
EXACT = "exact: nothing to integrate (no continuous states: every solver and step give the same trace)"
#: a re-simulation that repeats the trace bit for bit (on co-simulation, the FMU's own steps: our solver
#: and a finer communication step do not reach them)
EXACT_REPEATED = "exact: the re-simulation repeats the trace bit for bit"
EXACT_CS = EXACT_REPEATED + " (the FMU steps on its own: neither the solver nor the step reaches it)"


@dataclass(frozen=True, eq=False)
class Problem:
    """Everything a search needs; immutable and cheap to pass to worker processes' factories."""

    system: System
    requirement: Requirement
    inputs: InputSpace
    initial: InitialSpace = field(default_factory=InitialSpace)
    fixed_start: dict[str, float] = field(default_factory=dict)
    options: SimulationOptions = field(default_factory=SimulationOptions)
    #: the confirmation ensemble (one setting or several; the first is the primary one);
    #: ``None``: the FMU's default (:meth:`confirmation_settings`)
    confirm_options: SimulationOptions | tuple[SimulationOptions, ...] | None = None
    name: str = ""
    #: solver-robust search: a candidate's score is its worst (largest) robustness over the
    #: search's setting and every confirmation setting
    robust: bool = False
    #: near-miss confirmation: a candidate whose (non-negative) search robustness is below this
    #: margin is re-simulated under the primary confirmation setting too, and counts when it is
    #: violated there (the search's solver is a fast proxy whose error is about this margin)
    confirm_below: float = 0.0
    #: the declared input class (a bound :class:`~fmu_falsifier.parameterization.Parameterization`):
    #: a counterexample must be a member; ``None``: every signal on the grid within the input box
    input_class: Any = None

    def __post_init__(self) -> None:
        names = set(self.system.variable_names)
        check_signals(self.requirement.formula, names)
        t = self.inputs.times
        need = horizon(self.requirement.formula)
        if math.isfinite(need) and t[-1] - t[0] < need - 1e-9:
            raise FalsifierError(
                f"requirement {self.requirement.name!r} ({self.requirement.text}) needs a horizon of "
                f"{need:g} s but the simulation grid ends at {t[-1]:g} s")

    @property
    def times(self) -> np.ndarray:
        return self.inputs.times

    @property
    def interface(self) -> str:
        """``"me"`` or ``"cs"``: how the system is simulated."""
        return str(getattr(self.system, "interface", "me"))

    def confirmation_settings(self) -> tuple[SimulationOptions, ...]:
        """The confirmation ensemble, defaults resolved: a model-exchange FMU is confirmed by CVode
        at rtol 1e-12, a co-simulation-only one at a communication step 10x finer than the search's
        (also every setting of a co-simulation FMU that names no ``step``)."""
        opts = self.confirm_options
        settings = (TIGHT,) if opts is None else (opts,) if isinstance(opts, SimulationOptions) else tuple(opts)
        if self.interface == "cs":  # the FMU integrates itself: only the communication step can change
            grid = float(self.times[1] - self.times[0])
            finer = grid / (pieces(self.options, grid) * CS_REFINEMENT)
            settings = tuple(s if s.step is not None or (s.interface or "cs") != "cs" else replace(s, step=finer)
                             for s in settings)
        return settings

    def system_for(self, options: SimulationOptions) -> System:
        """The system that simulates under ``options``: the problem's, or (``options.interface`` names the
        other one) the same FMU opened through that interface, once per problem."""
        iface = options.interface
        if iface is None or iface == self.interface:
            return self.system
        twins = self.__dict__.setdefault("twins", {})
        if iface not in twins:
            reopen = getattr(self.system, "with_interface", None)
            if reopen is None:
                raise FalsifierError(f"the system {self.system.name!r} cannot be opened again through the "
                                     f"{'model-exchange' if iface == 'me' else 'co-simulation'} interface")
            twins[iface] = reopen(iface)
        return twins[iface]

    def setting_document(self, options: SimulationOptions) -> dict[str, Any]:
        """``{solver, rtol, atol, step}`` of a setting as it applies to this FMU."""
        return setting_document(options, self.interface, float(self.times[1] - self.times[0]))

    def nominal(self) -> Candidate:
        return Candidate(self.initial.nominal(), self.inputs.nominal(), origin="nominal")

    def in_class(self, candidate: Candidate) -> bool:
        """Whether ``candidate`` lies in the declared input class (and its start values in their box):
        only such a candidate can be a counterexample."""
        x0 = np.asarray(candidate.x0, dtype=float)
        if x0.shape != (len(self.initial.ranges),) or np.shape(candidate.w) != self.inputs.shape:
            return False
        if self.input_class is not None:
            return bool(self.input_class.contains(candidate))
        return (within(x0, self.initial.lower, self.initial.upper)
                and within(candidate.w, self.inputs.lower[:, None], self.inputs.upper[:, None]))

    # -- what every simulation of a run may witness --------------------------------------------------------
    def watch(self, log: Witnesses | None) -> Witnesses | None:
        """Record every full-horizon simulation under the search's setting that violates the requirement
        into ``log`` (``None``: stop recording); returns the log recorded into before."""
        before = self.__dict__.get("witnesses")
        self.__dict__["witnesses"] = log
        return before

    @property
    def witnesses(self) -> Witnesses | None:
        """The log :meth:`watch` records into (``None``: none)."""
        return self.__dict__.get("witnesses")

    def _witness(self, ev: Evaluation, options: SimulationOptions | None) -> None:
        log = self.witnesses
        if log is None or ev.failed:
            return
        if options is not None and options != self.options:   # a confirmation's setting: not a candidate
            return
        log.add(ev)

    def offered(self, candidate: Candidate) -> bool:
        """Whether a run of ``candidate`` is handed over (:meth:`hand_over`) to the next simulation of it."""
        return (self.offers("trace", self.run_key(candidate, None, "stages", 1))
                or self.offers("plain trace", self.run_key(candidate, None, None, 1)))

    # -- hand-over of a finished run to the next simulation ----------------------------------------
    def hand_over(self, what: str, key: tuple, value: Any) -> None:
        """Offer ``value`` (a trace, a computed result) to the next :meth:`take_over` of ``what``: that
        call gets it when it asks with an equal ``key``, and drops it otherwise (one-shot: nothing is
        kept longer than until the next request of its kind)."""
        self.__dict__.setdefault("handed_over", {})[what] = (key, value)

    def offers(self, what: str, key: tuple) -> bool:
        """Whether :meth:`take_over` of ``what`` with ``key`` would get a value (the offer stays)."""
        offer = self.__dict__.get("handed_over", {}).get(what)
        return offer is not None and _same_key(offer[0], key)

    def take_over(self, what: str, key: tuple) -> Any:
        """The value :meth:`hand_over` offered for ``what`` under an equal ``key`` (else ``None``); the
        offer is gone either way."""
        offer = self.__dict__.get("handed_over", {}).pop(what, None)
        return offer[1] if offer is not None and _same_key(offer[0], key) else None

    def run_key(self, candidate: Candidate, options: SimulationOptions | None, linearize: str | None,
                stride: int) -> tuple:
        """What determines a simulation of ``candidate``: the FMU is reset and initialized for every run,
        so two runs with equal keys repeat each other bit for bit (what ``SearchContext.gradient`` checks)."""
        return (candidate.x0, candidate.w, options or self.options, linearize, int(stride))

    def start_values(self, candidate: Candidate) -> dict[str, float]:
        return {**self.fixed_start, **self.initial.as_dict(candidate.x0)}

    @timing.timed("simulation")
    def simulate(self, candidate: Candidate, options: SimulationOptions | None = None,
                 linearize: str | None = None, stride: int = 1, until: int | None = None,
                 storage: str | None = None, record: bool = True) -> Trace:
        """Simulate one candidate; ``linearize`` = ``"grid"`` takes the Jacobians at every
        ``stride``-th grid point (and the last) during the run (continuous adjoint), ``"stages"``
        at every RK4 stage (discrete adjoint), ``"sampled"`` also through the discrete states'
        updates (:mod:`fmu_falsifier.fmu.loops.sampled`).

        ``until`` (a grid index) ends the run at that grid point, for a reader of nothing later (the
        gradient check reads the critical sample only): a fixed-step run (RK4, dopri5 in its pieces,
        co-simulation steps) is the same up to there, step for step. CVode's steps depend on what
        follows, so a CVode run is never cut. ``storage`` overrides the options' gradient storage where
        they leave it to ``auto`` (the margin asks for ``jacobian_storage.PREFER_DENSE``).

        A run handed over by :meth:`hand_over` (``"trace"``, the key of :meth:`run_key`) is returned instead
        of repeating it: the margin hands its linearized nominal run to the search's first evaluation.

        With a :meth:`watch` log, a whole run (not cut by ``until``) that violates the requirement is
        recorded there (``record=False``: the caller evaluates it itself)."""
        log = self.witnesses
        handed = self.take_over("trace" if linearize else "plain trace",
                                self.run_key(candidate, options, linearize, stride))
        if handed is not None:
            if log is not None:
                log.reused += 1
            return handed
        trace = self._run(candidate, options, linearize, stride, until, storage)
        if log is not None:
            log.runs += 1
            log.linearized += linearize is not None
            if record and (until is None or len(trace.times) == len(self.times)):
                self._witness(self._monitor(candidate, trace), options)
        return trace

    def _run(self, candidate: Candidate, options: SimulationOptions | None, linearize: str | None,
             stride: int, until: int | None, storage: str | None) -> Trace:
        opts = options or self.options
        if self.inputs.has_integer or self.initial.has_integer:  # integer ranges: round inside the box
            candidate = Candidate(self.initial.project(candidate.x0), self.inputs.project(candidate.w),
                                  candidate.params, candidate.origin)
        times, w = self.times, candidate.w
        if until is not None and linearize is None and opts.solver != "cvode" and 1 <= until < len(times) - 1:
            times, w = times[: until + 1], w[:, : until + 1]
        if linearize == "sampled":  # discrete controller states too (fmu_falsifier.fmu.loops.sampled)
            if opts.solver != "rk4":
                raise FalsifierError("linearize='sampled' differentiates the fixed-step RK4 simulation; "
                                     f"the problem's solver is {opts.solver!r}")
            return simulate_sampled(self.system, dict(zip(self.inputs.names, w, strict=True)),
                                    times, start=self.start_values(candidate), substeps=opts.substeps,
                                    initial_states=self.initial.names)
        n = len(times)
        m = pieces(opts, float(times[1] - times[0]))
        system = self.system_for(opts)
        if system.interface == "cs" and m > 1:  # a finer communication step: the grid refined m times
            if linearize is not None:
                raise FalsifierError("co-simulation FMUs cannot be linearized along a trajectory")
            fine = np.append((times[:-1, None] + np.diff(times)[:, None] * np.arange(m) / m).ravel(), times[-1])
            wf = np.repeat(w, m, axis=1)[:, : len(fine)]
            wf[:, -1] = w[:, -1]
            tr = system.simulate(dict(zip(self.inputs.names, wf, strict=True)), fine,
                                 start=self.start_values(candidate))
            return _subsample(tr, m)
        grid = np.unique(np.append(np.arange(0, n, max(1, int(stride))), n - 1))
        return system.simulate(
            dict(zip(self.inputs.names, w, strict=True)), times,
            start=self.start_values(candidate), solver=opts.solver, rtol=opts.rtol, atol=opts.atol,
            substeps=m if opts.solver in FIXED_PIECES else opts.substeps, record_stages=linearize == "stages",
            jacobians_at=None if linearize is None else (grid if linearize == "grid" else [n - 1]),
            **_storage_options(opts, storage))

    def evaluate(self, candidate: Candidate, options: SimulationOptions | None = None,
                 linearize: str | None = None, stride: int = 1, record: bool = True) -> Evaluation:
        """Simulate and monitor; a failed simulation or a NaN becomes a failed evaluation.

        A violating evaluation under the search's setting goes to the :meth:`watch` log too
        (``record=False``: the caller, the search's own evaluation, takes care of it)."""
        try:
            trace = self.simulate(candidate, options, linearize, stride, record=False)
        except FmuError as exc:
            return Evaluation(candidate, math.nan, error=str(exc))
        ev = self._monitor(candidate, trace)
        if record:
            self._witness(ev, options)
        return ev

    def _monitor(self, candidate: Candidate, trace: Trace) -> Evaluation:
        """The evaluation of a simulated candidate: its robustness, or why there is none."""
        bad = _first_non_finite(trace)
        if bad is not None:
            name, t = bad
            return Evaluation(candidate, math.nan, trace=trace,
                              error=f"the simulation produced a NaN or infinite value of {name!r} at t={t:g}")
        rob = robustness(self.requirement.formula, trace)
        if math.isnan(rob.value):
            return Evaluation(candidate, math.nan, trace=trace, error="the robustness is NaN")
        return Evaluation(candidate, float(rob.value), robustness=rob, trace=trace)

    @timing.timed("confirmation", absorb=True)
    def confirm(self, ev: Evaluation, settings: Sequence[SimulationOptions] | None = None
                ) -> tuple[list[dict[str, Any]], int]:
        """Re-simulate an evaluated candidate under every confirmation setting (or ``settings``).

        Returns one entry per setting, ``{solver, rtol, atol, step, robustness, holds, note}``
        (``holds``: the robustness is negative there; ``None`` when the setting could not confirm:
        it is the search's own setting, or its simulation failed), and how many simulations that
        took. A re-simulation that repeats the search's trace bit for bit confirms it: the trace
        does not depend on the solver (:data:`EXACT`); so does the search's own setting when the
        FMU has nothing to integrate (model exchange without continuous states)."""
        entries: list[dict[str, Any]] = []
        runs = 0
        search = self.setting_document(self.options)
        for options in self.confirmation_settings() if settings is None else settings:
            doc: dict[str, Any] = {**self.setting_document(options), "robustness": None, "holds": None,
                                   "note": None}
            entries.append(doc)
            if doc == {**search, "robustness": None, "holds": None, "note": None}:
                if self.integrates_nothing:   # every setting gives the same trace: the search's is exact
                    doc["robustness"] = ev.value
                    doc["holds"] = ev.value < 0
                    doc["note"] = EXACT
                else:
                    doc["note"] = "the search's own setting: it cannot differ from the search, not a confirmation"
                continue
            other = self.evaluate(ev.candidate, options=options, record=False)
            runs += 1
            if other.failed:
                doc["note"] = f"the simulation failed: {other.error}"
            elif ev.trace is not None and other.trace is not None and \
                    other.trace.outputs.shape == ev.trace.outputs.shape and \
                    np.array_equal(other.trace.outputs, ev.trace.outputs) and \
                    np.array_equal(other.trace.states, ev.trace.states, equal_nan=True):
                # the re-simulation agrees: the trace does not depend on the solver or the step (no
                # continuous states, or a co-simulation FMU stepping on its own): it confirms
                doc["robustness"] = other.value
                doc["holds"] = other.value < 0
                system = self.system_for(options)
                doc["note"] = EXACT if not system.state_names and system.interface == "me" else \
                    EXACT_CS if system is self.system and system.interface == "cs" else EXACT_REPEATED
            else:
                doc["robustness"] = other.value
                doc["holds"] = other.value < 0
        return entries, runs

    @property
    def integrates_nothing(self) -> bool:
        """A model-exchange FMU without continuous states: every solver gives the same trace."""
        return self.system.interface == "me" and not self.system.state_names

    def describe(self) -> dict[str, Any]:
        return {"name": self.name, "requirement": self.requirement.text,
                "inputs": {r.name: [r.lower, r.upper] for r in self.inputs.inputs},
                "initial": {r.name: [r.lower, r.upper] for r in self.initial.ranges},
                "horizon": float(self.times[-1]), "grid": float(self.times[1] - self.times[0])}


def _same_key(a: tuple, b: tuple) -> bool:
    """Two run keys are equal (arrays element by element)."""
    if len(a) != len(b):
        return False
    return all(np.array_equal(x, y) if isinstance(x, np.ndarray) or isinstance(y, np.ndarray) else x == y
               for x, y in zip(a, b, strict=True))
