"""The harness-owned time stepping: model exchange (fixed-step RK4 or CVode) and co-simulation.

Inputs are held constant over each grid interval (``u(t) = w[:, k]`` on ``[t_k, t_{k+1})``),
so the grid points are the only places inputs change; time events inside an interval split it
and are handled exactly. Outputs are recorded at every grid point after the inputs of that
point are set (right limits). Optionally the Jacobians ``[[A, B], [C, D]]`` are taken during the
run at chosen grid points and, for RK4, at every stage (what the exact discrete adjoint needs):
taken in the loop, they see the FMU's discrete state exactly as the simulation did.
"""

from __future__ import annotations

import ctypes
import math
from dataclasses import dataclass, field

import numpy as np

from ..errors import FmuError
from . import jacobian

EVENT_EPS = 1e-9


def _due(event: float | None, t: float) -> bool:
    """True when a scheduled time event falls on ``t`` (within round-off of the grid)."""
    return event is not None and event <= t + EVENT_EPS * max(1.0, abs(t))


@dataclass
class RunRequest:
    times: np.ndarray
    w: np.ndarray  # (nu, n)
    solver: str = "rk4"
    rtol: float = 1e-6
    atol: float = 1e-8
    substeps: int = 1
    jac_at: np.ndarray | None = None  # bool mask over grid points
    jac_stages: bool = False
    jac_method: str = "directional"


@dataclass
class RunResult:
    states: np.ndarray
    outputs: np.ndarray
    jac: dict[int, np.ndarray] = field(default_factory=dict)
    stages: object | None = None
    events: list[tuple[float, bool]] = field(default_factory=list)


@dataclass
class Stages:
    """What the exact adjoint of RK4 needs: per grid step, per substep, the 4 stage Jacobians."""

    substeps: int
    h: np.ndarray                 # (n-1,) substep length of each grid interval
    jac: np.ndarray               # (n-1, m, 4, nx+ny, nx+nu)
    state_jumps: list[int]        # grid intervals where an event changed the continuous states


