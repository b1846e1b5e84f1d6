"""Costate (adjoint) gradients of the robustness surrogate with respect to x0 and the input samples.

Two costs (paper §4.2): ``"distance"`` is the paper's J = ½‖y(t*) − z*‖² (it stops at the
predicate boundary); ``"robustness"`` is the signed robustness ρ itself (∂ρ/∂y(t*) from the
monitor), which keeps pushing past zero. Both depend on the trajectory only through the
critical signals at the critical sample k*; t* and z* are held fixed (the robustness is a
max/min of such terms, so this is a subgradient — exact where the critical point is unique).

Two modes:

``"discrete"``
    The exact gradient of the simulation *as the harness computes it*: the fixed-step RK4
    map x_{k+1} = Φ(x_k, w_k) with inputs held over each grid interval, differentiated
    through its four stages with the FMU's Jacobians at the stage points (recorded during the
    simulation with ``record_stages``). Matches finite differences of that simulation to
    round-off; approximate only where the model itself is not differentiable (kinks of lookup
    tables, saturation edges) and across events that change continuous states.

``"continuous"``
    The paper's optimise-then-discretise scheme: A(t), B(t) interpolated linearly between the
    grid Jacobians (eq. AB), λ̇ = −A(t)ᵀλ integrated backward from λ(t*) (RK4 on the grid), and
    the gradient of each held input sample w_k is ∫_{t_k}^{t_{k+1}} B(t)ᵀλ(t) dt (trapezoid).
    Needs Jacobians at sample times only (every grid point, or every ``stride``-th one with the
    paper's linear interpolation in between: a fraction of the discrete mode's); approximates the
    gradient of the exact flow, so it differs from the simulation's gradient by the
    discretization error.

The descent directions of Algorithm 1 are δx0 = −λ(0) (restricted to the searchable initial
states) and δw = −∂J/∂w.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .stl import Robustness
from .trace import Trace

COSTS = ("distance", "robustness")
MODES = ("discrete", "continuous", "sampled")  # "sampled": fmu_falsifier.sampled (discrete states)


@dataclass(frozen=True)
class Gradient:
    """∂cost/∂x0 (over the named initial states) and ∂cost/∂w (over every input sample)."""

    cost: float
    dx0: np.ndarray
    dw: np.ndarray
    mode: str
    cost_kind: str
    critical_index: int


def terminal_sensitivity(trace: Trace, rob: Robustness, cost: str) -> tuple[float, dict[str, float]]:
    """The cost value and ∂cost/∂(signal value at t*) for each critical signal."""
    if cost == "robustness":
        return float(rob.value), {k: float(v) for k, v in rob.gradient.items()}
    if cost != "distance":
        raise ValueError(f"cost {cost!r}: expected one of {', '.join(COSTS)}")
    g = {}
    value = 0.0
    for name, z in rob.critical_point.items():
        diff = float(rob.signal_values[name]) - float(z)
        g[name] = diff
        value += 0.5 * diff * diff
    return value, g


def _terminal(trace: Trace, jac_k: np.ndarray, g: dict[str, float], nx: int, cz_k: np.ndarray | None = None):
    """λ(t*) and the direct ∂cost/∂w_{k*} from ∂cost/∂y through C, D (states, inputs by identity).

    With ``cz_k`` (∂y/∂z at t*, :mod:`fmu_falsifier.sampled`) λ runs over (x, z).
    """
    nz = 0 if cz_k is None else cz_k.shape[1]
    lam = np.zeros(nx + nz)
    du = np.zeros(len(trace.input_names))
    for name, gy in g.items():
        if name in trace.output_names:
            out = trace.output_names.index(name)
            lam[:nx] += gy * jac_k[nx + out, :nx]
            if nz:
                lam[nx:] += gy * cz_k[out]
            du += gy * jac_k[nx + out, nx:]
        elif name in trace.state_names:
            lam[trace.state_names.index(name)] += gy
        elif name in trace.input_names:
            du[trace.input_names.index(name)] += gy
        else:
            raise KeyError(f"critical signal {name!r} is not in the trace")
    return lam, du


def gradient(trace: Trace, rob: Robustness, *, mode: str = "discrete", cost: str = "robustness",
             initial_states: tuple[str, ...] = (), grid_jacobians: dict[int, np.ndarray] | None = None
             ) -> Gradient:
    """The adjoint gradient of ``cost`` for the trajectory ``trace`` and its robustness ``rob``.

    ``discrete`` needs ``trace.stages`` (simulate with ``record_stages=True``) and the Jacobian at
    the critical grid point; ``continuous`` needs the Jacobians at grid points 0..k*. Both are
    read from ``trace.info["jacobians"]`` unless ``grid_jacobians`` is given.
    """
    if mode not in MODES:
        raise ValueError(f"mode {mode!r}: expected one of {', '.join(MODES)}")
    if mode == "sampled":
        from .sampled import sampled_gradient

        return sampled_gradient(trace, rob, cost=cost, initial_states=initial_states)
    jac = grid_jacobians if grid_jacobians is not None else trace.info.get("jacobians", {})
    nx = len(trace.state_names)
    nu = len(trace.input_names)
    n = len(trace.times)
    ks = int(rob.critical_index)
    value, g = terminal_sensitivity(trace, rob, cost)
    dw = np.zeros((nu, n))
    if mode == "discrete":
        if ks not in jac:
            raise ValueError(f"no Jacobian at the critical grid point {ks} (t={trace.times[ks]:g}); "
                             "simulate with record_stages=True")
        lam, du_star = _terminal(trace, jac[ks], g, nx)
        dw[:, ks] += du_star
        lam = _discrete_backward(trace, lam, dw, ks)
    else:
        J = _interpolated(trace.times, jac, ks)
        lam, du_star = _terminal(trace, J[ks], g, nx)
        dw[:, ks] += du_star
        lam = _continuous_backward(trace, J, lam, dw, ks, nx)
    dx0 = np.array([lam[trace.state_names.index(s)] if s in trace.state_names else 0.0
                    for s in initial_states])
    return Gradient(value, dx0, dw, mode, cost, ks)


def _discrete_backward(trace: Trace, lam: np.ndarray, dw: np.ndarray, ks: int) -> np.ndarray:
    st = trace.stages
    if st is None:
        raise ValueError("discrete mode needs the RK4 stage Jacobians: simulate with solver='rk4' "
                         "and record_stages=True")
    nx = lam.shape[0]
    M, N = _rk4_step_jacobians(st, nx, ks)
    for k in range(ks - 1, -1, -1):
        dw[:, k] += N[k].T @ lam
        lam = M[k].T @ lam
    return lam


def _rk4_step_jacobians(st, nx: int, ks: int) -> tuple[np.ndarray, np.ndarray]:
    """∂x_{k+1}/∂x_k and ∂x_{k+1}/∂w_k of the RK4 grid step, batched over k < ks.

    Forward differentiation of the four stages with the stage Jacobians (the same products the
    reverse sweep would form, but as batched matrix products instead of a Python loop).
    """
    I = np.eye(nx)
    M = N = None
    for s in range(st.substeps):
        J = st.jac[:ks, s]
        A, B = J[:, :, :nx, :nx], J[:, :, :nx, nx:]
        h = st.h[:ks, None, None]
        k1x, k1u = A[:, 0], B[:, 0]
        k2x = A[:, 1] @ (I + 0.5 * h * k1x)
        k2u = B[:, 1] + A[:, 1] @ (0.5 * h * k1u)
        k3x = A[:, 2] @ (I + 0.5 * h * k2x)
        k3u = B[:, 2] + A[:, 2] @ (0.5 * h * k2u)
        k4x = A[:, 3] @ (I + h * k3x)
        k4u = B[:, 3] + A[:, 3] @ (h * k3u)
        Ms = I + (h / 6.0) * (k1x + 2 * k2x + 2 * k3x + k4x)
        Ns = (h / 6.0) * (k1u + 2 * k2u + 2 * k3u + k4u)
        if M is None:
            M, N = Ms, Ns
        else:
            M, N = Ms @ M, Ms @ N + Ns
    return M, N


def _continuous_backward(trace: Trace, J: np.ndarray, lam: np.ndarray, dw: np.ndarray,
                         ks: int, nx: int) -> np.ndarray:
    """RK4 on λ̇ = −A(t)ᵀλ backward over each grid interval, A linear in t; trapezoid for ∫Bᵀλ."""
    if ks == 0:
        return lam
    h = np.diff(trace.times[: ks + 1])[:, None, None]
    A0, A1 = J[:ks, :nx, :nx], J[1: ks + 1, :nx, :nx]
    B0, B1 = J[:ks, :nx, nx:], J[1: ks + 1, :nx, nx:]
    At1, Atm, At0 = A1.transpose(0, 2, 1), (0.5 * (A0 + A1)).transpose(0, 2, 1), A0.transpose(0, 2, 1)
    I = np.eye(nx)
    K1 = At1
    K2 = Atm @ (I + 0.5 * h * K1)
    K3 = Atm @ (I + 0.5 * h * K2)
    K4 = At0 @ (I + h * K3)
    R = I + (h / 6.0) * (K1 + 2 * K2 + 2 * K3 + K4)          # λ_k = R_k λ_{k+1}
    G = 0.5 * h * (B1.transpose(0, 2, 1) + B0.transpose(0, 2, 1) @ R)  # ∫ Bᵀλ over the interval
    for k in range(ks - 1, -1, -1):
        dw[:, k] += G[k] @ lam
        lam = R[k] @ lam
    return lam


def _interpolated(t: np.ndarray, jac: dict[int, np.ndarray], ks: int) -> np.ndarray:
    """The paper's eq. (AB): Jacobians at every grid point 0..ks, linear in time between samples."""
    samples = np.array(sorted(jac), dtype=int)
    if len(samples) == 0 or samples[0] != 0 or samples[-1] < ks:
        raise ValueError(f"continuous mode needs Jacobians at sample times covering grid points "
                         f"0..{ks}; simulate with jacobians_at including 0 and the last point")
    samples = samples[: np.searchsorted(samples, ks) + 1]
    S = np.stack([jac[int(k)] for k in samples])
    if len(samples) == ks + 1:
        return S
    ts = t[samples]
    tt = t[: ks + 1]
    pos = np.clip(np.searchsorted(ts, tt, side="right") - 1, 0, max(len(ts) - 2, 0))
    if len(ts) == 1:
        return np.repeat(S, ks + 1, axis=0)
    alpha = ((tt - ts[pos]) / (ts[pos + 1] - ts[pos]))[:, None, None]
    return (1 - alpha) * S[pos] + alpha * S[pos + 1]
