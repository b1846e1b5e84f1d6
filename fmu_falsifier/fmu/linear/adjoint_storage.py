"""The ``adjoint`` gradient storage: stage states instead of stage Jacobians (FMI 3.0 adjoint derivatives).

When the FMU declares ``providesAdjointDerivatives``, the RK4 run records only the point of each
stage, ``(t, x, u)`` (``Stages.jac`` holds ``1 + nx + nu`` numbers per stage instead of an
``(nx + ny) × (nx + nu)`` Jacobian), and the backward pass asks the FMU for each stage's
vector–Jacobian product ``[A, B]ᵀ c = cᵀ ∂f/∂(x, u)`` with one ``fmi3GetAdjointDerivative`` call
(unknowns: the state derivatives, seed ``c``; knowns: the states and the Float64 continuous
inputs). Memory is a trajectory of stage states, not of Jacobians; the cost is one call per stage
per gradient, the same count as the stage Jacobians' colouring would make of directional calls
in one direction only.

The instance is put back at each stage point by ``set_time``/``set_inputs``/``set_states`` after the
run, so the FMU's discrete state must be the one of the run: the storage is used for runs without
events only (``FmuSystem`` falls back to the stored Jacobians when a run had one).
"""

from __future__ import annotations

import ctypes

import numpy as np

from ...errors import FmuError
from .jacobian import set_point

STORAGE = "adjoint"


def chosen(system, solver: str, jac_method: str, requested: str) -> bool:
    """Whether a run of ``system`` keeps stage points for the FMU's adjoint derivatives instead of
    stage Jacobians: when asked for (``requested == "adjoint"``; refused in one line where
    impossible), or on ``auto`` for an FMU that provides them, has no event indicators and has not
    had an event in such a run (``system.adjoint_failure``)."""
    why = None
    if not system.capabilities.adjoint_derivatives:
        why = "the FMU does not provide adjoint derivatives (providesAdjointDerivatives is not true)"
    elif system.structure.n_event_indicators:
        why = f"the FMU has {system.structure.n_event_indicators} event indicator(s)"
    elif solver != "rk4":
        why = f"solver {solver!r} has no RK4 stages"
    elif system.adjoint_failure is not None:
        why = system.adjoint_failure
    if requested == STORAGE and why is not None:
        raise FmuError(f"gradient storage 'adjoint' is not possible: {why}", fmu=system.name)
    return requested == STORAGE or (requested == "auto" and why is None and jac_method == "directional")


class AdjointStages:
    """``[A, B]ᵀ c`` at recorded stage points of one FMU instance, by ``fmi3GetAdjointDerivative``."""

    def __init__(self, system, inst, buf, initialization: tuple) -> None:
        """``initialization``: the run's ``FmuSystem.initialize`` arguments, to re-initialize the
        instance (start values, parameters) when another run has used it since."""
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
        self._sens_x, self._sens_u = self.sens_np[:nx], self.sens_np[nx:]
        self._u_cols = np.flatnonzero(buf.ct_input)
        self._u_set: bytes | None = None   # the inputs the instance holds (bytes of u), None: unknown
        self.calls = 0
        self.initialization = initialization
        self.run = system.run_id

    def _at(self, point: np.ndarray) -> None:
        nx = self.nx
        if self.system.run_id != self.run or self.system.instance is not self.inst:
            # another run since (other start values or parameters): this run's initialization again
            self.system.initialize(*self.initialization)
            if self.system.instance is not self.inst:
                raise FmuError("the instance of this trace's run was replaced (after a fatal error); "
                               "simulate again for its adjoint derivatives", fmu=self.system.name)
            self.run = self.system.run_id
        set_point(self.inst, self.buf, float(point[0]), point[1:1 + nx], point[1 + nx:1 + nx + self.nu])
        self._time.value = float(point[0])
        self._u_set = point[1 + nx:1 + nx + self.nu].tobytes()

    def _stage(self, point: np.ndarray) -> None:
        """One adjoint call at ``point`` with the seed already in place: the inputs are set only
        when they differ from those the instance holds (an RK4 step's four stages share them),
        the time only when it changed (stages 2 and 3 share it)."""
        nx = self.nx
        if point[1 + nx:].tobytes() != self._u_set:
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
        status = self.call()
        self.calls += 1
        if status > 1:
            self.inst.check("adjoint", status)

    def step_vjp(self, points: np.ndarray, h: float, lam: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """One RK4 step of the backward pass at its four stage ``points``: ``(∂x_{k+1}/∂x_k)ᵀλ`` and
        ``(∂x_{k+1}/∂u)ᵀλ``, the arithmetic of ``gradients.discrete.rk4_step_vjp`` written into the
        call's seed buffer in place (the same terms, the four stages' sum taken from the last stage
        on: equal to round-off; a few vector operations per stage instead of a dozen, so that the
        pass costs little more than its adjoint calls)."""
        if self.system.run_id != self.run or self.system.instance is not self.inst:
            self._at(points[3])   # re-initializes first (see _at)
        seed, sx, su = self.seed_np, self._sens_x, self._sens_u
        lam6 = (h / 6.0) * lam
        lam3 = (h / 3.0) * lam
        seed[:] = lam6
        self._stage(points[3])
        gx, gu = sx.copy(), su.copy()
        np.multiply(sx, h, out=seed)
        seed += lam3
        self._stage(points[2])
        gx += sx
        gu += su
        np.multiply(sx, 0.5 * h, out=seed)
        seed += lam3
        self._stage(points[1])
        gx += sx
        gu += su
        np.multiply(sx, 0.5 * h, out=seed)
        seed += lam6
        self._stage(points[0])
        gx += sx
        gu += su
        gx += lam
        if len(self._u_cols) == self.nu:
            return gx, gu
        out = np.zeros(self.nu)
        out[self._u_cols] = gu
        return gx, out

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
