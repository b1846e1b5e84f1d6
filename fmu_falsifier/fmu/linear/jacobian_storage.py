"""Where the Jacobians taken along a trajectory are kept: ``dense``, ``sparse`` or ``recompute``.

``dense``: one ``(nx + ny, nx + nu)`` array per Jacobian (fastest for small models: the backward
pass is batched matrix products). ``sparse``: the colouring's nonzeros only
(:class:`~fmu_falsifier.fmu.linear.jacobian.SparsePattern`; a tridiagonal model of n states keeps about
3n numbers instead of n²). ``recompute``: nothing is kept during the run; the backward pass
re-simulates the trajectory segment by segment from the recorded grid states (the checkpoints)
with the Jacobians on, each segment small enough for the memory budget.

``auto`` picks the first that fits the budget (:data:`DEFAULT_MEMORY_MB` unless told): dense
for a small or dense model, else sparse, else recompute. The trace says which ran
(``trace.info["gradient_storage"]``, and ``Gradient.storage``).
"""

from __future__ import annotations

import sys
from collections.abc import Callable, Iterator, MutableMapping
from dataclasses import dataclass, field

import numpy as np

from .jacobian import SparsePattern

STORAGES = ("auto", "dense", "sparse", "recompute", "adjoint")
#: a reader of every step matrix (the margin): dense stage Jacobians where they fit the budget
#: (also on an FMU with adjoint derivatives), else as ``auto``
PREFER_DENSE = "prefer-dense"
DEFAULT_MEMORY_MB = 1000.0
#: below this many entries per Jacobian (or above this fill) dense storage is faster than sparse
SMALL_ENTRIES = 4096
DENSE_FILL = 0.25
#: working arrays of the dense backward passes, in (nx, nx) matrices per stored step (batched products)
DENSE_WORK = 6
MB = 1e6
#: stage buffers no trace uses any more, kept for the next linearized run (see :func:`stage_buffer`)
POOL_SIZE = 2
_pool: list[np.ndarray] = []


def stage_buffer(shape: tuple[int, ...]) -> np.ndarray:
    """An uninitialized float array of ``shape``, from a buffer a finished trace no longer holds if one fits.

    Writing a fresh 0.5 GB array first costs its page faults (about 1 s of system time here, five
    simulations of HeatRod1000); a search takes one gradient after the other, so the buffer of a
    trace that has been dropped is reused. The pool holds at most ``POOL_SIZE`` buffers.
    """
    size = int(np.prod(shape))
    for i in range(len(_pool)):
        # referenced only by the pool list and getrefcount's argument: no trace holds it
        if _pool[i].size >= size and sys.getrefcount(_pool[i]) <= 2:
            return _pool[i][:size].reshape(shape)
    buf = np.empty(size)
    _pool.append(buf)
    if len(_pool) > POOL_SIZE:
        _pool.pop(0)
    return buf.reshape(shape)


def stored_bytes(storage: str, jacobians: int, nunk: int, nk: int, nnz: int) -> int:
    """Bytes of ``jacobians`` Jacobians kept in ``storage`` (``recompute`` keeps none)."""
    if storage == "dense":
        return 8 * jacobians * nunk * nk
    if storage == "sparse":
        return 8 * jacobians * nnz
    return 0


def working_bytes(storage: str, steps: int, nx: int, nnz: int) -> int:
    """Bytes the backward pass adds to the stored Jacobians (dense: batched step matrices)."""
    return 8 * DENSE_WORK * steps * nx * nx if storage == "dense" else 8 * 16 * (nx + nnz)


def choose_storage(requested: str, jacobians: int, steps: int, nx: int, nunk: int, nk: int,
                   pattern: SparsePattern | None, budget_mb: float | None,
                   can_recompute: bool = True) -> str:
    """The storage to use for ``jacobians`` Jacobians over ``steps`` grid steps (see the module docstring)."""
    if requested not in STORAGES:
        raise ValueError(f"gradient storage {requested!r}: expected one of {', '.join(STORAGES)}")
    if requested != "auto":
        return requested
    budget = (DEFAULT_MEMORY_MB if budget_mb is None else float(budget_mb)) * MB
    nnz = pattern.nnz if pattern is not None else nunk * nk

    def need(s: str) -> int:
        return stored_bytes(s, jacobians, nunk, nk, nnz) + working_bytes(s, steps, nx, nnz)

    small = nunk * nk <= SMALL_ENTRIES or nnz >= DENSE_FILL * nunk * nk
    if need("dense") <= budget and (pattern is None or small):
        return "dense"
    if pattern is not None and need("sparse") <= budget:
        return "sparse"
    if need("dense") <= budget:
        return "dense"
    return "recompute" if can_recompute else "sparse"   # sparse of a dense model: every entry, matrix-free


