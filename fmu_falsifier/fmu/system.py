"""``FmuSystem``: an FMI 2.0 or 3.0 FMU opened once and simulated many times.

>>> sc = FmuSystem("fmus/build/SteamCondenser.fmu")                      # doctest: +SKIP
>>> tr = sc.simulate({"Fs": 4.0}, np.arange(3501) * 0.01)               # doctest: +SKIP
>>> lin = sc.linearize(tr, times=[0.0, 10.0, 30.0])                     # doctest: +SKIP
>>> lin.to_statespace(0)                                                # doctest: +SKIP

Model exchange is the main path (the harness owns the integration, so it can linearize where
it needs to); co-simulation works too. Capabilities are read from the model description."""

from __future__ import annotations

import warnings
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np

from ..errors import FalsifierError, FmuError, SignalError
from ..names import did_you_mean
from ..trace import Trace
from . import SOLVERS
from .archive import open_archive
from .fmi2.instance import Fmi2Instance
from .fmi3.instance import Fmi3Instance
from .fmi3.support import refuse_unsupported
from .hybrid import event_probes, events
from .instance import Buffers, Instance
from .linear import adjoint_storage, jacobian, jacobian_storage, nonsmooth
from .linear.adjoint_storage import STORAGE as ADJOINT
from .linear.adjoint_storage import AdjointStages
from .linear.linearization import Linearization
from .loops.cosim import run_cs
from .loops.integrate import MeLoop, RunRequest
from .protocol import VariableNames
from .variables import integer_limits_problem, read_structure, read_variables, start_number, structural_refusal

CROSS_CHECK_RTOL = 1e-5


def refuse_linearization(solver: str, stages: bool, grid: bool) -> None:
    """Raise when a model-exchange run of ``solver`` cannot give the Jacobians asked for: the stage
    Jacobians of the exact adjoint exist for RK4 only (a CVode run would hand back an unfilled
    buffer), and a dopri5 run gives none (gradients stay rk4/cvode)."""
    if stages and solver != "rk4":
        raise FalsifierError(f"record_stages (the exact adjoint's stage Jacobians, gradients) needs solver "
                             f"'rk4': a {solver!r} run has no RK4 stages")
    if grid and solver == "dopri5":
        raise FalsifierError("linearizing along a trajectory (jacobians_at, linearize, gradients) needs "
                             "solver 'rk4' or 'cvode', not 'dopri5'")


class SegmentReplay:
    """Re-simulates grid steps ``a..b-1`` of a run from its checkpoint at ``a`` with the stage Jacobians
    on (the ``recompute`` storage's backward pass). The checkpoint is the FMU state taken at ``a``
    during the run (``fmi2GetFMUstate``) or, for an FMU without it and a run without events, a fresh
    initialization put at the recorded grid state. Either way the replay repeats the run's RK4
    arithmetic from the same state, inputs and discrete state, so its Jacobians are the run's."""

    def __init__(self, system: FmuSystem, req: RunRequest, start: Mapping[str, float], states: np.ndarray,
                 inner: str, checkpoints: dict[int, tuple]) -> None:
        self.system, self.req, self.start, self.states, self.inner = system, req, dict(start), states, inner
        self.checkpoints = checkpoints
        self.replays = 0

    def __call__(self, a: int, b: int):
        req, sys = self.req, self.system
        self.replays += 1
        base = max((k for k in self.checkpoints if k <= a), default=None)
        if base is not None:
            state, next_event = self.checkpoints[base]
            sys.instance.lifecycle("set_fmu_state", state)
            sys.mark_used()
            sys.run_id += 1   # the instance holds this run's state: other traces' stage points must notice
        else:
            base = a
            _, next_event = sys.initialize(float(req.times[0]), float(req.times[-1]), self.start, req.w[:, 0], None)
        sub = replace(req, times=req.times[base:b + 1], w=req.w[:, base:b + 1], jac_at=None, jac_stages=True,
                      storage=self.inner, grid_storage="dense", checkpoint_every=0,
                      pattern=req.pattern if self.inner == "sparse" else None)
        res = MeLoop(sys, sys.instance, sys.buffers).run(sub, self.states[:, base].copy(), next_event)
        if not self.checkpoints and res.events:
            raise FmuError(f"an event while replaying grid steps {a}..{b - 1} for the gradient; without "
                           "FMU state checkpoints the recompute storage needs a run without events", fmu=sys.name)
        st = res.stages
        if base < a:
            st.h, st.jac = st.h[a - base:], st.jac[a - base:]
        return st


