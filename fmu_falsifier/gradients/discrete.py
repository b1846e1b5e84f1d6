"""The exact backward pass of the fixed-step RK4 simulation (``mode="discrete"``).

The grid step map x_{k+1} = Φ(x_k, w_k), inputs held over each grid interval, differentiated
through its four stages with the FMU's Jacobians at the stage points (recorded during the
simulation with ``record_stages``): :func:`rk4_step_jacobians` gives ∂x_{k+1}/∂x_k and
∂x_{k+1}/∂w_k, :func:`discrete_backward` sweeps the costate back through them.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from ..trace import Trace
from .events import event_steps, grid_jump


def discrete_backward(trace: Trace, lam: np.ndarray, dw: np.ndarray, ks: int) -> np.ndarray:
    """λ_0 from λ(t*) at grid point ``ks``, adding each step's ∂cost/∂w_k into ``dw`` on the way."""
    st = trace.stages
    if st is None:
        raise ValueError("discrete mode needs the RK4 stage Jacobians: simulate with solver='rk4' "
                         "and record_stages=True")
    nx = lam.shape[0]
    M, N = rk4_step_jacobians(st, nx, ks)
    event_steps(st, M, N, ks)             # intervals with located events: their own chain (events.py)
    for k in range(ks - 1, -1, -1):
        lam = grid_jump(st, lam, dw, k + 1)   # events at grid point k+1, before it is recorded
        dw[:, k] += N[k].T @ lam
        lam = M[k].T @ lam
    return grid_jump(st, lam, dw, 0)


def rk4_step_jacobians(st: Any, nx: int, ks: int) -> tuple[np.ndarray, np.ndarray]:
    """∂x_{k+1}/∂x_k and ∂x_{k+1}/∂w_k of the RK4 grid step, batched over k < ks.

    ``st``: the trace's :class:`~fmu_falsifier.fmu.integrate.Stages` (or anything with its
    ``substeps``, ``h`` and ``jac``; the stage Jacobians may have extra known columns after the
    states, which then come out as extra columns of ∂x_{k+1}/∂w_k).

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
