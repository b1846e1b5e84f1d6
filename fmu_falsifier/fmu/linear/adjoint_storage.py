"""The ``adjoint`` gradient storage: stage states instead of stage Jacobians (FMI 3.0 adjoint derivatives).

When the FMU declares ``providesAdjointDerivatives``, the RK4 run records only the point of each
stage, ``(t, x, u)`` (``Stages.jac`` holds ``1 + nx + nu`` numbers per stage instead of an
``(nx + ny) × (nx + nu)`` Jacobian; one more, the snapshot index below, on an FMU with FMU state),
and the backward pass asks the FMU for each stage's vector–Jacobian product
``[A, B]ᵀ c = cᵀ ∂f/∂(x, u)`` with one ``fmi3GetAdjointDerivative`` call (unknowns: the state
derivatives, seed ``c``; knowns: the states and the Float64 continuous inputs). Memory is a
trajectory of stage states, not of Jacobians; the cost is one call per stage per gradient, the
same count as the stage Jacobians' colouring would make of directional calls in one direction only.

The instance is put back at each stage point by ``set_time``/``set_inputs``/``set_states`` after the
run, so the FMU's discrete state must be the one the stage saw. Runs with events
(:class:`Snapshots`, FMUs with ``canGetAndSetFMUState``): the run takes one FMU-state snapshot before
its first event and one after each event, every stage point records which snapshot's discrete
state it saw, and the backward pass restores that snapshot (``fmi3SetFMUState``) before setting
the point whenever it differs from the one set last. The jumps at the events keep their probes
(:mod:`~fmu_falsifier.fmu.hybrid.event_probes`), exactly as with stored stage Jacobians: our
runtime's ``fmi3GetAdjointDerivative`` differentiates the continuous equations only, not the
reset of an event iteration. An FMU without FMU state (or whose snapshot fails) falls back to the
stored stage Jacobians after a run with events (``FmuSystem.adjoint_failure`` says why).
"""

from __future__ import annotations

import bisect
import ctypes
import math
import weakref
from dataclasses import replace

import numpy as np

from ...errors import FmuError
from .jacobian import set_point

STORAGE = "adjoint"


def chosen(system, solver: str, jac_method: str, requested: str) -> bool:
    """Whether a run of ``system`` keeps stage points for the FMU's adjoint derivatives instead of
    stage Jacobians: when asked for (``requested == "adjoint"``; refused in one line where
    impossible), or on ``auto`` where :func:`unavailable` finds nothing against it."""
    why = unavailable(system, solver)
    if requested == STORAGE and why is not None:
        raise FmuError(f"gradient storage 'adjoint' is not possible: {why}", fmu=system.name)
    return requested == STORAGE or (requested == "auto" and why is None and jac_method == "directional")


def unavailable(system, solver: str = "rk4") -> str | None:
    """Why ``system``'s runs with ``solver`` cannot use the adjoint storage (``None``: they can): no
    adjoint derivatives, event indicators without FMU state (no snapshot restores the discrete state
    after an event), no RK4 stages, or a run that failed with it (``system.adjoint_failure``: events
    without FMU state, a snapshot that failed)."""
    n_z = system.structure.n_event_indicators
    if not system.capabilities.adjoint_derivatives:
        return "the FMU does not provide adjoint derivatives (providesAdjointDerivatives is not true)"
    if n_z and not system.capabilities.fmu_state:
        return (f"the FMU has {n_z} event indicator(s) and cannot get and set its FMU state (canGetAndSetFMUState "
                "is not true), so the stage points cannot restore the discrete state after an event")
    if solver != "rk4":
        return f"solver {solver!r} has no RK4 stages"
    return system.adjoint_failure


