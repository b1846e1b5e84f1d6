"""Jacobians of the FMU's right-hand side and outputs at one point, through FMI calls only.

``directional``: exact, by ``fmi2GetDirectionalDerivative`` (one call per known: states then
inputs; the unknowns are the state derivatives then the outputs).
``fd``: central differences of ``fmi2GetDerivatives``/``fmi2GetReal`` with steps scaled by
the variable's magnitude or its FMI ``nominal`` (never an absolute step).
``one_sided``: forward and backward differences with the same steps, one matrix each (what tells a
kink from a wrong derivative, :mod:`~fmu_falsifier.fmu.linear.nonsmooth`).
Each gives the stacked matrix ``[[A, B], [C, D]]`` of shape ``(nx + ny, nx + nu)``. Rows of
Integer/Boolean/Enumeration outputs and columns of non-Real inputs are zero (such values are
piecewise constant, and FMI 2.0 has no directional derivatives of them); FD perturbs only the
inputs that may be set in continuous-time mode (Real, continuous), the other columns are zero.
"""

from __future__ import annotations

import ctypes
from collections.abc import Callable

import numpy as np

from ..variables import NOT_SIGNALS, harness_type

FD_REL_STEP = 6e-6  # ~ cbrt(machine epsilon): the optimum for central differences
#: the method name of :func:`one_sided_differences` inside a simulation (grid points only, dense)
ONE_SIDED = "one_sided"


def set_point(inst, buf, t: float, x: np.ndarray, u: np.ndarray) -> None:
    """Put the instance at (t, x, u) in continuous-time mode."""
    c = inst.c
    inst.time = t
    inst.check("set_time", inst.op("set_time")(c, ctypes.c_double(t)))
    if buf.nu:
        buf.u_np[:] = u
        if buf.ct_all:
            inst.check("set_float64", inst.op("set_float64")(c, buf.input_vr, buf.nu, buf.u))
        elif buf.ct_input.any():
            inst.set_values(buf.inputs, u, buf.ct_input)
    if buf.nx:
        buf.x_np[:] = x
        inst.check("set_states", inst.op("set_states")(c, buf.x, buf.nx))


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


def coloring_from(md, structure, buf) -> Coloring | None:
    """The colouring of ``[[A, B], [C, D]]`` from ``md``'s ModelStructure dependencies (``structure``:
    the FMU's :class:`~fmu_falsifier.fmu.variables.Structure`, ``buf`` its Buffers); ``None`` when
    it gives nothing to gain."""
    s = structure
    if buf.arrays:
        return None   # FMI 3.0 arrays: a call per element (DirectionalCalls), no colouring
    knowns = list(s.states) + list(s.inputs)
    index = {name: j for j, name in enumerate(knowns)}
    fmu_outputs = [o for o in md.outputs if harness_type(o.variable.type) not in NOT_SIGNALS]
    rows = list(md.derivatives) + fmu_outputs
    if len(rows) != len(s.states) + s.n_fmu_outputs:
        return None
    rows += [None] * len(s.recorded_locals)
    pattern = np.ones((len(rows), len(knowns)), bool)
    pattern[:, len(s.states):] &= buf.real_input[None, :]  # non-Real inputs: zero columns
    for i, unknown in enumerate(rows):
        if unknown is None or (i >= len(s.states) and not buf.real_output[i - len(s.states)]):
            pattern[i] = False  # an Integer/Boolean/Enumeration output or recorded local: zero row
            continue
        if unknown.dependencies is None:
            continue
        pattern[i] = False
        for v in unknown.dependencies:
            if v.name in index:
                pattern[i, index[v.name]] = index[v.name] < len(s.states) or \
                    bool(buf.real_input[index[v.name] - len(s.states)])
            else:
                pattern[i] = True  # depends on something that is neither state nor input
                break
    pattern[:, len(s.states):] &= buf.real_input[None, :]
    for r, i in enumerate(buf.row_alias):   # an output that is a state: its own entry, whatever is declared
        if i >= 0:
            pattern[r] = False
            pattern[r, i] = True
    col = Coloring(pattern, s.state_vr + s.input_vr)
    return col if len(col.groups) < len(knowns) else None


