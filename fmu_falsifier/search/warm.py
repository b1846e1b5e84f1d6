"""Warm starts: signals a run simulates before its search, and the point its search starts from.

A warm start is a candidate from elsewhere: last night's counterexample after a model change, a near
miss kept from an earlier run, another tool's counterexample of the same benchmark. The run simulates
each first (they count against the budget, and one that violates is confirmed like any candidate),
and a strategy with a starting point starts from the best of them: CMA-ES's mean (with its
``warm_sigma``), simulated annealing's first state, Nelder-Mead's first vertex, a gradient descent's
start. A warm start outside the declared input class is first read into the class (:func:`project`),
so that what is searched, and any counterexample found, stays in it.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from ..parameterization import Parameterization
from ..problem import Candidate, Evaluation

SearchContext = Any   # search.base.SearchContext (which imports this module)

#: the origin of a warm start's evaluation (``found_by`` when it falsifies)
ORIGIN = "warm-start"


def _stacked(par: Parameterization, theta: np.ndarray) -> np.ndarray:
    x0, w = par.signals(theta)
    return np.concatenate([np.ravel(x0), np.ravel(w)])


def project(par: Parameterization, candidate: Candidate) -> np.ndarray:
    """The ``θ`` of ``par`` whose signals are nearest to ``candidate``'s (least squares over the start
    values and every grid sample), in the box.

    A candidate that carries a ``θ`` of ``par`` and is re-made by it keeps that ``θ``. Otherwise the
    value entries are fitted with the control-point times at their nominal: exact for a member of a
    fixed-time ``hold`` or ``linear`` family (the signals are linear in the values there), the nearest
    member for any other signal."""
    params = candidate.params
    if params is not None and np.shape(params) == (par.dimension,) and par.contains(candidate):
        return np.asarray(params, dtype=float)
    target = np.concatenate([np.ravel(np.asarray(candidate.x0, dtype=float)),
                             np.ravel(np.asarray(candidate.w, dtype=float))])
    values = np.flatnonzero(par.value_mask)
    theta0 = par.nominal()
    theta0[values] = 0.5 * (par.lower[values] + par.upper[values])   # the middle: steps stay unclipped
    base = _stacked(par, theta0)
    if target.shape != base.shape:
        raise ValueError(f"a warm start of {target.size} values cannot be read into a parameterization of "
                         f"{base.size} (start values and grid samples)")
    basis = np.empty((base.size, len(values)))
    for k, j in enumerate(values):
        step = np.zeros(par.dimension)
        step[j] = 0.25 * (par.upper[j] - par.lower[j]) or 1.0
        basis[:, k] = (_stacked(par, theta0 + step) - base) / step[j]
    fitted, *_ = np.linalg.lstsq(basis, target - base, rcond=None)
    theta = theta0.copy()
    theta[values] += fitted
    return par.clip(theta)


def evaluate_warm_starts(ctx: SearchContext) -> None:
    """Simulate the run's warm starts (each read into the declared class first when it lies outside
    it) and keep the best as ``ctx.warm_best``; a violating one is confirmed and ends the run."""
    problem = ctx.problem
    for candidate in ctx.warm_start:
        if problem.input_class is not None and not problem.in_class(candidate):
            par = problem.input_class
            candidate = par.candidate(project(par, candidate), origin=ORIGIN)
        else:
            candidate = Candidate(candidate.x0, candidate.w, params=candidate.params, origin=ORIGIN)
        ev = ctx.evaluate(candidate)
        if not ev.failed and (ctx.warm_best is None or ev.value < ctx.warm_best.value):
            ctx.warm_best = ev


def centre(ctx: SearchContext, par: Parameterization) -> np.ndarray | None:
    """The ``θ`` of ``par`` a search starts from: the best warm start's, or ``None`` without one."""
    best: Evaluation | None = ctx.warm_best
    return None if best is None else project(par, best.candidate)