class AdjointStages:
    """``[A, B]ᵀ c`` at recorded stage points of one FMU instance, by ``fmi3GetAdjointDerivative``."""

    def __init__(self, system, inst, buf, initialization: tuple, snapshots: Snapshots | None = None) -> None:
        """``initialization``: the run's ``FmuSystem.initialize`` arguments, to re-initialize the
        instance (start values, parameters) when another run has used it since; ``snapshots``: the
        run's FMU-state snapshots (a run with events restores them instead)."""
        if not inst.has("adjoint"):
            raise FmuError("the adjoint gradient storage needs fmi3GetAdjointDerivative, which this FMU's "
                           f"binary does not export (FMI {inst.version})", fmu=system.name)
        self.system, self.inst, self.buf = system, inst, buf
        nx, nu = buf.nx, buf.nu
        self.nx, self.nu = nx, nu
        #: the known columns: the states, then the Float64 inputs that are set in continuous-time mode
        self.cols = np.concatenate([np.arange(nx), nx + np.flatnonzero(buf.ct_input)]).astype(int)
        state_vr = list(buf.known_vr)[:nx]
        input_vr = [list(buf.known_vr)[nx + j] for j in np.flatnonzero(buf.ct_input)]
        self.known = (ctypes.c_uint * max(len(self.cols), 1))(*(state_vr + input_vr))
        self.nk = len(self.cols)
        self.der = (ctypes.c_uint * max(nx, 1))(*list(buf.unknown_vr)[:nx])
        self.seed = (ctypes.c_double * max(nx, 1))()
        self.seed_np = np.frombuffer(self.seed, dtype=float)[:nx]
        self.sens = (ctypes.c_double * max(self.nk, 1))()
        self.sens_np = np.frombuffer(self.sens, dtype=float)[:self.nk]
        self.call = inst.prebound("adjoint", self.der, nx, self.known, self.nk, self.seed, self.sens)
        # the hot path of step_vjp: the time and the states by prebound calls on the run's buffers
        self._time = ctypes.c_double(np.nan)
        self._set_time = inst.prebound("set_time", self._time)
        self._set_x = inst.prebound("set_states", buf.x, nx) if nx else None
        # step_vjp's four calls, each writing its stage's sensitivities into its own row of _rows
        self._rows = np.zeros((4, max(self.nk, 1)))
        self._calls4 = [inst.prebound("adjoint", self.der, nx, self.known, self.nk, self.seed,
                                      (ctypes.c_double * max(self.nk, 1)).from_buffer(self._rows[i]))
                        for i in range(4)]
        self._u_cols = np.flatnonzero(buf.ct_input)
        self._u_set: bytes | None = None   # the inputs the instance holds (bytes of u), None: unknown
        self.calls = 0
        self.initialization = initialization
        self.run = system.run_id
        self.snapshots = snapshots
        self.epoch = -1          # the snapshot set last (-1: none since the run)
        self.restores = 0        # fmi3SetFMUState calls of the backward passes

    def _at(self, point: np.ndarray) -> None:
        nx, nu = self.nx, self.nu
        snaps = self.snapshots
        if snaps is not None and snaps.states:   # a run with events: the stage's discrete state from its snapshot
            epoch = int(point[1 + nx + nu]) if len(point) > 1 + nx + nu else snaps.epoch_at(float(point[0]))
            if epoch != self.epoch or self.system.run_id != self.run or self.system.instance is not self.inst:
                self._restore(epoch)
        elif self.system.run_id != self.run or self.system.instance is not self.inst:
            # another run since (other start values or parameters): this run's initialization again
            self.system.initialize(*self.initialization)
            if self.system.instance is not self.inst:
                raise FmuError("the instance of this trace's run was replaced (after a fatal error); "
                               "simulate again for its adjoint derivatives", fmu=self.system.name)
            self.run = self.system.run_id
        set_point(self.inst, self.buf, float(point[0]), point[1:1 + nx], point[1 + nx:1 + nx + nu])
        self._time.value = float(point[0])
        self._u_set = point[1 + nx:].tobytes()   # the inputs (and the snapshot index) the instance holds

    def _restore(self, epoch: int) -> None:
        """Put the instance in snapshot ``epoch`` (``fmi3SetFMUState``: discrete state, parameters, mode)."""
        system = self.system
        if system.instance is not self.inst:
            raise FmuError("the instance of this trace's run was replaced (after a fatal error); "
                           "simulate again for its adjoint derivatives", fmu=system.name)
        self.inst.lifecycle("set_fmu_state", self.snapshots.states[epoch])
        system.mark_used()
        # the instance now holds this run's state: another trace's stage points must restore or re-initialize
        system.run_id += 1
        self.run, self.epoch = system.run_id, epoch
        self.restores += 1

    def event_pieces(self, pieces: dict[int, list]) -> dict[int, list]:
        """``Stages.event_pieces`` with each RK4 step's stage points replaced by its dense stage
        Jacobians (the derivative rows: one adjoint call per state and stage, at the stage's
        snapshot), as the interval chains of :mod:`fmu_falsifier.gradients.events` read them.

        Only the few steps of the grid intervals with a located event are densified, for one
        backward pass (not kept: the trace holds stage points and snapshots only); every other
        stage stays a point and takes one adjoint call."""
        rows = range(self.nx)
        return {k: [replace(p, J=np.stack([self.dense(P, rows=rows) for P in p.J])) if hasattr(p, "K") else p
                    for p in steps] for k, steps in pieces.items()}

    def _stage(self, point: np.ndarray, call) -> None:
        """One adjoint ``call`` at ``point`` with the seed already in place: the inputs are set only
        when they differ from those the instance holds (an RK4 step's four stages share them),
        the time only when it changed (stages 2 and 3 share it)."""
        nx = self.nx
        if point[1 + nx:].tobytes() != self._u_set:   # other inputs or another snapshot: the whole way
            self._at(point)
        else:
            t = float(point[0])
            inst = self.inst
            if t != self._time.value:
                self._time.value = inst.time = t
                status = self._set_time()
                if status > 1:
                    inst.check("set_time", status)
            if nx:
                self.buf.x_np[:] = point[1:1 + nx]
                status = self._set_x()
                if status > 1:
                    inst.check("set_states", status)
        status = call()
        self.calls += 1
        if status > 1:
            self.inst.check("adjoint", status)

    def step_vjp(self, points: np.ndarray, h: float, lam: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """One RK4 step of the backward pass at its four stage ``points``: ``(∂x_{k+1}/∂x_k)ᵀλ`` and
        ``(∂x_{k+1}/∂u)ᵀλ``, the arithmetic of ``gradients.discrete.rk4_step_vjp`` (the same sums in the
        same order) with each stage's seed written into the call's buffer in place and each stage's
        result in its own row, summed once: a few vector operations per stage, so that the pass costs
        little more than its adjoint calls."""
        if self.system.run_id != self.run or self.system.instance is not self.inst:
            self._at(points[3])   # re-initializes first (see _at)
        seed, rows, calls, nx = self.seed_np, self._rows, self._calls4, self.nx
        lam6 = (h / 6.0) * lam
        lam3 = (h / 3.0) * lam
        seed[:] = lam6
        self._stage(points[3], calls[3])
        np.multiply(rows[3, :nx], h, out=seed)
        seed += lam3
        self._stage(points[2], calls[2])
        np.multiply(rows[2, :nx], 0.5 * h, out=seed)
        seed += lam3
        self._stage(points[1], calls[1])
        np.multiply(rows[1, :nx], 0.5 * h, out=seed)
        seed += lam6
        self._stage(points[0], calls[0])
        g = rows[:, :self.nk].sum(axis=0)    # a1 + a2 + a3 + a4, row by row
        if len(self._u_cols) == self.nu:
            return lam + g[:nx], g[nx:]
        out = np.zeros(self.nu)
        out[self._u_cols] = g[nx:]
        return lam + g[:nx], out

    def vjp(self, point: np.ndarray, c: np.ndarray) -> np.ndarray:
        """``[A, B]ᵀ c`` (length ``nx + nu``; zero for inputs not set in continuous-time mode) at ``point``."""
        self._at(point)
        self.seed_np[:] = c
        status = self.call()
        self.calls += 1
        if status > 1:
            self.inst.check("adjoint", status)
        out = np.zeros(self.nx + self.nu)
        out[self.cols] = self.sens_np
        return out

    def dense(self, point: np.ndarray, rows=None) -> np.ndarray:
        """``[[A, B], [C, D]]`` at ``point``: one adjoint call per unknown row (derivatives and Float64
        outputs), unit seeds; only the rows in ``rows`` (indices into the stacked matrix; the rest
        stay zero) when given: the terminal costate reads the critical outputs' rows only."""
        self._at(point)
        buf = self.buf
        unknowns = buf.unknown_vr
        n_unk = buf.n_unknown
        seed = (ctypes.c_double * max(n_unk, 1))()
        sens = (ctypes.c_double * max(self.nk, 1))()
        out = np.zeros((buf.nx + buf.ny, self.nx + self.nu))
        wanted = None if rows is None else set(int(r) for r in rows)
        calls = 0
        for r in range(n_unk):
            if wanted is not None and int(buf.unknown_rows[r]) not in wanted:
                continue
            calls += 1
            seed[r] = 1.0
            self.inst.call("adjoint", unknowns, n_unk, self.known, self.nk, seed, sens)
            seed[r] = 0.0
            out[buf.unknown_rows[r], self.cols] = np.frombuffer(sens, dtype=float)[:self.nk]
        for r in np.flatnonzero(buf.row_alias >= 0):   # an output that is a state: its unit row
            out[r, buf.row_alias[r]] = 1.0
        self.calls += calls
        return out


class SnapshotFailure(FmuError):
    """An FMU-state snapshot of the adjoint storage failed during the run (the run falls back)."""


class Snapshots:
    """The FMU-state snapshots of one run with the adjoint storage: one before its first event (the
    discrete state since the start) and one after each event (``fmi3GetFMUState`` in continuous-time
    mode, after the event iteration and its probes). ``epoch`` is the index of the one the run's
    current stages see: what each stage point records. One snapshot per event, none per stage; they
    are freed with the trace (or by :meth:`free`)."""

    def __init__(self, inst, name: str) -> None:
        self.inst, self.name = inst, name
        self.states: list = []
        #: from when each snapshot's discrete state holds (the first: from the start)
        self.times: list[float] = []
        self.epoch = 0
        self.finalizer = weakref.finalize(self, free_states, inst, self.states)
        self.finalizer.atexit = False

    def before_event(self) -> None:
        """Called as an event begins: the first one keeps the discrete state the run started with."""
        if not self.states:
            self.take(-math.inf)

    def after_event(self, t: float) -> None:
        """Called when the run leaves event mode at ``t``: the stages from here on see this snapshot."""
        self.take(t)
        self.epoch = len(self.states) - 1

    def take(self, t: float) -> None:
        """One ``fmi3GetFMUState``; a failure ends the run (:class:`SnapshotFailure`)."""
        try:
            self.states.append(self.inst.lifecycle("get_fmu_state"))
        except FmuError as exc:
            raise SnapshotFailure(f"an FMU-state snapshot for the adjoint storage failed ({exc})",
                                  fmu=self.name, time=t if math.isfinite(t) else None) from exc
        self.times.append(t)

    def epoch_at(self, t: float) -> int:
        """The snapshot of a grid point at ``t``: the last one taken at or before ``t`` (a grid point
        records the values after its events)."""
        return bisect.bisect_right(self.times, t) - 1

    def free(self) -> None:
        """Free the snapshots now (idempotent; otherwise when this object is dropped)."""
        self.finalizer()


def free_states(inst, states: list) -> None:
    """``fmi3FreeFMUState`` of each of ``states`` while ``inst`` is alive (a freed or fatal instance: nothing)."""
    if not inst.freed and not inst.fatal:
        for state in states:
            try:
                inst.lifecycle("free_fmu_state", state)
            except FmuError:
                break
    states.clear()