@dataclass(frozen=True)
class Capabilities:
    model_exchange: bool
    co_simulation: bool
    directional_derivatives: bool
    fmu_state: bool
    adjoint_derivatives: bool = False

    def as_dict(self) -> dict:
        return dict(self.__dict__)


#: the directional derivatives of each FMI version (what a failure of them is recognised by)
DIRECTIONAL = ("fmi2GetDirectionalDerivative", "fmi3GetDirectionalDerivative")


class FmuSystem(VariableNames):
    """An FMU as a closed-loop system: named inputs, outputs, states and start values (an
    :class:`~fmu_falsifier.fmu.protocol.InProcessSystem`: ``in_process`` is true)."""

    in_process = True

    def __init__(self, path: str | Path, *, interface: str = "auto", instance_name: str | None = None,
                 sparse_jacobians: bool = True) -> None:
        self.path = Path(path)
        self.archive = open_archive(self.path)
        md = self.archive.description
        self.description = md
        self.name = md.modelName or self.path.stem
        self.sha256 = self.archive.sha256
        #: "2.0" or "3.0"; the instance class of that version (below the instance protocol)
        self.fmi_version = self.archive.version
        self.instance_class = Fmi3Instance if self.fmi_version.startswith("3") else Fmi2Instance
        refuse_unsupported(self.archive, md, self.path, self.name)
        self.variables = read_variables(md)
        self.structure = read_structure(md, self.variables)
        # String outputs are the one kind not recorded (a trace holds numbers); the traces say so
        self.skipped_outputs = tuple(v.name for v in md.modelVariables
                                     if v.causality == "output" and v.type == "String")
        me, cs = md.modelExchange, md.coSimulation
        if interface == "auto":
            interface = "me" if me is not None else "cs"
        if interface not in ("me", "cs") or (interface == "me" and me is None) or \
                (interface == "cs" and cs is None):
            have = [n for n, i in (("me", me), ("cs", cs)) if i is not None]
            raise FmuError(f"interface {interface!r} is not available; the FMU offers {', '.join(have)}",
                           fmu=self.name)
        self.interface = interface
        iface = me if interface == "me" else cs
        if self.fmi_version.startswith("3"):   # fmpy does not read the FMI 3.0 spelling of these
            element = "ModelExchange" if interface == "me" else "CoSimulation"
            dd = self.archive.flag(element, "providesDirectionalDerivatives")
            adjoint = self.archive.flag(element, "providesAdjointDerivatives")
        else:
            dd, adjoint = bool(iface.providesDirectionalDerivative), False
        s = self.structure
        if any(self.variables[n].array for n in s.states + s.inputs + s.outputs):
            adjoint = False   # FMI 3.0 arrays: directional derivatives per element only (docs/fmi3.md)
        self.capabilities = Capabilities(
            model_exchange=me is not None, co_simulation=cs is not None,
            directional_derivatives=dd, fmu_state=bool(iface.canGetAndSetFMUstate),
            adjoint_derivatives=adjoint)
        self.completed_step_not_needed = not getattr(iface, "needsCompletedIntegratorStep", True)
        self.state_scale = np.array(s.state_nominals, dtype=float)
        self.input_scale = np.array([abs(self.variables[u].nominal or 0.0) or
                                     max(abs(self.variables[u].start or 0.0), 1.0) for u in s.inputs])
        self._inst: Instance | None = None
        v = self.variables
        self._buf = Buffers(len(s.states), len(s.inputs), len(s.outputs), s.state_vr, s.derivative_vr,
                            s.input_vr, s.output_vr, s.n_event_indicators,
                            input_kinds=[v[u].call_kind for u in s.inputs],
                            output_kinds=[v[y].call_kind for y in s.outputs],
                            input_continuous=[v[u].variability == "continuous" for u in s.inputs],
                            types=self.instance_class.TYPES, output_arrays=[v[y].array for y in s.outputs],
                            state_arrays=[v[x].array for x in s.states], input_arrays=[v[u].array for u in s.inputs])
        self._instance_name = instance_name or self.name
        self.coloring = jacobian.coloring_from(md, self.structure, self._buf) if sparse_jacobians else None
        self.cross_check: dict | None = None
        #: why the adjoint storage cannot be used on this FMU (``None``: it can, if it has the derivatives)
        self.adjoint_failure: str | None = None
        #: whether the traces it returns stay in this process: an isolated worker's travel by pickle,
        #: without the live instance that the ``adjoint`` and ``recompute`` storages ask again
        self.traces_stay = True
        #: why fmi2GetDirectionalDerivative failed on this FMU (``None``: it has not); then "auto" is "fd"
        self.directional_failure: str | None = None
        self._used = False
        self._written: np.ndarray | None = None
        #: counts initializations and adjoint snapshot restores: what a trace's stage points check their instance by
        self.run_id = 0

    def with_interface(self, interface: str) -> FmuSystem:
        """The same FMU through ``interface`` (``"me"``, ``"cs"``), with this one's options."""
        return FmuSystem(self.path, interface=interface, instance_name=self._instance_name,
                         sparse_jacobians=self.coloring is not None)

    def close(self) -> None:
        if self._inst is not None:
            self._inst.free()
            self._inst = None
        self.archive.close()

    def __enter__(self) -> FmuSystem:
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def __repr__(self) -> str:
        return (f"FmuSystem({str(self.path)!r}, interface={self.interface!r}, states={len(self.state_names)}, "
                f"inputs={list(self.input_names)}, outputs={list(self.output_names)})")

    # -- lifecycle -----------------------------------------------------------------------------
    @property
    def instance(self) -> Instance:
        """The live instance, created on first use (and again after an ``fmi2Fatal``)."""
        if self._inst is not None and self._inst.fatal:
            self._inst.free()
            self._inst, self._used = None, False
        if self._inst is None:
            self._inst = self.instance_class(self.archive, self.interface, self._instance_name)
        return self._inst

    @property
    def buffers(self) -> Buffers:
        """The pre-allocated ctypes buffers and value references of the hot loops."""
        return self._buf

    def initialize(self, t0: float, t1: float, start: Mapping[str, float], u0: np.ndarray,
                   tolerance: float | None) -> tuple[np.ndarray, float | None]:
        """Reset (after the first run), set ``start`` and ``u0``, initialize; the instance is left in
        continuous-time mode (ME) at ``t0``. Returns ``x0`` and the next time event (ME)."""
        inst = self.instance
        if self._used:
            inst.lifecycle("reset")
        self._used = True
        self.run_id += 1
        inst.time = t0
        inst.setup(tolerance, t0, t1)
        self.set_start_values(inst, start)
        written = self._written if self._written is not None else np.ones(len(self.input_names), bool)
        if written.any():
            inst.set_values(self._buf.inputs, u0, written)
        inst.enter_initialization_mode()
        inst.lifecycle("exit_initialization_mode")
        if self.interface == "cs":
            return np.zeros(0), None
        x0, next_event, _ = self._event_iteration(inst)
        inst.lifecycle("enter_continuous_time_mode")
        return x0, next_event

    def set_start_values(self, inst: Instance, start: Mapping[str, float | str]) -> None:
        """Set start values and parameters of every type before initialization (one call per type).

        Fixed and tunable parameters alike are set here, before ``fmi2EnterInitializationMode``
        (FMI 2.0 allows both then; the harness never changes a tunable parameter mid-run). A
        String variable takes a text value; any other type a number (Boolean: 0/1 or true/false)."""
        names, values, strings = [], [], {}
        given: dict[str, float] = {}
        for name, value in start.items():
            v = self.variables.get(name)
            if v is None:
                raise SignalError(f"{self.path}: no variable named {name!r} to set a start value for"
                                  f"{did_you_mean(name, tuple(self.variables))}")
            if why := structural_refusal(v):
                raise SignalError(f"{self.path}: {why}")
            if v.type == "String":
                strings[v.value_reference] = str(value)
                continue
            if v.array:
                if v.start is None:
                    raise SignalError(f"{self.path}: {name!r} is an element of the FMI 3.0 array {v.array!r}, "
                                      "which has no start value; expected a variable or parameter with one")
                given[name] = start_number(v, value, self.path)
                continue
            names.append(name)
            values.append(start_number(v, value, self.path))
        # scalars first, then each array touched, whole (its other elements at their start values)
        for a in dict.fromkeys(self.variables[n].array for n in given):
            for e in (k for k, w in self.variables.items() if w.array == a):
                if e not in given and self.variables[e].start is None:
                    raise SignalError(f"{self.path}: {e!r} has no start value: an FMI 3.0 array is set whole, "
                                      f"so give every element of {a!r}")
                names.append(e)
                values.append(given.get(e, self.variables[e].start))
        if names:
            refs = inst.typed_refs([self.variables[n].value_reference for n in names],
                                   [self.variables[n].call_kind for n in names],
                                   [self.variables[n].array for n in names])
            inst.set_values(refs, values)
        if strings:
            inst.set_strings(list(strings), list(strings.values()))

    def mark_used(self) -> None:
        """The instance has been driven (the next :meth:`initialize` resets it first)."""
        self._used = True

    def _event_iteration(self, inst: Instance) -> tuple[np.ndarray, float | None, bool]:
        """The event iteration that ends initialization (termination here is an error, as in fmpy)."""
        update = events.event_iteration(inst, self._buf, self.name)
        if update.terminate:
            raise FmuError("the FMU asked to terminate the simulation during initialization", fmu=self.name,
                           function=inst.function_name("update_discrete_states"), time=inst.time)
        return update.x, update.next_event, update.states_changed

    # -- simulation ------------------------------------------------------------------------------
    def input_matrix(self, inputs: Mapping[str, object] | None, times: np.ndarray) -> np.ndarray:
        """Inputs as ``w[nu, n]`` on ``times``: a constant, an array on the grid, or a callable of t.

        An input not in ``inputs`` holds its start value in ``w`` (it is not written to the FMU).
        """
        inputs = dict(inputs or {})
        unknown = [k for k in inputs if k not in self.input_names]
        if unknown:
            hints = [f"{k!r}{did_you_mean(k, self.input_names)}" for k in unknown]
            raise SignalError(f"{self.path}: no input named {', '.join(hints)}; the inputs are "
                              f"{', '.join(self.input_names) or 'none'}")
        n = len(times)
        w = np.empty((len(self.input_names), n))
        for i, name in enumerate(self.input_names):
            value = inputs.get(name, self.variables[name].start or 0.0)
            if callable(value):
                value = np.array([value(t) for t in times], dtype=float)
            arr = np.asarray(value, dtype=float)
            if arr.ndim == 0:
                w[i] = float(arr)
            elif arr.shape == (n,):
                w[i] = arr
            else:
                raise SignalError(f"input {name!r}: {arr.shape[0] if arr.ndim else 1} samples given for a "
                                  f"grid of {n} points")
            if not np.all(np.isfinite(w[i])):
                raise SignalError(f"input {name!r}: NaN or infinite values")
            var = self.variables[name]
            if var.type in ("Integer", "Enumeration") and np.any(w[i] != np.round(w[i])):
                raise SignalError(f"input {name!r} ({var.type}): expected integer values")
            if var.type == "Integer" and (why := integer_limits_problem(var.fmi_type or "Integer", float(w[i].min()),
                                                                        float(w[i].max()))):
                raise SignalError(f"input {name!r}: {why}")
            if var.type == "Boolean" and np.any((w[i] != 0) & (w[i] != 1)):
                raise SignalError(f"input {name!r} (Boolean): expected values 0 or 1")
        return w

    def simulate(self, inputs: Mapping[str, object] | None, times: Sequence[float] | np.ndarray,
                 start: Mapping[str, float] | None = None, *, solver: str = "rk4", rtol: float = 1e-6,
                 atol: float = 1e-8, substeps: int = 1, record_stages: bool = False,
                 jacobians_at: np.ndarray | None = None, jacobian_method: str = "auto",
                 gradient_storage: str = "auto", gradient_memory_mb: float | None = None) -> Trace:
        """Simulate on the grid ``times`` with inputs held over each grid interval.

        ``solver``: ``"rk4"`` (fixed step: ``substeps`` RK4 steps per grid interval; exact discrete
        adjoint with ``record_stages``), ``"dopri5"`` (Dormand–Prince 5(4), ode45's error control with
        ``rtol``/``atol`` inside ``substeps`` equal pieces per grid interval, Simulink's sample hits;
        ``info["dopri5"]`` counts its rejected steps and its largest accepted error ratio; no
        linearization) or ``"cvode"`` (BDF with ``rtol``/``atol``, re-initialized where an input
        jumps). Co-simulation FMUs use their own ``fmi2DoStep``.

        Model exchange handles time, state and step events as fmpy does (see
        :mod:`fmu_falsifier.fmu.loops.integrate`): a grid point records the values after an event at
        that instant, the trace's ``events`` are the event times, and a ``terminateSimulation``
        ends the trace early with the reason in ``termination`` (and in ``info["notes"]``).

        ``gradient_storage`` (``auto``, ``dense``, ``sparse``, ``recompute``) and
        ``gradient_memory_mb`` (default ``jacobian_storage.DEFAULT_MEMORY_MB``) say how the Jacobians
        of ``record_stages``/``jacobians_at`` are kept (:mod:`fmu_falsifier.fmu.linear.jacobian_storage`);
        ``info["gradient_storage"]`` says which ran."""
        times = np.asarray(times, dtype=float)
        if times.ndim != 1 or len(times) < 2 or not np.all(np.diff(times) > 0):
            raise SignalError("simulation grid: expected at least two strictly increasing times")
        if solver not in SOLVERS:
            raise ValueError(f"solver {solver!r}: expected one of {', '.join(SOLVERS)}")
        if self.interface == "me":
            refuse_linearization(solver, record_stages, jacobians_at is not None)
        w = self.input_matrix(inputs, times)
        written = np.array([n in (inputs or {}) for n in self.input_names], dtype=bool)
        self._written = written
        start = dict(start or {})
        method = self.choose_jacobian_method(jacobian_method)
        jac_mask = None
        if jacobians_at is not None:
            jac_mask = np.zeros(len(times), bool)
            jac_mask[np.asarray(jacobians_at, int)] = True
        req = RunRequest(times, w, solver, rtol, atol, substeps, jac_mask, record_stages, method, written)
        storage = self._choose_storage(req, gradient_storage, gradient_memory_mb)
        x0, next_event = self.initialize(float(times[0]), float(times[-1]), start, w[:, 0],
                                          rtol if solver == "cvode" else None)
        inst = self.instance
        if self.interface == "cs":
            if record_stages or jac_mask is not None:
                raise self.no_linearization()
            res = run_cs(self, inst, self._buf, req, self._cs_state_vr())
        else:
            again = dict(solver=solver, rtol=rtol, atol=atol, substeps=substeps, record_stages=record_stages,
                         jacobians_at=jacobians_at, gradient_storage=gradient_storage,
                         gradient_memory_mb=gradient_memory_mb)   # the keywords of a run again
            def fallback(why: str) -> Trace:   # the adjoint storage cannot serve this run: stage Jacobians
                self.adjoint_failure = why
                if gradient_storage == ADJOINT:
                    raise FmuError(f"gradient storage 'adjoint' is not possible: {why}", fmu=self.name)
                return self.simulate(inputs, times, start, jacobian_method=jacobian_method, **again)
            try:
                res = MeLoop(self, inst, self._buf).run(req, x0, next_event)
            except adjoint_storage.SnapshotFailure as exc:
                return fallback(str(exc))
            except FmuError as exc:
                if jacobian_method != "auto" or method != "directional" or exc.function not in DIRECTIONAL:
                    raise
                self.directional_failure = str(exc).splitlines()[0]
                warnings.warn(f"{self.name}: {exc.function} failed ({self.directional_failure}); the FMU is "
                              "linearized by finite differences instead", RuntimeWarning, stacklevel=2)
                return self.simulate(inputs, times, start, jacobian_method="fd", **again)
            if res.jumps and not self.capabilities.fmu_state:  # reset Jacobians by re-simulation (issue 14)
                event_probes.resimulate_resets(
                    self, req, res.jumps, lambda: self.initialize(float(times[0]), float(times[-1]), start, w[:, 0],
                                                                  rtol if solver == "cvode" else None),
                    MeLoop, self._buf)
            if res.stages is not None and req.storage == "recompute" and (res.checkpoints or not res.events):
                inner = "sparse" if req.pattern is not None else "dense"
                res.stages.segment = req.segment
                res.stages.recompute = SegmentReplay(self, req, start, res.states, inner, res.checkpoints)
            if res.stages is not None and req.storage == ADJOINT:
                if res.events and not (res.snapshots and res.snapshots.states):
                    # the FMU's discrete state moved and no snapshot restores it: stage points are not enough
                    return fallback("a run with events on an FMU that cannot get and set its FMU state "
                                    "(canGetAndSetFMUState is not true): the stage points do not restore the "
                                    "discrete state")
                init = (float(times[0]), float(times[-1]), start, w[:, 0], rtol if solver == "cvode" else None)
                res.stages.adjoint = AdjointStages(self, inst, self._buf, init, res.snapshots)
                method = ADJOINT
        kept = res.states.shape[1]
        info = {"start": start, "solver": solver, "rtol": rtol, "atol": atol, "substeps": substeps,
                "events": res.events, "jacobians": res.jac, "jacobian_method": method,
                "interface": self.interface, "notes": self._notes(res),
                "inputs_written": [n for n, wr in zip(self.input_names, written, strict=True) if wr],
                "gradient_storage": storage,
                "jumps": res.jumps}  # event_probes.EventJump per event when linearizing
        if getattr(res, "dopri5", None) is not None:
            info["dopri5"] = res.dopri5   # {accepted, rejected, max_error_ratio}
        return Trace(times=times[:kept], states=res.states, outputs=res.outputs, inputs=w[:, :kept],
                     state_names=self.state_names, output_names=self.output_names,
                     input_names=self.input_names, stages=res.stages, info=info,
                     events=tuple(e.time for e in res.events), termination=res.termination)

    @property
    def sparse_pattern(self) -> jacobian.SparsePattern | None:
        """The colouring's nonzeros of ``[[A, B], [C, D]]`` (``None`` without a useful colouring)."""
        if getattr(self, "_pattern", None) is None and self.coloring is not None:
            self._pattern = jacobian.SparsePattern.from_coloring(self.coloring, len(self.state_names))
        return getattr(self, "_pattern", None)

    def _choose_storage(self, req: RunRequest, requested: str, budget_mb: float | None) -> str | None:
        """Fill ``req``'s linearization storage (stage and grid Jacobians); the stage one, else the grid one."""
        nx, nu, ny = len(self.state_names), len(self.input_names), len(self.output_names)
        n, m = len(req.times), max(1, int(req.substeps))
        pattern = self.sparse_pattern
        req.pattern = pattern
        if requested in ("sparse", "recompute") and pattern is None:
            req.pattern = jacobian.SparsePattern.full(nx + ny, nx + nu, nx)
        choice = None
        if requested == jacobian_storage.PREFER_DENSE:
            fits = jacobian_storage.choose_storage(
                "auto", 4 * m * (n - 1), n - 1, nx, nx + ny, nx + nu, pattern, budget_mb) == "dense"
            requested = "dense" if fits and req.jac_stages and req.solver == "rk4" else "auto"
        if req.jac_stages and adjoint_storage.chosen(self, req.solver, req.jac_method, requested):
            req.storage = choice = ADJOINT
            req.snapshots = self.capabilities.fmu_state   # across events: FMU-state snapshots
        elif req.jac_stages:
            req.storage = choice = jacobian_storage.choose_storage(
                requested, 4 * m * (n - 1), n - 1, nx, nx + ny, nx + nu, pattern, budget_mb,
                can_recompute=req.solver == "rk4" and self.traces_stay)
            if choice == "recompute":
                if requested == "auto":
                    req.pattern = pattern   # the replayed segments keep the colouring's nonzeros, if any
                inner = "sparse" if req.pattern is not None else "dense"
                req.segment = jacobian_storage.segment_steps(
                    budget_mb, m, nx + ny, nx + nu, req.pattern.nnz if req.pattern else 0, inner)
                req.checkpoint_every = req.segment if self.capabilities.fmu_state else 0
        if req.jac_at is not None:
            if requested == ADJOINT and not req.jac_stages:
                raise FmuError("gradient storage 'adjoint' keeps the RK4 stage points of the discrete gradient; "
                               "this run takes Jacobians at grid points (the continuous adjoint): expected "
                               "auto, dense or sparse", fmu=self.name)
            # the adjoint storage takes no grid Jacobian in the run (it asks for the rows at t* later)
            grid = "dense" if req.storage == ADJOINT else "sparse" if requested in ("sparse", "recompute") else \
                jacobian_storage.choose_storage(requested, int(req.jac_at.sum()), n - 1, nx, nx + ny, nx + nu,
                                                pattern, budget_mb, can_recompute=False)
            req.grid_storage = grid
            choice = choice or grid
        if "sparse" in (req.storage, req.grid_storage) and req.pattern is None:
            req.pattern = jacobian.SparsePattern.full(nx + ny, nx + nu, nx)
        return choice

    def _notes(self, res) -> list[str]:
        """What a reader of the trace must know: early termination, unread outputs, inexact stages."""
        notes = [res.termination] if res.termination else []
        if self.skipped_outputs:
            notes.append(f"String outputs not recorded (a trace holds numbers): {', '.join(self.skipped_outputs)}")
        cut = getattr(res.stages, "state_events", None)
        if cut:
            notes.append(f"{len(cut)} state event(s) inside RK4 substeps (first at t={cut[0][1]:.9g}): "
                         "differentiated through the cut steps and the events (costate jumps)")
        if any(not j.probed for j in res.jumps):
            notes.append("the FMU cannot save its state: the reset Jacobians at events were not probed "
                         "(taken as identity), so gradients across state resets are approximate")
        return notes

    def _cs_state_vr(self) -> tuple[int, ...]:
        return tuple(vr for vr in self.structure.state_vr)

    # -- linearization ---------------------------------------------------------------------------
    def choose_jacobian_method(self, method: str) -> str:
        """``method`` with ``"auto"`` made concrete (directional derivatives when the FMU has them)."""
        if method == "auto":   # an FMU whose directional derivatives failed once gets differences from then on
            usable = self.capabilities.directional_derivatives and self.directional_failure is None
            return "directional" if usable else "fd"
        if method not in ("directional", "fd", jacobian.ONE_SIDED):   # (one-sided: the cross-check's, inside)
            raise ValueError(f"linearization method {method!r}: expected auto, directional or fd")
        if method == "directional" and not self.capabilities.directional_derivatives:
            raise FmuError("the FMU does not provide directional derivatives "
                           "(providesDirectionalDerivative is false); use method='fd'", fmu=self.name)
        return method

    def linearize(self, trace: Trace, times: Sequence[float] | None = None, method: str = "auto") -> Linearization:
        """``A, B, C, D`` at ``times`` (default: every grid point) along ``trace``.

        Jacobians are taken by re-running the trace's simulation and linearizing inside the loop,
        so they see the FMU's discrete state exactly as the simulation did.
        """
        idx = np.arange(len(trace.times)) if times is None else \
            np.array([self._grid_index(trace, t) for t in times], dtype=int)
        m = self.choose_jacobian_method(method)
        if self.interface == "cs":
            raise self.no_linearization()
        if m == "directional" and method == "auto":
            self._cross_check(trace, idx)
            m = self.choose_jacobian_method(method)   # "fd" when the directional derivatives failed there
        jac = trace.info.get("jacobians", {}) if trace.info.get("jacobian_method") == m else {}
        if not all(int(k) in jac for k in idx):
            info = trace.info
            again = self.simulate(self._written_inputs(trace), trace.times,
                                  info.get("start"), solver=info.get("solver", "rk4"),
                                  rtol=info.get("rtol", 1e-6), atol=info.get("atol", 1e-8),
                                  substeps=info.get("substeps", 1), jacobians_at=idx, jacobian_method=m)
            jac = again.info["jacobians"]
        blocks = [jac[int(k)] for k in idx]
        return Linearization.from_stacked(trace.times[idx], idx, blocks, len(self.state_names),
                                          (self.state_names, self.input_names, self.output_names), m)

    def no_linearization(self) -> FmuError:
        """The error of a linearization asked of a co-simulation instance, with the advice that is
        true for this FMU: the interface it also offers, or what a run does without one."""
        advice = ("the FMU offers model exchange too: open it with FmuSystem(..., interface='me') (fmu-falsify "
                  "linearize does by itself; a spec with [simulation] interface = \"model-exchange\")"
                  if self.capabilities.model_exchange else "the FMU has no model-exchange interface; run, check "
                  "and gradcheck take its gradients and margin from identified impulse responses instead")
        return FmuError("co-simulation FMUs cannot be linearized along a trajectory by the harness (their "
                        f"states cannot be set); {advice}", fmu=self.name)

    def _written_inputs(self, trace: Trace) -> dict[str, np.ndarray]:
        """The inputs ``trace``'s simulation wrote (all of them for a trace made elsewhere)."""
        names = trace.info.get("inputs_written", self.input_names)
        return {n: trace.inputs[self.input_names.index(n)] for n in names}

    def _grid_index(self, trace: Trace, t: float) -> int:
        k = trace.index_of(t)
        if abs(trace.times[k] - t) > 1e-9 * max(1.0, abs(t)):
            raise SignalError(f"linearization time {t:g} is not a grid point of the trace "
                              f"(nearest {trace.times[k]:g}); put it on the grid")
        return k

    def _cross_check(self, trace: Trace, idx: np.ndarray) -> None:
        """Once per FMU: directional derivatives against differences at a few points, by the one rule of
        :mod:`~fmu_falsifier.fmu.linear.nonsmooth` (an entry that matches one side of a kink is kept,
        and ``cross_check["nonsmooth"]`` says which, where and which side)."""
        if self.cross_check is not None:
            return
        # interior points of the trace where it has them (a trace of two points is checked at its start)
        at = np.unique((np.array([0.25, 0.5, 0.75]) * (len(trace.times) - 1)).astype(int))
        info = trace.info
        common = dict(solver=info.get("solver", "rk4"), rtol=info.get("rtol", 1e-6),
                      atol=info.get("atol", 1e-8), substeps=info.get("substeps", 1), jacobians_at=at)
        u = self._written_inputs(trace)
        try:
            dd = self.simulate(u, trace.times, info.get("start"), jacobian_method="directional", **common)
        except FmuError as exc:
            if exc.function not in DIRECTIONAL:
                raise
            self.directional_failure = str(exc).splitlines()[0]
            warnings.warn(f"{self.name}: {exc.function} failed ({self.directional_failure}); the FMU is "
                          "linearized by finite differences instead", RuntimeWarning, stacklevel=3)
            return
        sides = self.simulate(u, trace.times, info.get("start"), jacobian_method=jacobian.ONE_SIDED, **common)
        worst, found = 0.0, []
        for k in at:   # column by column: a sign flipped in a small column must not hide behind a big one
            a, (fwd, bwd) = dd.info["jacobians"][int(k)], sides.info["jacobians"][int(k)]
            big = np.maximum(np.abs(fwd), np.abs(bwd)).max(axis=0)
            verdict = nonsmooth.judge(a, fwd, bwd, scale=np.maximum(big, 1e-9 * max(big.max(), 1e-12)))
            worst = max(worst, verdict.worst)
            if verdict.nonsmooth:
                found.append({"time": float(trace.times[k]), "entries": nonsmooth.entries(
                    verdict.sides, [f"der({x})" for x in self.state_names] + list(self.output_names),
                    list(self.state_names) + list(self.input_names))})
        self.cross_check = {"points": [float(trace.times[k]) for k in at], "max_rel_difference": worst,
                            "agree": worst <= nonsmooth.TOLERANCE, "nonsmooth": found}
        if worst > nonsmooth.TOLERANCE:   # the differences come from the FMU's own equations: trust them instead
            self.directional_failure = f"they disagree with central differences (max relative difference {worst:.3g})"
            warnings.warn(f"{self.name}: directional derivatives disagree with central differences "
                          f"(max relative difference {worst:.3g}); the FMU's directional derivatives "
                          f"may be wrong: it is linearized by finite differences instead", RuntimeWarning,
                          stacklevel=3)
