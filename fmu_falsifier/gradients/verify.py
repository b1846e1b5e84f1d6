"""``fmu-falsify gradcheck``'s engine: the search's gradient against central differences.

>>> r = verify_gradient(problem, mode="discrete", directions=8)       # doctest: +SKIP
>>> r.verdict
'gradient OK: cosine 0.9999993 over 8 directions (threshold 0.999)'

The gradient is the one the search would use in ``mode``: the adjoint over the input samples
and the searched start values (``discrete``, ``continuous``, ``sampled``), or the perturbation
gradient over a parameterization's parameters (``perturbation``, a co-simulation FMU). It is
compared with central differences of the real (plain) simulation, the cost taken with t* and
z* held fixed (:func:`~fmu_falsifier.gradients.check.fixed_cost`): along every coordinate when
there are at most ``directions`` of them, else along ``directions`` random ±1 directions
scaled by the box widths (the directional derivatives ``g · d`` against the differences).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

from ..fmu.sampled import simulate_sampled
from ..signals import Candidate
from ..stl import robustness
from .adjoint import MODES, gradient
from .check import fixed_cost
from .perturbation import PERTURBATION, perturbation_gradient
from .sampled import sampled_gradient

#: the cosine a mode must reach (the continuous costate is interpolated, so it gets less)
THRESHOLDS = {"discrete": 0.999, "sampled": 0.999, PERTURBATION: 0.999, "continuous": 0.95}
#: the relative difference step per mode: a sampled-data loop is sensitive (Maglev over ~2 s is
#: linear only for steps below ~1e-8 of the box, see :func:`~fmu_falsifier.gradients.check.check_sampled_gradient`)
STEPS = {"sampled": 1e-8}
DEFAULT_STEP = 1e-6
ALL_MODES = (*MODES, PERTURBATION)


@dataclass(frozen=True)
class GradcheckResult:
    """One gradient check: agreement, cost in simulations, and the plain verdict."""

    mode: str
    cost: str
    cosine: float
    max_relative_error: float
    directions: int
    coordinates: bool
    variables: int
    gradient_simulations: float
    difference_simulations: int
    threshold: float
    gradient: np.ndarray = field(repr=False)
    differences: np.ndarray = field(repr=False)

    @property
    def ok(self) -> bool:
        return bool(np.isfinite(self.cosine) and self.cosine >= self.threshold)

    @property
    def verdict(self) -> str:
        over = f"{self.directions} {'coordinates' if self.coordinates else 'directions'}"
        if self.ok:
            return f"gradient OK: cosine {self.cosine:.7f} over {over} (threshold {self.threshold:g})"
        return (f"gradient NOT trustworthy: cosine {self.cosine:.7f} over {over} is below {self.threshold:g} "
                f"(largest relative error {self.max_relative_error:.3g})")

    def as_dict(self) -> dict[str, Any]:
        return {"mode": self.mode, "cost": self.cost, "cosine": self.cosine,
                "max_relative_error": self.max_relative_error, "directions": self.directions,
                "coordinates": self.coordinates, "variables": self.variables,
                "gradient_simulations": self.gradient_simulations,
                "difference_simulations": self.difference_simulations, "threshold": self.threshold,
                "ok": self.ok, "verdict": self.verdict}


def verify_gradient(problem: Any, candidate: Candidate | None = None, *, mode: str, parameterization=None,
                    directions: int = 8, cost: str = "robustness", step: float | None = None, seed: int = 0,
                    threshold: float | None = None) -> GradcheckResult:
    """Check ``mode``'s gradient at ``candidate`` (default: the nominal one; in ``perturbation``
    mode the family's nominal member) against central differences (see the module)."""
    step = STEPS.get(mode, DEFAULT_STEP) if step is None else float(step)
    if mode not in ALL_MODES:
        raise ValueError(f"gradient mode {mode!r}: expected one of {', '.join(ALL_MODES)}")
    if directions < 1:
        raise ValueError(f"directions: expected at least 1, got {directions}")
    if mode == PERTURBATION:
        if parameterization is None:
            raise ValueError("the perturbation gradient needs an input parameterization")
        par = parameterization
        theta = candidate.params if candidate is not None and candidate.params is not None else par.nominal()
        cand = par.candidate(theta)
        rob = robustness(problem.requirement.formula, problem.simulate(cand))
        cost = effective_cost(rob, cost)
        pg = perturbation_gradient(problem, par, theta, rob, cost=cost)
        g, z0, width, sims = pg.dtheta, theta, par.upper - par.lower, pg.simulations
        members = par.candidate
    else:
        cand = candidate if candidate is not None else problem.nominal()
        g, rob, cost = adjoint_vector(problem, cand, mode, cost)
        nx = len(problem.initial.names)
        z0 = np.concatenate([cand.x0, cand.w.ravel()])
        width = np.concatenate([problem.initial.upper - problem.initial.lower,
                                np.repeat(problem.inputs.upper - problem.inputs.lower, cand.w.shape[1])])
        sims = 1.0
        shape = cand.w.shape

        def members(z):
            return Candidate(z[:nx], z[nx:].reshape(shape))
    k = int(rob.critical_index)
    width = np.maximum(np.asarray(width, dtype=float), 1e-12)
    dirs, coords = direction_set(len(z0), width, directions, seed)
    ad, fd = [], []
    for d in dirs:
        fp = fixed_cost(problem, members(z0 + step * d), rob, cost, k)
        fm = fixed_cost(problem, members(z0 - step * d), rob, cost, k)
        ad.append(float(g @ d))
        fd.append((fp - fm) / (2 * step))
    a, f = np.array(ad), np.array(fd)
    cos = float(a @ f / (np.linalg.norm(a) * np.linalg.norm(f) + 1e-300))
    rel = float(np.max(np.abs(a - f)) / (np.max(np.abs(f)) + 1e-300))
    return GradcheckResult(mode, cost, cos, rel, len(dirs), coords, len(z0), float(sims), 2 * len(dirs),
                           THRESHOLDS.get(mode, 0.999) if threshold is None else threshold, a, f)