def segment_steps(budget_mb: float | None, substeps: int, nunk: int, nk: int, nnz: int, inner: str) -> int:
    """Grid steps per recomputed segment: as many as keep one segment's Jacobians within the budget."""
    budget = (DEFAULT_MEMORY_MB if budget_mb is None else float(budget_mb)) * MB
    per_step = stored_bytes(inner, 4 * substeps, nunk, nk, nnz)
    return max(1, int(0.5 * budget // max(per_step, 1)))


@dataclass
class Stages:
    """What the exact adjoint of RK4 needs: per grid step, per substep, the 4 stage Jacobians.

    ``jac`` is ``(n-1, m, 4, nx+ny, nx+nu)`` (dense), ``(n-1, m, 4, nnz)`` values of ``pattern``
    (sparse) or ``None`` (recompute: ``recompute(a, b)`` returns the :class:`Stages` of grid steps
    ``a..b-1``, re-simulated from the grid state at ``a``; ``segment`` steps at a time).
    """

    substeps: int
    h: np.ndarray                 # (n-1,) substep length of each grid interval
    jac: np.ndarray | None
    state_jumps: list[int]        # grid intervals where an event changed the continuous states
    # (grid interval, event time) of state events that cut a substep; ``jac`` holds the uncut trial
    # step there, so such intervals are differentiated from ``event_pieces`` instead: every RK4
    # step actually taken (event_probes.StepPiece) and every event (event_probes.EventJump) in order
    state_events: list[tuple[int, float]] = field(default_factory=list)
    event_pieces: dict[int, list] = field(default_factory=dict)
    grid_jumps: dict[int, list] = field(default_factory=dict)  # events at grid point k (before it)
    storage: str = "dense"
    pattern: SparsePattern | None = None
    recompute: Callable[[int, int], Stages] | None = None
    segment: int = 0
    #: ``adjoint`` storage: ``jac`` holds each stage's point ``(t, x, u)`` (and, on an FMU with FMU state,
    #: the index of the snapshot whose discrete state it saw; so do ``event_pieces``' steps); this gives ``[A, B]ᵀ c``
    #: there (:class:`~fmu_falsifier.fmu.linear.adjoint_storage.AdjointStages`, fmi3GetAdjointDerivative)
    adjoint: object | None = None

    def grid_jacobian(self, k: int) -> np.ndarray:
        """The dense Jacobian at grid point ``k`` (the first stage of its interval's first substep)."""
        if self.storage == "recompute":
            if self.recompute is None:
                raise ValueError(recompute_unavailable())
            return self.recompute((k // self.segment) * self.segment if self.segment else k, k + 1
                                  ).grid_jacobian(-1)
        J = self.jac[k, 0, 0]
        if self.storage == "adjoint":
            if self.adjoint is None:
                raise ValueError("the trace keeps stage points for the FMU's adjoint derivatives, but no live "
                                 "instance to ask (a trace from another process)")
            return self.adjoint.dense(J)
        return J if self.storage == "dense" else self.pattern.dense(J)

    def __getstate__(self) -> dict:
        state = dict(self.__dict__)
        state["recompute"] = None   # a live FMU instance does not cross processes
        state["adjoint"] = None
        return state


def recompute_unavailable() -> str:
    return ("the trace keeps no Jacobians (gradient storage 'recompute') and cannot re-simulate them "
            "here (a run with events, or a trace from another process); raise the gradient memory "
            "budget or use storage 'sparse'")


class GridJacobians(MutableMapping):
    """Jacobians at grid points, kept as the values of ``pattern``; reading one gives it dense."""

    def __init__(self, pattern: SparsePattern) -> None:
        self.pattern = pattern
        self.values: dict[int, np.ndarray] = {}

    def __getitem__(self, k: int) -> np.ndarray:
        return self.pattern.dense(self.values[k])

    def __setitem__(self, k: int, v: np.ndarray) -> None:
        v = np.asarray(v)
        self.values[k] = self.pattern.compress(v) if v.ndim == 2 else v

    def __delitem__(self, k: int) -> None:
        del self.values[k]

    def __iter__(self) -> Iterator[int]:
        return iter(self.values)

    def __len__(self) -> int:
        return len(self.values)

    def keep_below(self, kept: int) -> GridJacobians:
        out = GridJacobians(self.pattern)
        out.values = {k: v for k, v in self.values.items() if k < kept}
        return out


def keep_below(jac: MutableMapping, kept: int) -> MutableMapping:
    """The grid Jacobians of the points before ``kept`` (without densifying compressed ones)."""
    if isinstance(jac, GridJacobians):
        return jac.keep_below(kept)
    return {k: v for k, v in jac.items() if k < kept}


def new_stages(req, m: int, n: int, nunk: int, nk: int) -> Stages:
    """Empty stage storage for ``n - 1`` grid steps of ``m`` substeps in ``req.storage`` (``req``: the
    run's ``loops.integrate.RunRequest``: its times, storage, pattern and snapshots)."""
    h = np.diff(req.times) / m
    if req.storage == "sparse":
        return Stages(m, h, stage_buffer((n - 1, m, 4, req.pattern.nnz)), [], storage="sparse", pattern=req.pattern)
    if req.storage == "recompute":
        return Stages(m, h, None, [], storage="recompute", pattern=req.pattern)
    if req.storage == "adjoint":   # the stage points (t, x, u), and with snapshots their index: 1 + nk (+ 1) numbers
        return Stages(m, h, stage_buffer((n - 1, m, 4, 1 + nk + int(req.snapshots))), [], storage="adjoint")
    return Stages(m, h, stage_buffer((n - 1, m, 4, nunk, nk)), [])
