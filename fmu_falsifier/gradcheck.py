"""Check the adjoint gradient against central finite differences of the real simulation.

>>> report = check_gradient(problem, problem.nominal(), mode="discrete", samples=40)  # doctest: +SKIP
>>> report.cosine                                                                    # doctest: +SKIP
0.99999...

The cost is evaluated with the critical time t* and point z* of the unperturbed trajectory held
fixed (the gradient's own definition), so the check measures the simulation's derivative, not
switches of the critical predicate. Input samples are checked on a subset (the largest
adjoint components plus evenly spread ones): a full finite-difference gradient would cost two
simulations per sample.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .adjoint import gradient
from .problem import Candidate, Problem
from .stl import robustness

FD_STEP = 1e-6


@dataclass(frozen=True)
class GradientCheck:
    cosine: float
    max_relative_error: float
    n_components: int
    adjoint: np.ndarray
    finite_differences: np.ndarray
    mode: str
    cost: str


def _fixed_cost(problem: Problem, cand: Candidate, rob, cost: str, k: int) -> float:
    tr = problem.simulate(cand)
    if cost == "robustness":
        # value of the critical predicate's robustness at the fixed sample, sign as in rob
        value = 0.0
        for name, g in rob.gradient.items():
            value += g * tr[name][k]
        return value
    value = 0.0
    for name, z in rob.critical_point.items():
        value += 0.5 * (tr[name][k] - z) ** 2
    return value


def check_gradient(problem: Problem, candidate: Candidate, *, mode: str = "discrete",
                   cost: str = "distance", samples: int = 40, step: float = FD_STEP,
                   seed: int = 0) -> GradientCheck:
    """Cosine similarity and worst relative error of adjoint vs central differences."""
    lin = "stages" if mode == "discrete" else "grid"
    tr = problem.simulate(candidate, linearize=lin)
    rob = robustness(problem.requirement.formula, tr)
    g = gradient(tr, rob, mode=mode, cost=cost, initial_states=problem.initial.names)
    k = int(rob.critical_index)
    if cost == "robustness" and not _linear_predicate(rob, tr, k):
        cost_fd = "distance"  # abs() predicates: compare on J, whose FD is well defined
        g = gradient(tr, rob, mode=mode, cost="distance", initial_states=problem.initial.names)
    else:
        cost_fd = cost
    return compare_with_differences(problem, candidate, g, rob, cost=cost_fd, mode=mode, samples=samples,
                                    step=step, seed=seed)


def compare_with_differences(problem: Problem, candidate: Candidate, g, rob, *, cost: str, mode: str,
                             samples: int = 40, step: float = FD_STEP, seed: int = 0) -> GradientCheck:
    """Compare the gradient ``g`` at ``candidate`` with central differences of the real simulation.

    Checks the ``samples // 2`` largest input components, the rest drawn at random, and every
    searched start value. ``step`` is relative to each box width, and each difference is divided by
    the representable step. t* and z* are held at those of ``rob`` (:func:`_fixed_cost`).
    """
    k = int(rob.critical_index)
    rng = np.random.default_rng(seed)
    flat = np.abs(g.dw).ravel()
    top = np.argsort(flat)[::-1][: samples // 2]
    rest = rng.choice(flat.size, size=min(samples - len(top), flat.size), replace=False)
    idx = np.unique(np.concatenate([top, rest]))
    width = problem.inputs.upper - problem.inputs.lower
    ad, fd = [], []
    for j in idx:
        i, kk = np.unravel_index(j, g.dw.shape)
        h = step * max(width[i], 1e-12)
        wp, wm = candidate.w.copy(), candidate.w.copy()
        wp[i, kk] += h
        wm[i, kk] -= h
        fp = _fixed_cost(problem, Candidate(candidate.x0, wp), rob, cost, k)
        fm = _fixed_cost(problem, Candidate(candidate.x0, wm), rob, cost, k)
        ad.append(g.dw[i, kk])
        fd.append((fp - fm) / (wp[i, kk] - wm[i, kk]))
    for i in range(len(problem.initial.names)):
        h = step * max(problem.initial.upper[i] - problem.initial.lower[i], 1e-12)
        xp, xm = candidate.x0.copy(), candidate.x0.copy()
        xp[i] += h
        xm[i] -= h
        fp = _fixed_cost(problem, Candidate(xp, candidate.w), rob, cost, k)
        fm = _fixed_cost(problem, Candidate(xm, candidate.w), rob, cost, k)
        ad.append(g.dx0[i])
        fd.append((fp - fm) / (xp[i] - xm[i]))
    a, f = np.array(ad), np.array(fd)
    cos = float(a @ f / (np.linalg.norm(a) * np.linalg.norm(f) + 1e-300))
    rel = float(np.max(np.abs(a - f)) / (np.max(np.abs(f)) + 1e-300))
    return GradientCheck(cos, rel, len(a), a, f, mode, cost)


def _linear_predicate(rob, tr, k) -> bool:
    """True when ρ near the critical sample is linear in the signals (no abs())."""
    return "abs(" not in rob.critical_predicate_text