def effective_cost(rob, cost: str) -> str:
    """``cost``, but ``"distance"`` where the critical predicate has ``abs()`` (ρ is not smooth there)."""
    text = rob.critical_predicate_text or ""
    return "distance" if cost == "robustness" and "abs(" in text else cost


def adjoint_vector(problem: Any, cand: Candidate, mode: str, cost: str):
    """The adjoint gradient over ``(x0, w)`` flattened, the robustness, and the cost checked."""
    inits = problem.initial.names
    if mode == "sampled":
        tr = simulate_sampled(problem.system, dict(zip(problem.inputs.names, cand.w, strict=True)), problem.times,
                              start=problem.start_values(cand), substeps=problem.options.substeps,
                              initial_states=inits)
        rob = robustness(problem.requirement.formula, tr)
        cost = effective_cost(rob, cost)
        gr = sampled_gradient(tr, rob, cost=cost, initial_states=inits)
    else:
        tr = problem.simulate(cand, linearize="stages" if mode == "discrete" else "grid")
        rob = robustness(problem.requirement.formula, tr)
        cost = effective_cost(rob, cost)
        gr = gradient(tr, rob, mode=mode, cost=cost, initial_states=inits)
    dw = np.zeros_like(cand.w)
    dw[:, : gr.dw.shape[1]] = gr.dw
    return np.concatenate([np.asarray(gr.dx0, dtype=float).reshape(-1), dw.ravel()]), rob, cost


def direction_set(n: int, width: np.ndarray, k: int, seed: int) -> tuple[list[np.ndarray], bool]:
    """Every coordinate (scaled by its width) when ``n <= k``, else ``k`` random ±width directions."""
    if n <= k:
        return [np.eye(n)[i] * width[i] for i in range(n)], True
    rng = np.random.default_rng(seed)
    return [rng.choice([-1.0, 1.0], size=n) * width for _ in range(k)], False