class MeLoop:
    """Model exchange: one run from the current (initialized, continuous-time mode) instance."""

    def __init__(self, system, inst, buf) -> None:
        self.sys, self.inst, self.buf = system, inst, buf
        f = inst.functions
        c = inst.c
        self._setTime, self._setX = f["fmi2SetTime"], f["fmi2SetContinuousStates"]
        self._getDx, self._setReal = f["fmi2GetDerivatives"], f["fmi2SetReal"]
        self._getReal = f["fmi2GetReal"]
        self.c = c

    # primitive, checked calls ----------------------------------------------------------------
    def rhs(self, t: float, x: np.ndarray) -> np.ndarray:
        """dx/dt at (t, x) with the inputs already set; the hot path, so status checks are inline."""
        c, buf = self.c, self.buf
        if (r := self._setTime(c, t)) > 1:
            self._fail("fmi2SetTime", t, r)
        buf.x_np[:] = x
        if (r := self._setX(c, buf.x, buf.nx)) > 1:
            self._fail("fmi2SetContinuousStates", t, r)
        if (r := self._getDx(c, buf.dx, buf.nx)) > 1:
            self._fail("fmi2GetDerivatives", t, r)
        return buf.dx_np.copy()

    def _fail(self, function: str, t: float, status: int) -> None:
        self.inst.time = t
        self.inst.check(function, status)

    def set_inputs(self, u: np.ndarray) -> None:
        buf = self.buf
        if buf.nu:
            buf.u_np[:] = u
            self.inst.check("fmi2SetReal", self._setReal(self.c, buf.input_vr, buf.nu, buf.u))

    def outputs(self) -> np.ndarray:
        buf = self.buf
        if buf.ny:
            self.inst.check("fmi2GetReal", self._getReal(self.c, buf.output_vr, buf.ny, buf.y))
        return buf.y_np.copy()

    def jacobian(self, t: float, x: np.ndarray, u: np.ndarray, method: str) -> np.ndarray:
        inst, buf = self.inst, self.buf
        jacobian.set_point(inst, buf, t, x, u)
        if method == "directional":
            return jacobian.directional(inst, buf, self.sys.coloring)
        return jacobian.finite_differences(inst, buf, t, x, u, self.sys.state_scale, self.sys.input_scale)

    def _jacobian_here(self, t: float, x: np.ndarray, u: np.ndarray, method: str) -> np.ndarray:
        """The Jacobian right after ``rhs(t, x)``: the instance already sits at (t, x, u)."""
        if method == "directional":
            return jacobian.directional(self.inst, self.buf, self.sys.coloring)
        return self.jacobian(t, x, u, method)

    # the run ---------------------------------------------------------------------------------
    def run(self, req: RunRequest, x0: np.ndarray, next_event: float | None) -> RunResult:
        times, w = req.times, req.w
        n, nx = len(times), self.buf.nx
        ny = self.buf.ny
        X = np.empty((nx, n))
        Y = np.empty((ny, n))
        res = RunResult(X, Y)
        x = x0.copy()
        m = max(1, int(req.substeps))
        stages = None
        if req.jac_stages:
            stages = Stages(m, np.diff(times) / m, np.empty((n - 1, m, 4, nx + ny, nx + self.buf.nu)), [])
            res.stages = stages
        cvode = _Cvode(self, x, times[0], req) if req.solver == "cvode" else None
        jumps = np.ones(n, bool)
        jumps[1:] = np.any(w[:, 1:] != w[:, :-1], axis=0)
        for k in range(n):
            t = times[k]
            u = w[:, k]
            if jumps[k]:
                self.set_inputs(u)
                if cvode is not None and k > 0:
                    cvode.reset(t, x)
            self._set_state(t, x)
            while _due(next_event, t):  # time events at this grid point: handled before recording
                x, next_event = self._handle_event(t, x, res, stages, k, cvode)
            X[:, k] = x
            Y[:, k] = self.outputs()
            if req.jac_at is not None and req.jac_at[k]:
                res.jac[k] = self.jacobian(t, x, u, req.jac_method)
            if k == n - 1:
                break
            t_end = times[k + 1]
            t_cur = t
            while next_event is not None and t_cur < next_event and not _due(next_event, t_end) \
                    and next_event < t_end:
                if stages is not None:
                    raise FmuError("a time event inside a grid interval: the exact RK4 adjoint needs "
                                   "events on grid points; put the event time on the grid or use "
                                   "solver='cvode'", fmu=self.sys.name, time=next_event)
                x = self._advance(cvode, t_cur, next_event, x, u, m, stages, k, req)
                t_cur = next_event
                self._set_state(t_cur, x)
                while _due(next_event, t_cur):
                    x, next_event = self._handle_event(t_cur, x, res, stages, k, cvode)
            x = self._advance(cvode, t_cur, t_end, x, u, m, stages, k, req)
            self._completed_step(t_end, x)
        if stages is not None:  # stage 1 of each interval's first substep is its grid point
            for k in range(n - 1):
                res.jac.setdefault(k, stages.jac[k, 0, 0])
        return res

    def _set_state(self, t: float, x: np.ndarray) -> None:
        inst, buf = self.inst, self.buf
        inst.time = t
        inst.check("fmi2SetTime", self._setTime(self.c, ctypes.c_double(t)))
        if buf.nx:
            buf.x_np[:] = x
            inst.check("fmi2SetContinuousStates", self._setX(self.c, buf.x, buf.nx))

    def _handle_event(self, t, x, res, stages, k, cvode):
        x_new, next_event, changed = self.sys.event_update(self.inst, self.buf, t, x)
        if _due(next_event, t):
            # FMI 2.0 requires nextEventTime > time after the event iteration; an FMU that reports
            # the current time again would loop forever, so a non-future event time is ignored
            next_event = None
        res.events.append((float(t), bool(changed)))
        if len(res.events) > 10000:
            raise FmuError("more than 10000 events: the FMU keeps scheduling time events",
                           fmu=self.sys.name, time=t)
        if changed and stages is not None:
            stages.state_jumps.append(k)
        if cvode is not None:
            cvode.reset(t, x_new)
        return x_new, next_event

    def _advance(self, cvode, t0, t1, x, u, m, stages, k, req) -> np.ndarray:
        if cvode is not None:
            return cvode.advance(t0, t1, x)
        return self._rk4(t0, t1, x, u, m, stages, k, req)

    def _completed_step(self, t: float, x: np.ndarray) -> None:
        if self.sys.completed_step_not_needed:
            return
        inst, buf = self.inst, self.buf
        inst.time = t
        inst.check("fmi2SetTime", self._setTime(self.c, ctypes.c_double(t)))
        if buf.nx:
            buf.x_np[:] = x
            inst.check("fmi2SetContinuousStates", self._setX(self.c, buf.x, buf.nx))
        enter, term = inst.lifecycle("completedIntegratorStep")
        if term:
            raise FmuError("the FMU asked to terminate the simulation", fmu=self.sys.name,
                           function="fmi2CompletedIntegratorStep", time=t)
        if enter:
            raise FmuError("the FMU requested a step event; state and step events are not supported "
                           "by the harness yet", fmu=self.sys.name, time=t)

    def _rk4(self, t0, t1, x, u, m, stages, k, req) -> np.ndarray:
        h = (t1 - t0) / m
        rhs = self.rhs
        method = req.jac_method
        for s in range(m):
            ts = t0 + s * h
            if stages is None:
                k1 = rhs(ts, x)
                k2 = rhs(ts + 0.5 * h, x + 0.5 * h * k1)
                k3 = rhs(ts + 0.5 * h, x + 0.5 * h * k2)
                k4 = rhs(ts + h, x + h * k3)
            else:
                J = stages.jac[k, s]
                here = self._jacobian_here
                k1 = rhs(ts, x)
                J[0] = here(ts, x, u, method)
                x2 = x + 0.5 * h * k1
                k2 = rhs(ts + 0.5 * h, x2)
                J[1] = here(ts + 0.5 * h, x2, u, method)
                x3 = x + 0.5 * h * k2
                k3 = rhs(ts + 0.5 * h, x3)
                J[2] = here(ts + 0.5 * h, x3, u, method)
                x4 = x + h * k3
                k4 = rhs(ts + h, x4)
                J[3] = here(ts + h, x4, u, method)
            x = x + (h / 6.0) * (k1 + 2.0 * k2 + 2.0 * k3 + k4)
        if not math.isfinite(x.sum()):
            raise FmuError("the state became NaN or infinite", fmu=self.sys.name, time=t1)
        return x