class DirectionalCalls:
    """The directional-derivative calls of one Jacobian, prebound (:meth:`Instance.prebound`): one per
    colour of ``coloring`` (or per Real known without one), each writing its sensitivities into its own
    row of :attr:`sens`; then one gather puts every entry where it belongs.

    Row ``g`` of ``sens`` holds call ``g``'s result on the Real unknowns, plus a trailing zero that the
    rows the FMU is not asked for (Integer/Boolean outputs) read. The entries, their order and their
    values are those of one call per colour followed by a scatter per colour: the same numbers, fewer
    Python operations (a Jacobian of the steam condenser, 8 calls: ~100 µs before, ~20 µs now).
    """

    FUNCTION = "directional"   # fmi2GetDirectionalDerivative / fmi3GetDirectionalDerivative

    def __init__(self, inst, buf, coloring: Coloring | None) -> None:
        self.buf, self.coloring = buf, coloring
        nunk, nrows, nk = buf.n_unknown, buf.nx + buf.ny, buf.nx + buf.nu
        where = np.full(nrows, nunk)          # row of [[A, B], [C, D]] -> its column in sens (else the zero)
        where[buf.unknown_rows] = np.arange(nunk)
        self.alias = buf.row_alias
        if coloring is not None and not buf.arrays:
            knowns = list(zip(coloring.vr, coloring.seeds, (len(g) for g in coloring.groups), strict=True))
            rows_of = [rows for rows, _ in coloring.scatter]
            cols_of = [cols for _, cols in coloring.scatter]
        else:
            one = (ctypes.c_double * 1)(1.0)
            knowns = [((ctypes.c_uint * 1)(buf.known_vr[j]), one, 1) for j in buf.known_cols]
            rows_of = [np.arange(nrows) for _ in buf.known_cols]
            cols_of = [np.full(nrows, j) for j in buf.known_cols]
        width = nunk + 2                      # the FMU's sensitivities, then a zero and a one
        self.sens = np.zeros((max(len(knowns), 1), width))
        self.sens[:, nunk + 1] = 1.0
        self.calls = []
        if buf.arrays:   # FMI 3.0 arrays: one call per known element, each array's reference once
            knowns = [(vr, seed, 1) for vr, seed, _ in buf.array_knowns]
            rows_of = [np.arange(nrows) for _ in buf.known_cols]
            cols_of = [np.full(nrows, j) for j in buf.known_cols]
        for g, (vr, seed, n) in enumerate(knowns):
            row = (ctypes.c_double * max(nunk, 1)).from_buffer(self.sens, g * width * self.sens.itemsize)
            if buf.arrays:   # with nSeed (the array's size) and nSensitivity (the unknowns' elements)
                self.calls.append(inst.prebound(self.FUNCTION, buf.array_unknown_vr, len(buf.array_unknown_vr),
                                                vr, n, seed, row, len(seed), nunk))
            else:
                self.calls.append(inst.prebound(self.FUNCTION, buf.unknown_vr, nunk, vr, n, seed, row))
        self.where = where
        self.src = np.concatenate([self.sources(g, r, c) for g, (r, c) in enumerate(zip(rows_of, cols_of, strict=True))]
                                  or [np.zeros(0, int)])
        rows = np.concatenate(rows_of or [np.zeros(0, int)]).astype(int)
        cols = np.concatenate(cols_of or [np.zeros(0, int)]).astype(int)
        self.dest = rows * nk + cols
        self.shape = (nrows, nk)
        self.flat = self.sens.reshape(-1)
        self.values_src: dict[int, tuple] = {}   # id(pattern) -> (pattern, where its values are in flat)

    def sources(self, g: int, rows: np.ndarray, cols: np.ndarray) -> np.ndarray:
        """Where in the flat ``sens`` call ``g``'s entries ``(rows, cols)`` are: the FMU's value, or
        for an output row that is a state (``Buffers.row_alias``) the one at its state, else the zero."""
        width = self.sens.shape[1]
        rows, cols = np.asarray(rows, int), np.asarray(cols, int)
        alias = self.alias[rows]
        at = np.where(alias < 0, self.where[rows], np.where(cols == alias, width - 1, width - 2))
        return g * width + at

    @classmethod
    def of(cls, inst, buf, coloring: Coloring | None) -> DirectionalCalls:
        """The instance's calls for ``buf`` and ``coloring`` (built on first use, kept on the instance)."""
        calls = inst.hot.get(cls.FUNCTION)
        if calls is None or calls.buf is not buf or calls.coloring is not coloring:
            calls = inst.hot[cls.FUNCTION] = cls(inst, buf, coloring)
        return calls

    def run(self, inst) -> np.ndarray:
        """Every call, each status checked at once; the flat sensitivities (:attr:`sens`)."""
        for call in self.calls:
            if (status := call()) > 1:
                inst.check(self.FUNCTION, status)
        return self.flat

    def dense(self, inst) -> np.ndarray:
        out = np.zeros(self.shape[0] * self.shape[1])
        out[self.dest] = self.run(inst)[self.src]
        return out.reshape(self.shape)


