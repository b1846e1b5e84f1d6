"""Jacobians of the FMU's right-hand side and outputs at one point, through FMI calls only.

``directional``: exact, by ``fmi2GetDirectionalDerivative`` (one call per known: states then
inputs; the unknowns are the state derivatives then the outputs).
``fd``: central differences of ``fmi2GetDerivatives``/``fmi2GetReal`` with steps scaled by
the variable's magnitude or its FMI ``nominal`` (never an absolute step).
Both return the stacked matrix ``[[A, B], [C, D]]`` of shape ``(nx + ny, nx + nu)``. Rows of
Integer/Boolean/Enumeration outputs and columns of non-Real inputs are zero (such values are
piecewise constant, and FMI 2.0 has no directional derivatives of them); FD perturbs only the
inputs that may be set in continuous-time mode (Real, continuous), the other columns are zero.
"""

from __future__ import annotations

import ctypes

import numpy as np

FD_REL_STEP = 6e-6  # ~ cbrt(machine epsilon): the optimum for central differences


def set_point(inst, buf, t: float, x: np.ndarray, u: np.ndarray) -> None:
    """Put the instance at (t, x, u) in continuous-time mode."""
    f, c = inst.functions, inst.c
    inst.time = t
    inst.check("fmi2SetTime", f["fmi2SetTime"](c, ctypes.c_double(t)))
    if buf.nu:
        buf.u_np[:] = u
        if buf.ct_all:
            inst.check("fmi2SetReal", f["fmi2SetReal"](c, buf.input_vr, buf.nu, buf.u))
        elif buf.ct_input.any():
            inst.set_values(buf.inputs, u, buf.ct_input)
    if buf.nx:
        buf.x_np[:] = x
        inst.check("fmi2SetContinuousStates", f["fmi2SetContinuousStates"](c, buf.x, buf.nx))


def _sensitivities(buf) -> np.ndarray:
    """The last directional-derivative result on the rows of ``[[A, B], [C, D]]``."""
    if buf.n_unknown == buf.nx + buf.ny:
        return buf.sens_np
    full = np.zeros(buf.nx + buf.ny)
    full[buf.unknown_rows] = buf.sens_np[:buf.n_unknown]
    return full


class Coloring:
    """Column groups of the Jacobian that share no row (Curtis–Powell–Reed compression).

    The sparsity comes from the model description's ``ModelStructure`` dependencies (a missing
    dependency list means a dense row). One directional-derivative call per group, seeding every
    column of the group with 1, gives all of their entries at once, since each row of the result
    belongs to exactly one column of the group. The once-per-FMU cross-check against dense
    central differences catches a model description whose dependencies are wrong.
    """

    def __init__(self, pattern: np.ndarray, known_vr) -> None:
        self.pattern = pattern.astype(bool)
        nunk, nk = pattern.shape
        colors: list[list[int]] = []
        rows_of: list[np.ndarray] = []
        for j in range(nk):
            if not self.pattern[:, j].any():
                continue  # a column without entries needs no seed (e.g. a non-Real input)
            for c, members in enumerate(colors):
                if not np.any(rows_of[c] & self.pattern[:, j]):
                    members.append(j)
                    rows_of[c] = rows_of[c] | self.pattern[:, j]
                    break
            else:
                colors.append([j])
                rows_of.append(self.pattern[:, j].copy())
        self.groups = colors
        self.vr = [(ctypes.c_uint * len(g))(*[known_vr[j] for j in g]) for g in colors]
        self.seeds = [(ctypes.c_double * len(g))(*([1.0] * len(g))) for g in colors]
        # for each group: (rows, cols) of the entries it yields
        self.scatter = []
        for g in colors:
            rows, cols = [], []
            for j in g:
                r = np.nonzero(self.pattern[:, j])[0]
                rows.extend(r)
                cols.extend([j] * len(r))
            self.scatter.append((np.array(rows, int), np.array(cols, int)))


def directional(inst, buf, coloring: Coloring | None = None) -> np.ndarray:
    """``[[A, B], [C, D]]`` at the instance's current point, by directional derivatives."""
    f, c = inst.functions["fmi2GetDirectionalDerivative"], inst.c
    nk, nunk = buf.nx + buf.nu, buf.nx + buf.ny
    n_unknown = buf.n_unknown
    if coloring is not None:
        out = np.zeros((nunk, nk))
        for vr, seed, g, (rows, cols) in zip(coloring.vr, coloring.seeds, coloring.groups,
                                             coloring.scatter, strict=True):
            inst.check("fmi2GetDirectionalDerivative", f(c, buf.unknown_vr, n_unknown, vr, len(g), seed, buf.sens))
            out[rows, cols] = _sensitivities(buf)[rows]
        return out
    out = np.zeros((nunk, nk))
    seed = (ctypes.c_double * 1)(1.0)
    for j in buf.known_cols:
        buf.single_known[0] = buf.known_vr[j]
        inst.check("fmi2GetDirectionalDerivative",
                   f(c, buf.unknown_vr, n_unknown, buf.single_known, 1, seed, buf.sens))
        out[:, j] = _sensitivities(buf)
    return out


def _evaluate(inst, buf) -> np.ndarray:
    f, c = inst.functions, inst.c
    if buf.nx:
        inst.check("fmi2GetDerivatives", f["fmi2GetDerivatives"](c, buf.dx, buf.nx))
    if buf.ny:
        inst.get_values(buf.outputs, buf.y_np)
    return np.concatenate([buf.dx_np, buf.y_np])


def finite_differences(inst, buf, t: float, x: np.ndarray, u: np.ndarray,
                       x_scale: np.ndarray, u_scale: np.ndarray) -> np.ndarray:
    """``[[A, B], [C, D]]`` at (t, x, u) by central differences; leaves the instance at (t, x, u)."""
    nx, nu = buf.nx, buf.nu
    out = np.zeros((nx + buf.ny, nx + nu))
    for j in range(nx + nu):
        if j >= nx and not buf.ct_input[j - nx]:
            continue  # cannot be set in continuous-time mode: no sensitivity through this call
        xp, up = x.copy(), u.copy()
        if j < nx:
            h = FD_REL_STEP * max(abs(x[j]), x_scale[j])
            xp[j] += h
            set_point(inst, buf, t, xp, u)
            fp = _evaluate(inst, buf)
            xp[j] -= 2 * h
            set_point(inst, buf, t, xp, u)
        else:
            k = j - nx
            h = FD_REL_STEP * max(abs(u[k]), u_scale[k])
            up[k] += h
            set_point(inst, buf, t, x, up)
            fp = _evaluate(inst, buf)
            up[k] -= 2 * h
            set_point(inst, buf, t, x, up)
        fm = _evaluate(inst, buf)
        out[:, j] = (fp - fm) / (2 * h)
    set_point(inst, buf, t, x, u)
    return out