class _Cvode:
    """fmpy's CVode (BDF, dense) driven interval by interval, re-initialized where inputs jump."""

    def __init__(self, loop: MeLoop, x0: np.ndarray, t0: float, req: RunRequest) -> None:
        from fmpy.sundials import CVodeSolver

        self.loop = loop
        inst, buf = loop.inst, loop.buf
        f, c = inst.functions, inst.c
        nominals = np.asarray(loop.sys.state_scale, dtype=float)
        atol_over_rtol = req.atol / req.rtol

        def set_time(t):
            inst.time = t
            inst.check("fmi2SetTime", f["fmi2SetTime"](c, ctypes.c_double(t)))

        def get_x(px, nx):
            np.ctypeslib.as_array(px, (nx,))[:] = self.x

        def set_x(px, nx):
            inst.check("fmi2SetContinuousStates", f["fmi2SetContinuousStates"](c, px, nx))

        def get_dx(pdx, nx):
            inst.check("fmi2GetDerivatives", f["fmi2GetDerivatives"](c, pdx, nx))

        def get_z(pz, nz):
            return None

        def get_nominals(pn, nx):
            # CVode's absolute tolerance is nominal * rtol; scale so it equals atol for unit nominals
            np.ctypeslib.as_array(pn, (nx,))[:] = np.maximum(nominals, 1e-300) * atol_over_rtol

        class _NoInput:
            def apply(self, t):
                return None

        self.x = x0.copy()
        span = float(req.times[-1] - req.times[0])
        self.solver = CVodeSolver(nx=buf.nx, nz=0, get_x=get_x, set_x=set_x, get_dx=get_dx, get_z=get_z,
                                  get_nominals=get_nominals, set_time=set_time, input=_NoInput(),
                                  startTime=t0, maxStep=span, relativeTolerance=req.rtol,
                                  maxNumSteps=100000)

    def reset(self, t: float, x: np.ndarray) -> None:
        self.x = x.copy()
        self.solver.reset(t)

    def advance(self, t0: float, t1: float, x: np.ndarray) -> np.ndarray:
        self.x = x.copy()
        try:
            _, _, tret = self.solver.step(t0, t1)
        except RuntimeError as exc:
            raise FmuError(f"CVode failed: {exc}", fmu=self.loop.sys.name, time=t0) from None
        out = np.ctypeslib.as_array(self.solver.px, (self.loop.buf.nx,)).copy()
        if not np.all(np.isfinite(out)):
            raise FmuError("the state became NaN or infinite", fmu=self.loop.sys.name, time=t1)
        return out


def run_cs(system, inst, buf, req: RunRequest, state_vr) -> RunResult:
    """Co-simulation: one ``fmi2DoStep`` per grid interval, inputs set at each grid point."""
    times, w = req.times, req.w
    n = len(times)
    X = np.full((len(state_vr), n), np.nan)
    Y = np.empty((buf.ny, n))
    f, c = inst.functions, inst.c
    svr = (ctypes.c_uint * max(len(state_vr), 1))(*state_vr)
    sval = (ctypes.c_double * max(len(state_vr), 1))()
    for k in range(n):
        t = times[k]
        inst.time = t
        if buf.nu:
            buf.u_np[:] = w[:, k]
            inst.check("fmi2SetReal", f["fmi2SetReal"](c, buf.input_vr, buf.nu, buf.u))
        if buf.ny:
            inst.check("fmi2GetReal", f["fmi2GetReal"](c, buf.output_vr, buf.ny, buf.y))
        Y[:, k] = buf.y_np
        if len(state_vr):
            inst.check("fmi2GetReal", f["fmi2GetReal"](c, svr, len(state_vr), sval))
            X[:, k] = np.frombuffer(sval, dtype=float)[:len(state_vr)]
        if k == n - 1:
            break
        inst.check("fmi2DoStep", f["fmi2DoStep"](c, ctypes.c_double(t), ctypes.c_double(times[k + 1] - t), 1))
    if not np.all(np.isfinite(Y)):
        raise FmuError("the outputs became NaN or infinite", fmu=system.name, time=float(times[-1]))
    return RunResult(X, Y)