def directional(inst, buf, coloring: Coloring | None = None) -> np.ndarray:
    """``[[A, B], [C, D]]`` at the instance's current point, by directional derivatives."""
    return DirectionalCalls.of(inst, buf, coloring).dense(inst)


def _evaluate(inst, buf) -> np.ndarray:
    """State derivatives and outputs at the point :func:`set_point` put the instance at.

    In an order no exporter can break: the outputs first, then the states set again (which marks
    the point as changed), then the derivatives. A lazily evaluating FMU (OpenModelica) computes
    only the derivatives in ``fmi2GetDerivatives`` and clears its "needs update" flag, so outputs
    read after it are those of the previous point; another may do the same the other way round.
    FMI 2.0 allows either, so each read follows a fresh set."""
    c = inst.c
    if buf.ny:
        inst.get_values(buf.outputs, buf.y_np)
    if buf.nx:
        if buf.ny:
            inst.check("set_states", inst.op("set_states")(c, buf.x, buf.nx))
        inst.check("get_derivatives", inst.op("get_derivatives")(c, buf.dx, buf.nx))
    return np.concatenate([buf.dx_np, buf.y_np])


def _columns(inst, buf, t: float, x: np.ndarray, u: np.ndarray, x_scale: np.ndarray, u_scale: np.ndarray):
    """Each column ``j`` that finite differences perturb, as ``(j, h, f(+h), f(-h))``: steps scaled by
    the variable's magnitude or its FMI ``nominal``; leaves the instance at (t, x, u)."""
    nx, nu = buf.nx, buf.nu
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
        yield j, h, fp, _evaluate(inst, buf)
    set_point(inst, buf, t, x, u)


def finite_differences(inst, buf, t: float, x: np.ndarray, u: np.ndarray,
                       x_scale: np.ndarray, u_scale: np.ndarray) -> np.ndarray:
    """``[[A, B], [C, D]]`` at (t, x, u) by central differences; leaves the instance at (t, x, u)."""
    out = np.zeros((buf.nx + buf.ny, buf.nx + buf.nu))
    for j, h, fp, fm in _columns(inst, buf, t, x, u, x_scale, u_scale):
        out[:, j] = (fp - fm) / (2 * h)
    return out


def one_sided_differences(inst, buf, t: float, x: np.ndarray, u: np.ndarray,
                          x_scale: np.ndarray, u_scale: np.ndarray) -> np.ndarray:
    """Forward and backward differences of ``[[A, B], [C, D]]`` at (t, x, u), stacked (shape
    ``(2, nx + ny, nx + nu)``), with the steps of :func:`finite_differences` (whose central
    differences are their mean, up to rounding): where they disagree the point is a kink, and a
    derivative that matches one side is right there (:mod:`~fmu_falsifier.fmu.linear.nonsmooth`).
    One evaluation more than central differences; leaves the instance at (t, x, u)."""
    set_point(inst, buf, t, x, u)
    f0 = _evaluate(inst, buf)
    out = np.zeros((2, buf.nx + buf.ny, buf.nx + buf.nu))
    for j, h, fp, fm in _columns(inst, buf, t, x, u, x_scale, u_scale):
        out[0, :, j] = (fp - f0) / h
        out[1, :, j] = (f0 - fm) / h
    return out


