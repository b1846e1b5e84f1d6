"""Global samplers over the parameterized input space: UR, SA (S-TaLiRo style), CMA-ES; Nelder–Mead.

Every sampler works on the box of parameter vectors ``θ`` of a
:mod:`~fmu_falsifier.parameterization` (bound to the problem when a run starts) and asks the
context to evaluate the candidate of each ``θ``. They implement the :class:`Sampler` ask/tell
protocol so that :class:`~fmu_falsifier.search.hybrid.Hybrid` can interleave them with the local
search; :func:`sampler_search` makes a stand-alone strategy of one. Nelder–Mead drives
``scipy.optimize.minimize`` and so is a plain :class:`Strategy` (no ask/tell).

All randomness comes from ``ctx.rng``: the same seed gives the same run. Failed simulations
(value NaN) are never accepted as a current point and never become the best.

>>> strategy = sampler_search(SimulatedAnnealing())          # what make_strategy("sa") returns
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from ..parameterization import Parameterization, Scheme, as_scheme, bind
from ..problem import Candidate, Evaluation
from .base import Sampler, SamplerSearch, SamplerState, SearchContext, Strategy
from .warm import centre

ParameterizationLike = Any  # Scheme | ControlPoints | Parameterization | Mapping | None


def _bound(par: ParameterizationLike, ctx: SearchContext) -> Parameterization:
    return bind(as_scheme(par), ctx.problem)


def _finite(ev: Evaluation) -> bool:
    return not ev.failed and math.isfinite(ev.value)


# -- the nominal and the constant corners first --------------------------------------------------------

def _corners_first(cfg: Sampler, par: Parameterization, rng: np.random.Generator,
                   state: SamplerState) -> SamplerState:
    """``state``, preceded by the nominal input when ``cfg.nominal_first`` is set and by the constant
    corners of the box when ``cfg.constant_corners`` is."""
    prelude = [(par.nominal(), "nominal")] if getattr(cfg, "nominal_first", False) else []
    if getattr(cfg, "constant_corners", False):
        prelude += [(theta, "constant-corner") for theta in par.constant_corners(rng)]
    return _PreludeState(prelude, par, state) if prelude else state


class _PreludeState(SamplerState):
    """Ask the prelude's points first (the nominal, the constant corners), then the sampler.

    Every sampler takes ``nominal_first = true``: the spec's nominal input (each input at its
    ``nominal``, start values at theirs) once, before anything else: the operating point the user
    declared, which a corner-first search would otherwise reach only by chance. And
    ``constant_corners = true`` (:meth:`Parameterization.constant_corners`): inputs held at the bounds
    of their ranges for the whole horizon, each combination once (at most 64). Their evaluations
    are the run's like any other (its best, its stall count in a hybrid); the sampler itself is not
    told about them, since CMA-ES can be told only the points it asked."""

    def __init__(self, prelude: list[tuple[np.ndarray, str]], par: Parameterization, state: SamplerState) -> None:
        self.prelude, self.par, self.state = list(prelude), par, state
        self.in_prelude = False

    def ask(self) -> Candidate:
        self.in_prelude = bool(self.prelude)
        if self.in_prelude:
            theta, origin = self.prelude.pop(0)
            return self.par.candidate(theta, origin=origin)
        return self.state.ask()

    def tell(self, candidate: Candidate, evaluation: Evaluation) -> None:
        if not self.in_prelude:
            self.state.tell(candidate, evaluation)


# -- uniform random -----------------------------------------------------------------------------------

@dataclass(frozen=True)
class UniformRandom(Sampler):
    """Independent uniform samples of ``θ`` in its box (S-TaLiRo's UR).

    ``corners`` = q puts each value entry (start values, control-point values; not times) near a
    random bound of its range with probability q, within ``spread`` (a fraction of the range) of
    it; ``alternate`` makes consecutive control points of an input take the two ends in turn
    (:meth:`Parameterization.sample`). Extreme, fast-switching inputs excite a closed loop most,
    which is why Breach samples corners first.
    """

    parameterization: ParameterizationLike = None
    corners: float = 0.0
    spread: float = 0.0
    alternate: bool = False
    constant_corners: bool = False
    nominal_first: bool = False
    name = "ur"

    def __post_init__(self) -> None:
        if not 0.0 <= self.corners <= 1.0:
            raise ValueError(f"corners must be a probability in [0, 1], got {self.corners!r}")
        if not 0.0 <= self.spread <= 1.0:
            raise ValueError(f"spread must be a fraction of the range in [0, 1], got {self.spread!r}")
        if (self.spread or self.alternate) and not self.corners:
            raise ValueError("spread and alternate shape the corner samples: they need corners > 0")

    def start(self, ctx: SearchContext) -> SamplerState:
        par = _bound(self.parameterization, ctx)
        return _corners_first(self, par, ctx.rng, _URState(par, ctx.rng, self))


class _URState(SamplerState):
    def __init__(self, par: Parameterization, rng: np.random.Generator, how: UniformRandom) -> None:
        self.par, self.rng, self.how = par, rng, how

    def ask(self) -> Candidate:
        h = self.how
        return self.par.candidate(self.par.sample(self.rng, h.corners, h.spread, h.alternate), origin="ur")

    def tell(self, candidate: Candidate, evaluation: Evaluation) -> None:
        """Uniform sampling learns nothing from a result: the next draw does not depend on it."""


# -- simulated annealing ------------------------------------------------------------------------------

@dataclass(frozen=True)
class SimulatedAnnealing(Sampler):
    """Simulated annealing with Monte-Carlo (hit-and-run) proposals, as S-TaLiRo's ``SA_Taliro``.

    Proposals stay inside the box: from the current point (in unit coordinates) a random
    direction is drawn and a step along it from a normal distribution of standard deviation
    ``displacement``, truncated to the segment inside the box. A proposal is accepted when its
    robustness is lower, else with probability ``exp(beta * (new - current))`` (``beta < 0``).
    Every ``adapt_every`` proposals the acceptance ratio of that window is compared with
    ``[ac_ratio_min, ac_ratio_max]``: above it the search widens (displacement × (1 +
    disp_adapt/100)) and cools (beta × (1 + beta_adapt/100)); below it, the reverse. The
    displacement stays in ``[min_disp, max_disp]``. ``restart_every`` proposals (if set) restart
    from a fresh uniform point. Defaults are S-TaLiRo's.
    """

    parameterization: ParameterizationLike = None
    disp_start: float = 0.75
    disp_adapt: float = 10.0
    min_disp: float = 0.01
    max_disp: float = 0.99
    beta_start: float = -15.0
    beta_adapt: float = 50.0
    ac_ratio_min: float = 0.45
    ac_ratio_max: float = 0.55
    adapt_every: int = 50
    restart_every: int | None = None
    constant_corners: bool = False
    nominal_first: bool = False
    name = "sa"

    def __post_init__(self) -> None:
        if not 0 < self.min_disp <= self.disp_start <= self.max_disp:
            raise ValueError("SimulatedAnnealing needs 0 < min_disp <= disp_start <= max_disp")
        if self.beta_start >= 0:
            raise ValueError("SimulatedAnnealing.beta_start must be negative (exp(beta * worsening))")
        if not 0 <= self.ac_ratio_min <= self.ac_ratio_max <= 1 or self.adapt_every < 1:
            raise ValueError("SimulatedAnnealing needs 0 <= ac_ratio_min <= ac_ratio_max <= 1 "
                             "and adapt_every >= 1")

    def start(self, ctx: SearchContext) -> SamplerState:
        par = _bound(self.parameterization, ctx)
        state = _SAState(self, par, ctx.rng)
        start = centre(ctx, par)
        if start is not None and ctx.warm_best is not None:   # the chain starts at the best warm start
            state.current, state.current_value = par.to_unit(start), ctx.warm_best.value
        return _corners_first(self, par, ctx.rng, state)


class _SAState(SamplerState):
    def __init__(self, cfg: SimulatedAnnealing, par: Parameterization, rng: np.random.Generator) -> None:
        self.cfg, self.par, self.rng = cfg, par, rng
        self.current: np.ndarray | None = None   # unit coordinates
        self.current_value = math.nan
        self.displacement = cfg.disp_start
        self.beta = cfg.beta_start
        self.proposals = 0
        self.accepted_in_window = 0
        self.since_restart = 0

    def ask(self) -> Candidate:
        if self.current is None:
            u = self.rng.uniform(size=self.par.dimension)
            origin = "sa:start"
        else:
            u = hit_and_run(self.current, self.displacement, self.rng)
            origin = "sa"
        return self.par.candidate(self.par.from_unit(u), origin=origin)

    def tell(self, candidate: Candidate, evaluation: Evaluation) -> None:
        assert candidate.params is not None
        u = self.par.to_unit(candidate.params)
        if self.current is None:
            if _finite(evaluation):
                self.current, self.current_value = u, evaluation.value
            return
        self.proposals += 1
        self.since_restart += 1
        if _finite(evaluation) and self._accept(evaluation.value):
            self.current, self.current_value = u, evaluation.value
            self.accepted_in_window += 1
        if self.proposals % self.cfg.adapt_every == 0:
            self._adapt(self.accepted_in_window / self.cfg.adapt_every)
            self.accepted_in_window = 0
        if self.cfg.restart_every and self.since_restart >= self.cfg.restart_every:
            self.current, self.current_value, self.since_restart = None, math.nan, 0

    def _accept(self, value: float) -> bool:
        if value < self.current_value:
            return True
        return bool(self.rng.uniform() < math.exp(self.beta * (value - self.current_value)))

    def _adapt(self, ratio: float) -> None:
        c = self.cfg
        d, b = 1.0 + c.disp_adapt / 100.0, 1.0 + c.beta_adapt / 100.0
        if ratio > c.ac_ratio_max:
            self.displacement *= d
            self.beta *= b
        elif ratio < c.ac_ratio_min:
            self.displacement /= d
            self.beta /= b
        self.displacement = min(max(self.displacement, c.min_disp), c.max_disp)


def hit_and_run(u: np.ndarray, displacement: float, rng: np.random.Generator) -> np.ndarray:
    """A point of the unit box on a random line through ``u``, at a truncated-normal distance."""
    if u.size == 0:
        return u.copy()
    d = rng.standard_normal(u.size)
    norm = float(np.linalg.norm(d))
    d = d / norm if norm > 0 else np.eye(u.size)[0]
    with np.errstate(divide="ignore", invalid="ignore"):
        to_lo, to_hi = (0.0 - u) / d, (1.0 - u) / d
    lam_lo = float(np.max(np.where(d > 0, to_lo, np.where(d < 0, to_hi, -np.inf))))
    lam_hi = float(np.min(np.where(d > 0, to_hi, np.where(d < 0, to_lo, np.inf))))
    lam_lo, lam_hi = min(lam_lo, 0.0), max(lam_hi, 0.0)
    lam = truncated_normal(displacement, lam_lo, lam_hi, rng)
    return np.clip(u + lam * d, 0.0, 1.0)


def truncated_normal(sigma: float, lo: float, hi: float, rng: np.random.Generator) -> float:
    """A draw of ``N(0, sigma²)`` conditioned on ``[lo, hi]`` (``lo <= 0 <= hi``), by inversion."""
    if hi - lo <= 0:
        return 0.0
    from scipy.special import ndtr, ndtri

    a, b = ndtr(lo / sigma), ndtr(hi / sigma)
    if b - a < 1e-12:
        return float(rng.uniform(lo, hi))
    return float(np.clip(sigma * ndtri(rng.uniform(a, b)), lo, hi))


# -- CMA-ES -------------------------------------------------------------------------------------------

@dataclass(frozen=True)
class CmaEs(Sampler):
    """CMA-ES (the ``cma`` package) on the unit box of ``θ``, with restarts.

    ``sigma`` is relative to the box (the box is the unit cube for CMA-ES); the bounds are kept by
    ``cma``'s ``BoundTransform``. With a warm start the first mean is the best warm start and the
    first step size ``warm_sigma`` (a warm start says: search near here). When CMA-ES stops (its own
    termination criteria), it restarts from a uniform random point, with the population multiplied
    by ``restart_popsize_factor`` (IPOP; 1 keeps it). ``local_restarts``: every other restart is
    instead a local one, from the best point found so far with step ``local_sigma`` and the default
    population (a run that converged near a violation searches around it again, as a warm start
    would). ``restart_patience``: a run whose best has not improved in that many evaluations stops
    too. Failed simulations are told as worse than every finite value of their generation. Normal
    samples come from ``ctx.rng`` (``cma``'s ``randn`` option), so runs are reproducible without
    touching NumPy's global random state.
    """

    parameterization: ParameterizationLike = None
    sigma: float = 0.3
    warm_sigma: float = 0.05
    popsize: int | None = None
    restart_popsize_factor: float = 2.0
    local_restarts: bool = False
    local_sigma: float = 0.05
    restart_patience: int | None = None
    options: dict[str, Any] = field(default_factory=dict)
    constant_corners: bool = False
    nominal_first: bool = False
    name = "cmaes"

    def __post_init__(self) -> None:
        if self.restart_patience is not None and self.restart_patience < 1:
            raise ValueError(f"CmaEs.restart_patience must be a positive number of evaluations, "
                             f"got {self.restart_patience}")
        for name in ("sigma", "warm_sigma", "local_sigma"):
            if not 0 < getattr(self, name) <= 1:
                raise ValueError(f"CmaEs.{name} is relative to the box and must be in (0, 1], "
                                 f"got {getattr(self, name)}")
        import cma  # noqa: F401  (imported now, so that the import does not eat into a run's time budget)

    def start(self, ctx: SearchContext) -> SamplerState:
        par = _bound(self.parameterization, ctx)
        return _corners_first(self, par, ctx.rng, _CmaState(self, par, ctx.rng, centre(ctx, par)))


class _CmaState(SamplerState):
    def __init__(self, cfg: CmaEs, par: Parameterization, rng: np.random.Generator,
                 start: np.ndarray | None = None) -> None:
        self.cfg, self.par, self.rng = cfg, par, rng
        self.start = start   # the best warm start's θ: the first mean
        self.popsize = cfg.popsize
        self.restarts = 0
        self.local = start is not None          # the current run searches around a point
        self.best_u: np.ndarray | None = None   # the best point told so far (unit box), and its value
        self.best_value = math.inf
        self.run_best, self.since_improved = math.inf, 0
        self.es: Any = None
        self.pending: list[np.ndarray] = []
        self.asked: list[np.ndarray] = []
        self.values: list[float] = []
        self._new_es()

    def _new_es(self) -> None:
        import cma

        opts: dict[str, Any] = {"bounds": [0.0, 1.0], "verbose": -9, "verb_log": 0, "verb_disp": 0,
                                "randn": lambda *shape: self.rng.standard_normal(shape), "seed": np.nan}
        if self.popsize is not None:
            opts["popsize"] = int(self.popsize)
        opts.update(self.cfg.options)
        x0 = self.rng.uniform(size=self.par.dimension) if self.restarts else np.full(self.par.dimension, 0.5)
        sigma = self.cfg.sigma
        if self.start is not None and not self.restarts:
            x0, sigma = self.par.to_unit(self.start), self.cfg.warm_sigma
        elif self.local and self.best_u is not None:
            x0, sigma = self.best_u[:self.par.dimension], self.cfg.local_sigma
            opts.pop("popsize", None)
            if self.cfg.popsize is not None:
                opts["popsize"] = int(self.cfg.popsize)
        self.run_best, self.since_improved = math.inf, 0
        if self.par.dimension == 1:  # cma needs at least 2 dimensions; pad with a dummy coordinate
            x0 = np.append(x0, 0.5)
        self.es = cma.CMAEvolutionStrategy(x0, sigma, opts)
        if not self.local:
            self.popsize = self.es.popsize

    def ask(self) -> Candidate:
        if not self.pending:
            self.asked = [np.asarray(x, dtype=float) for x in self.es.ask()]
            self.pending = list(self.asked)
            self.values = []
        u = self.pending.pop(0)
        return self.par.candidate(self.par.from_unit(u[:self.par.dimension]), origin="cmaes")

    def tell(self, candidate: Candidate, evaluation: Evaluation) -> None:
        self.values.append(evaluation.value if _finite(evaluation) else math.nan)
        if len(self.values) < len(self.asked):
            return
        vals = np.array(self.values)
        finite = vals[np.isfinite(vals)]
        worst = (finite.max() + 1.0 + abs(finite.max())) if finite.size else 1.0
        vals = np.where(np.isfinite(vals), vals, worst)
        self.es.tell(self.asked, vals.tolist())
        k = int(np.argmin(vals))
        if vals[k] < self.best_value:
            self.best_value, self.best_u = float(vals[k]), self.asked[k]
        self.since_improved = 0 if vals[k] < self.run_best else self.since_improved + len(vals)
        self.run_best = min(self.run_best, float(vals[k]))
        self.asked, self.values = [], []
        patience = self.cfg.restart_patience
        if self.es.stop() or (patience is not None and self.since_improved >= patience):
            self.restarts += 1
            self.local = self.cfg.local_restarts and not self.local and self.best_u is not None
            if not self.local and self.popsize is not None:
                self.popsize = int(round(self.popsize * self.cfg.restart_popsize_factor))
            self._new_es()


# -- Nelder–Mead --------------------------------------------------------------------------------------

@dataclass(frozen=True)
class NelderMead(Strategy):
    """Nelder–Mead (``scipy.optimize.minimize``) on the unit box of ``θ``, restarted until done.

    The first start is the nominal ``θ``; each restart (after scipy reports convergence, or after
    ``dimension + 1`` failed simulations in a row) starts from a uniform random point. The initial
    simplex has edges of ``step`` (unit coordinates; vertices that would leave the box go the
    other way). Failed simulations count as ``+inf``. Nelder–Mead needs ``dimension + 1``
    simulations before its first move, so it suits small parameterizations.
    """

    parameterization: ParameterizationLike = None
    step: float = 0.5
    xatol: float = 1e-4
    fatol: float = 1e-6
    name = "nm"

    def __post_init__(self) -> None:
        if not 0 < self.step <= 1:
            raise ValueError(f"NelderMead.step is relative to the box and must be in (0, 1], got {self.step}")
        import scipy.optimize  # noqa: F401  (imported before the run's clock starts)

    def run(self, ctx: SearchContext) -> None:
        from scipy.optimize import minimize

        par = _bound(self.parameterization, ctx)
        dim = par.dimension
        failures = [0]

        def f(u: np.ndarray) -> float:
            ev = ctx.evaluate(par.candidate(par.from_unit(u), origin="nm"))
            if _finite(ev):
                failures[0] = 0
                return ev.value
            failures[0] += 1
            if failures[0] > dim:
                raise _Restart()
            return math.inf

        start = centre(ctx, par)
        u0 = par.to_unit(par.nominal() if start is None else start)
        while True:
            failures[0] = 0
            simplex = np.vstack([u0] + [u0 + self.step * np.eye(dim)[i] for i in range(dim)])
            simplex[1:] = np.where(simplex[1:] > 1.0, simplex[1:] - 2 * self.step, simplex[1:])
            simplex = np.clip(simplex, 0.0, 1.0)
            try:
                minimize(f, u0, method="Nelder-Mead", bounds=[(0.0, 1.0)] * dim,
                         options={"initial_simplex": simplex, "xatol": self.xatol, "fatol": self.fatol,
                                  "maxfev": 10 ** 9, "maxiter": 10 ** 9, "adaptive": dim > 5})
            except _Restart:
                pass
            ctx.check()
            u0 = ctx.rng.uniform(size=dim)


class _Restart(Exception):
    """Nelder–Mead saw only failed simulations for a while: start elsewhere."""


def sampler_search(sampler: Sampler) -> Strategy:
    """A stand-alone strategy of one sampler (runs until falsified or out of budget)."""
    return SamplerSearch(sampler)


__all__ = ["UniformRandom", "SimulatedAnnealing", "CmaEs", "NelderMead", "sampler_search", "hit_and_run",
           "truncated_normal", "Scheme"]