class SparsePattern:
    """The nonzero entries of ``[[A, B], [C, D]]`` in the colouring's order: a Jacobian kept as one vector.

    Entry ``e`` of a values vector is ``J[rows[e], cols[e]]``; group ``g`` of the colouring fills
    ``values[slices[g]]`` from one directional-derivative call. The backward passes need only
    ``[A, B]ᵀ c`` (:meth:`vjp`), a weighted ``bincount`` over the state-derivative rows.
    """

    def __init__(self, rows: np.ndarray, cols: np.ndarray, shape: tuple[int, int], nx: int,
                 slices: list[slice] | None = None, group_rows: list[np.ndarray] | None = None) -> None:
        self.rows, self.cols = np.asarray(rows, int), np.asarray(cols, int)
        self.shape, self.nx = shape, nx
        self.nnz = len(self.rows)
        self.slices, self.group_rows = slices or [], group_rows or []
        state = np.flatnonzero(self.rows < nx)
        self.x_entries, self.x_rows, self.x_cols = state, self.rows[state], self.cols[state]
        self._transposed = None   # [A, B]ᵀ as CSR, built on the first vjp
        self._gather = state
        self._product = None      # vjp_data() of every row, for vjp

    @classmethod
    def from_coloring(cls, coloring: Coloring, nx: int) -> SparsePattern:
        rows = [r for r, _ in coloring.scatter]
        cols = [c for _, c in coloring.scatter]
        bounds = np.cumsum([0] + [len(r) for r in rows])
        slices = [slice(int(a), int(b)) for a, b in zip(bounds[:-1], bounds[1:], strict=True)]
        empty = np.zeros(0, int)   # no nonzero at all (a model without continuous states, outputs not fed through)
        return cls(np.concatenate(rows) if rows else empty, np.concatenate(cols) if cols else empty,
                   coloring.pattern.shape, nx, slices, rows)

    @classmethod
    def full(cls, nunk: int, nk: int, nx: int) -> SparsePattern:
        """Every entry: a dense model kept in the compressed form (for tests and the recompute path)."""
        r, c = np.nonzero(np.ones((nunk, nk), bool))
        return cls(r, c, (nunk, nk), nx)

    def compress(self, J: np.ndarray) -> np.ndarray:
        return J[self.rows, self.cols]

    def dense(self, values: np.ndarray) -> np.ndarray:
        out = np.zeros(self.shape)
        out[self.rows, self.cols] = values
        return out

    def transposed(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """``(indptr, indices, gather)``: the CSR structure of ``[A, B]ᵀ`` (nx + nu rows, nx columns).

        Its data for a values vector ``v`` is ``v[gather]`` (for a batch of Jacobians ``V[:, gather]``,
        one fancy index for all of them); built once per pattern."""
        if self._transposed is None:
            import scipy.sparse

            order = np.arange(1, len(self.x_entries) + 1, dtype=float)
            M = scipy.sparse.csr_matrix((order, (self.x_cols, self.x_rows)), shape=(self.shape[1], self.nx))
            self._gather = self.x_entries[(M.data - 1).astype(int)]
            self._transposed = M
        M = self._transposed
        return M.indptr, M.indices, self._gather

    def vjp_data(self, rows: int | None = None) -> Callable[[np.ndarray, np.ndarray], np.ndarray]:
        """``product(data, c)``: the first ``rows`` entries (default all nx + nu) of ``[A, B]ᵀ c``, with
        the CSR data ``data = values[gather]`` of :meth:`transposed` already gathered (``rows = nx``:
        ``Aᵀc`` only); ``data`` and ``c`` contiguous float vectors. A closure, for the backward passes'
        hot loops: no lookups per call beyond the kernel's own."""
        indptr, indices, _ = self.transposed()
        n = self.shape[1] if rows is None else int(rows)
        nx = self.nx
        try:  # scipy's own CSR kernel, without the operator's per-call checks (the hot loop of the sparse adjoint)
            from scipy.sparse._sparsetools import csr_matvec
        except ImportError:  # pragma: no cover - another scipy layout: the public operator
            csr_matvec = None
        if csr_matvec is None:
            import scipy.sparse

            def product(data: np.ndarray, c: np.ndarray) -> np.ndarray:
                M = scipy.sparse.csr_matrix((data[: indptr[n]], indices[: indptr[n]], indptr[: n + 1]),
                                            shape=(n, nx))
                return M @ c
            return product
        zeros = np.zeros

        def product(data: np.ndarray, c: np.ndarray) -> np.ndarray:
            out = zeros(n)
            csr_matvec(n, nx, indptr, indices, data, c, out)
            return out
        return product

    def vjp(self, values: np.ndarray, c: np.ndarray) -> np.ndarray:
        """``[A, B]ᵀ c`` (length nx + nu) for the state-derivative cotangent ``c``.

        One CSR matrix of ``[A, B]ᵀ`` is built once per pattern; each call only gathers its data
        from ``values`` (about twice as fast as a weighted ``bincount``)."""
        _, _, gather = self.transposed()
        if self._product is None:
            self._product = self.vjp_data()
        return self._product(values[gather], np.ascontiguousarray(c, float))


def directional_values(inst, buf, coloring: Coloring, pattern: SparsePattern) -> np.ndarray:
    """The nonzeros of ``[[A, B], [C, D]]`` (``pattern`` from ``coloring``): one call per colour, no dense matrix.

    Non-Real outputs have no derivatives: their entries are 0."""
    calls = DirectionalCalls.of(inst, buf, coloring)
    src = calls.values_src.get(id(pattern))
    if src is None or src[0] is not pattern:
        if len(pattern.group_rows) != len(calls.calls):
            raise ValueError("directional_values: the pattern is not the colouring's")
        src = (pattern, np.concatenate([calls.sources(g, r, pattern.cols[sl]) for g, (r, sl)
                                        in enumerate(zip(pattern.group_rows, pattern.slices, strict=True))]
                                       or [np.zeros(0, int)]))
        calls.values_src = {id(pattern): src}
    return calls.run(inst)[src[1]]
