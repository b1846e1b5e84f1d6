"""Algorithm 1 of the paper: gray-box gradient descent on the whole input signal and x0.

>>> gd = GradientDescent(mode="discrete", cost="robustness")
>>> result = falsify(problem, search=gd, budget=Budget(max_simulations=100))   # doctest: +SKIP

Each iteration simulates the current candidate with the Jacobians taken in the loop, computes
the adjoint gradient (:mod:`fmu_falsifier.gradients`) of the cost at the critical time t*, and
steps the initial state and every input sample against it, projected into their boxes (InBox).
The step ``h`` (a fraction of each box's width) grows by ``c`` after an improvement of the
robustness and shrinks by ``c`` otherwise, as in the paper; the stop conditions are the
paper's (iterations, change in robustness, change in inputs) plus the driver's (falsified,
budget). Where the critical point's gradient is blind (zero, or pinned at a box bound), the descent
steps on the smooth robustness's gradient instead, which sees every sample (:mod:`.smooth`).
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np

from ..errors import BudgetExhausted
from ..gradient_modes import auto_mode
from ..gradients import COSTS, MODES, Gradient, gradient, searched_inputs
from ..gradients.impulse import IMPULSE
from ..gradients.parameters import parameter_entries, searched_parameters
from ..gradients.perturbation import PERTURBATION, ParameterGradient, perturbation_cost, perturbation_gradient
from ..gradients.self_check import DIRECTIONS, SelfCheck, check_vector, signal_members, signal_vector
from ..margin import linearized_worst_case
from ..parameterization import Parameterization, as_scheme, bind, parameter_differences
from ..problem import Candidate, Evaluation
from ..stl import DEFAULT_TEMPERATURE, smooth_robustness
from .base import SearchContext, Strategy
from .impulse import response_gradient
from .smooth import SMOOTH_MODES, improves, smooth_point, tally
from .warm import project

__all__ = ["GradientDescent", "auto_mode"]

#: ``propose(candidate, gradient, h)``: the next candidate and how far it moved (box units), or None.
Propose = Callable[[Candidate, Any, float], "tuple[Candidate, float] | None"]


@dataclass(frozen=True)
class GradientDescent(Strategy):
    """The local search (paper §4.2, Algorithm 1).

    ``mode``: ``"discrete"`` (exact gradient of the RK4 simulation), ``"continuous"`` (the
    paper's interpolated costate, with Jacobians every ``stride`` grid points), ``"sampled"``
    (``"discrete"`` plus the FMU's discrete controller states, :mod:`fmu_falsifier.gradients.sampled`) or
    ``"auto"`` (the default): ``"sampled"`` when the FMU has discrete states — a sampled-data
    controller, whose input reaches the plant only through its updates, so that the frozen
    ``"discrete"`` gradient misses it — and ``"discrete"`` otherwise.
    ``"impulse"`` (the auto mode of a co-simulation FMU, offered to model exchange too): the
    gradient from identified impulse responses over every grid sample or a family's parameters,
    chosen and self-checked at the descent's start (:mod:`fmu_falsifier.search.impulse`); the
    descent stops there when no estimate passes. ``"perturbation"`` needs ``parameterization``.
    ``cost``: ``"robustness"`` (signed ρ) or ``"distance"`` (the
    paper's ½‖y(t*) − z*‖²). ``h0``: first step as a fraction of the box width (``normalize``),
    or the paper's absolute step on the raw costate direction (``normalize=False``); ``c > 1``: the
    step's growth/shrink factor; stop after ``max_iterations`` simulations, when the robustness
    changes less than ``min_change`` over ``patience`` accepted steps, or when the step is
    below ``min_step`` (relative to the box).

    ``vertex_jumps > 0`` first jumps, up to that many times while it improves, to the input box's
    worst vertex under the linearization along the current best trajectory
    (:func:`fmu_falsifier.margin.linearized_worst_case`: a bang-bang signal that follows the sign
    of the adjoint), then descends from the best point reached.

    ``parameterization`` (a scheme or bound parameterization, as the samplers take) keeps the
    search inside that input family: the gradient is taken with respect to the family's
    parameters θ by the chain rule (∂w/∂θ by central differences of the parameterization, no
    simulation), and θ moves in its box. Without it the whole signal on the grid moves.

    In ``"sampled"`` mode candidates are simulated plainly and only accepted ones are
    differentiated, by one more run with the probes, up to t* only
    (:meth:`fmu_falsifier.search.base.SearchContext.gradient`; a linearization, not a simulation):
    the probes cost several plain runs. ``memory`` (seconds) truncates that sweep before t*,
    ``structure`` (a :class:`~fmu_falsifier.fmu.loops.sampled.DiscreteStructure`) declares which discrete
    states each part reads (fewer probes).

    ``smooth`` (the default): where the critical point's gradient is blind — zero against zero
    differences, or its projected step cannot move (the critical predicate pinned at a box bound, t*
    where no searched variable reaches) — the descent steps on the gradient of the smooth robustness
    (:mod:`fmu_falsifier.search.smooth`, τ = ``temperature`` times the predicates' spread), which sees
    every sample; it accepts a step when the exact robustness improves, or stays and the smooth one
    improves, and goes back to the exact gradient as soon as the exact robustness has moved.
    """

    mode: str = "auto"
    cost: str = "robustness"
    h0: float = 0.5
    c: float = 2.0
    max_iterations: int = 200
    min_change: float = 1e-7
    patience: int = 8
    min_step: float = 1e-6
    stride: int = 1
    normalize: bool = True
    vertex_jumps: int = 0
    parameterization: Any = None
    memory: float | None = None
    structure: Any = None
    #: the black-box strategy (or a function that makes one) that ``run`` goes on with when the
    #: gradient fails its check
    fallback: Any = None
    #: the sampler (a :class:`~fmu_falsifier.search.base.Sampler`) whose members ``run`` descends from
    #: after the first descent, until the budget is spent (``None``: stop after the first descent)
    restarts: Any = None
    #: the smooth-robustness gradient where the critical point's is blind (see above)
    smooth: bool = True
    temperature: float = DEFAULT_TEMPERATURE
    name: str = "gd"

    def __post_init__(self) -> None:
        if self.mode not in MODES and self.mode not in ("auto", PERTURBATION, IMPULSE):
            raise ValueError(f"GradientDescent.mode {self.mode!r}: expected auto, {PERTURBATION}, {IMPULSE} or one of "
                             f"{', '.join(MODES)}")
        if self.cost not in COSTS:
            raise ValueError(f"GradientDescent.cost {self.cost!r}: expected one of {', '.join(COSTS)}")
        if not self.c > 1 or not self.h0 > 0:
            raise ValueError("GradientDescent needs c > 1 and h0 > 0")
        if not self.temperature > 0:
            raise ValueError(f"GradientDescent.temperature {self.temperature!r}: expected a positive number")

    @property
    def linearize(self) -> str:
        return {"discrete": "stages", "sampled": "sampled", PERTURBATION: None, IMPULSE: None}.get(self.mode, "grid")

    def resolved(self, problem) -> GradientDescent:
        """This configuration with ``mode="auto"`` made concrete for ``problem``."""
        if self.mode != "auto":
            return self
        return dataclasses.replace(self, mode=auto_mode(problem))

    def run(self, ctx: SearchContext) -> None:
        """Descend from the nominal candidate, then from the ``restarts`` sampler's members until the
        budget is spent; a gradient that fails its check hands the budget to ``fallback``."""
        if self.mode == "auto":
            return self.resolved(ctx.problem).run(ctx)
        lin = "stages" if self.vertex_jumps and self.linearize not in ("sampled", None) else self.linearize
        if self.mode in ("sampled", PERTURBATION, IMPULSE):
            lin = None if lin != "stages" else lin   # plain candidates; accepted ones differentiated
        start = ctx.evaluate(self._first(ctx), linearize=lin, stride=self.stride)
        self.descend(ctx, start)
        state = None
        while True:
            if self.fallback is not None and ctx.gradient_check is not None and ctx.gradient_check.failed:
                fallback = self.fallback if isinstance(self.fallback, Strategy) else self.fallback()
                fallback.run(ctx)   # the gradient failed its check: a black-box search spends the budget
                return
            if self.restarts is None:
                return
            state = state or self.restarts.start(ctx)
            cand = state.ask()
            ev = ctx.evaluate(cand, linearize=lin, stride=self.stride)
            state.tell(cand, ev)
            self.descend(ctx, ev)

    def _first(self, ctx: SearchContext) -> Candidate:
        """Where the descent starts: the best warm start (in the family, with one), else the nominal."""
        if ctx.warm_best is None:
            return ctx.problem.nominal()
        if self.parameterization is None:
            return ctx.warm_best.candidate
        par = self._bound(ctx.problem)
        return par.candidate(project(par, ctx.warm_best.candidate), origin=ctx.warm_best.candidate.origin)

    def descend(self, ctx: SearchContext, start: Evaluation) -> Evaluation:
        """Run Algorithm 1 from an evaluated candidate; return the best evaluation reached."""
        if self.mode == "auto":
            return self.resolved(ctx.problem).descend(ctx, start)
        problem = ctx.problem
        if self.mode == PERTURBATION and self.parameterization is None:
            raise ValueError("the perturbation gradient (a co-simulation FMU) needs an input parameterization: "
                             "search options { family = true } for gd/vertex+gd, { local = { family = true } } "
                             "for a hybrid")
        lazy = self.mode in ("sampled", PERTURBATION, IMPULSE)  # plain candidates; accepted ones differentiated
        lin = "stages" if self.vertex_jumps and not lazy else self.linearize
        each = None if lazy else lin
        if self.parameterization is not None and start.candidate.params is None:
            par = self._bound(problem)  # stay in the family: start from its nominal member
            member = par.candidate(par.nominal(), origin=self.name)
            if (not start.failed and np.array_equal(member.x0, start.candidate.x0)
                    and np.array_equal(member.w, start.candidate.w)):
                # the nominal input is the family's nominal member: its run is that member's (no re-run)
                start = dataclasses.replace(start, candidate=dataclasses.replace(start.candidate,
                                                                                 params=member.params))
            else:
                start = ctx.evaluate(member, linearize=each, stride=self.stride)
        if start.failed or start.trace is None or (not lazy and (
                start.trace.info.get("jacobians") is None or (lin == "stages" and start.trace.stages is None))):
            start = ctx.evaluate(start.candidate, linearize=each, stride=self.stride)
        if start.failed or start.robustness is None or start.robustness.critical_index is None:
            return start  # no critical point (e.g. infinite robustness): nothing to differentiate
        mover = _Family(self._bound(problem)) if self.parameterization is not None else _FreeForm(problem)
        if self.mode not in (PERTURBATION, IMPULSE) and lin == "stages":
            # the worst vertex first: a real simulation, accepted only when it improves, so it needs no
            # claim about the linearization (a violating vertex ends the search before any check is
            # spent); the gradient is checked where the descent starts
            start = self._jump(ctx, start)
        grad = self._gradient_at(ctx, start, first=True)
        if self.mode == IMPULSE:   # escalated by its own self-check (search/impulse), kept in ctx.gradient_check
            if grad is None:       # no estimate passed: a hybrid goes on with its sampler
                return self._unblinded(ctx, start, None, mover, lazy) if self._uninformative(ctx) else start
        elif not self.trusted(ctx, start, grad):
            # failed its check: a hybrid goes on with its sampler; zero against zero: the smooth gradient
            return self._unblinded(ctx, start, None, mover, lazy) if self._uninformative(ctx) else start
        best = start
        if self.mode in (PERTURBATION, IMPULSE):
            best, grad = self._jump_by_sign(ctx, start, grad)
        best, grad = self._controlled(ctx, best, grad, mover, lazy)
        return self._unblinded(ctx, best, grad, mover, lazy)

    def _controlled(self, ctx: SearchContext, best: Evaluation, grad: Any, mover: Any, lazy: bool):
        """:meth:`step_controlled` with the exact gradient, and that gradient at the point it returns."""
        last = [grad]

        def differentiate(ev: Evaluation) -> Any:
            last[0] = self._gradient_at(ctx, ev)
            return last[0]
        best = self.step_controlled(ctx, best, grad, lambda cand, g, h: mover.step(self, cand, g, h),
                                    differentiate, linearize=None if lazy else self.linearize)
        return best, last[0]

    @staticmethod
    def _uninformative(ctx: SearchContext) -> bool:
        check = ctx.gradient_check
        return check is not None and not check.informative

    def _blind(self, mover: Any, best: Evaluation, grad: Any) -> bool:
        """The exact gradient cannot move ``best``: none, zero, or its projected step (at ``h0``) is
        below ``min_step`` (every component it has points out of the box)."""
        if grad is None:
            return True
        step = mover.step(self, best.candidate, grad, self.h0)
        return step is None or step[1] < self.min_step

    def _unblinded(self, ctx: SearchContext, best: Evaluation, grad: Any, mover: Any, lazy: bool) -> Evaluation:
        """Where the exact gradient is blind at ``best``, the smooth one's descent; when that moved the exact
        robustness, the exact descent again from there (checked as at a start); until neither moves."""
        while self.smooth and self.mode in SMOOTH_MODES and self._blind(mover, best, grad):
            new = self._smooth_descent(ctx, best, mover, lazy)
            if not new.value < best.value:
                return new
            best = new
            grad = self._gradient_at(ctx, best, first=True)
            if grad is None or (self.mode != IMPULSE and not self.trusted(ctx, best, grad)):
                if not self._uninformative(ctx):
                    return best          # the exact gradient failed its check here
                grad = None
                continue
            best, grad = self._controlled(ctx, best, grad, mover, lazy)
        return best

    def _smooth_descent(self, ctx: SearchContext, best: Evaluation, mover: Any, lazy: bool) -> Evaluation:
        """Steps on the smooth robustness's gradient (τ fixed at ``best``'s): a step is kept when
        :func:`~fmu_falsifier.search.smooth.improves`; returns at the first that improves the exact robustness
        (its own gradient takes over), or where the step-size control stops."""
        par = self._bound(ctx.problem) if self.parameterization is not None else None
        formula = ctx.problem.requirement.formula
        pt = smooth_point(ctx, best, mode=self.mode, tau=None, temperature=self.temperature, parameterization=par)
        if pt is None:
            return best
        tally(ctx, uses=1)
        h = self.h0
        for _ in range(self.max_iterations):
            step = mover.step(self, pt.ev.candidate, pt.grad, h, projected=True)
            if step is None or step[1] < self.min_step:
                break
            cand = dataclasses.replace(step[0], origin=f"{self.name}-smooth")
            ev = ctx.evaluate(cand, linearize=None if lazy else self.linearize, stride=self.stride)
            value = math.nan if ev.failed else smooth_robustness(formula, ev.trace, tau=pt.tau).value
            if not improves(ev, value, pt.ev, pt.value):
                h /= self.c
                continue
            tally(ctx, steps=1)
            if ev.value < pt.ev.value:
                return ev
            nxt = smooth_point(ctx, ev, mode=self.mode, tau=pt.tau, temperature=self.temperature,
                               parameterization=par)
            if nxt is None:
                return ev
            pt, h = nxt, h * self.c
        return pt.ev

    def step_controlled(self, ctx: SearchContext, best: Evaluation, grad: Any, propose: Propose,
                        differentiate: Callable[[Evaluation], Any], linearize: str | None = None) -> Evaluation:
        """Algorithm 1's step-size control, from ``best`` (evaluated) and its gradient ``grad``.

        ``propose(candidate, grad, h)`` steps against the gradient by ``h``; an improvement is
        accepted, differentiated (``differentiate``) and grows ``h`` by ``c``, anything else shrinks
        it by ``c``. Stops after ``max_iterations`` proposals, when a step moves less than
        ``min_step``, when ``propose`` has none, or after ``patience`` accepted steps in a row that
        improved by less than ``min_change``. Returns the best evaluation reached.
        """
        h = self.h0
        stalls = 0
        for _ in range(self.max_iterations):
            step = propose(best.candidate, grad, h)
            if step is None:
                break
            cand, moved = step
            if moved < self.min_step:
                break
            ev = ctx.evaluate(cand, linearize=linearize, stride=self.stride)
            if not ev.failed and ev.value < best.value and ev.robustness.critical_index is not None:
                improvement = best.value - ev.value
                best = ev
                grad = differentiate(best)
                h *= self.c
                stalls = stalls + 1 if improvement < self.min_change else 0
                if stalls >= self.patience:
                    break
            else:
                h /= self.c
        return best

    def _gradient_at(self, ctx: SearchContext, ev: Evaluation, first: bool = False) -> Gradient | ParameterGradient:
        if self.mode == IMPULSE:  # identified responses, self-checked at a descent's start (search/impulse)
            par = self._bound(ctx.problem) if self.parameterization is not None else None
            return response_gradient(ctx, ev, cost=self.cost, parameterization=par, first=first)
        if self.mode == PERTURBATION:  # charged as the simulations it costs, rounded up
            ctx.check()
            par = self._bound(ctx.problem)
            theta = ev.candidate.params if ev.candidate.params is not None else par.nominal()
            need = math.ceil(perturbation_cost(ctx.problem, par, theta, int(ev.robustness.critical_index)))
            most = ctx.counters.budget.max_simulations
            if most is not None and ctx.counters.simulations + need > most:
                raise BudgetExhausted(f"simulation budget of {most} spent (a perturbation gradient needs "
                                      f"{need} more simulations)")
            g = perturbation_gradient(ctx.problem, par, theta, ev.robustness, cost=self.cost)
            ctx.counters.simulations += math.ceil(g.simulations)
            ctx.counters.linearizations += 1
            return g
        if self.mode == "sampled":
            return ctx.gradient(ev, cost=self.cost, memory=self.memory, structure=self.structure)
        return self._with_parameters(ctx, ev, self._gradient(ev, ctx.problem))

    def _with_parameters(self, ctx: SearchContext, ev: Evaluation, g: Gradient) -> Gradient:
        """``g`` with the entries of the searched parameters measured by simulation (the costate has none
        for them, :mod:`~fmu_falsifier.gradients.parameters`): one simulation each, counted."""
        wanted = searched_parameters(ctx.problem)
        if not wanted:
            return g
        ctx.check()
        most = ctx.counters.budget.max_simulations
        if most is not None and ctx.counters.simulations + len(wanted) > most:
            raise BudgetExhausted(f"simulation budget of {most} spent (the parameters' gradient entries need "
                                  f"{len(wanted)} more simulations)")
        entries, runs = parameter_entries(ctx.problem, ev.candidate, ev.trace, ev.robustness, g.cost_kind)
        ctx.counters.simulations += runs
        dx0 = np.array(g.dx0, dtype=float)
        for i, v in entries.items():
            dx0[i] = v
        return dataclasses.replace(g, dx0=dx0)

    def trusted(self, ctx: SearchContext, ev: Evaluation, grad: Gradient | ParameterGradient) -> bool:
        """Whether the run may use this mode's gradient: checked once per run against central
        differences of the real simulation (:mod:`fmu_falsifier.gradients.self_check`, four
        simulations, counted) before its first use; always, when the run does not check."""
        if not ctx.check_gradient:
            return True
        done = ctx.gradient_check
        if done is None or done.mode != self.mode or not done.informative:
            ctx.check()
            most = ctx.counters.budget.max_simulations
            if most is not None and ctx.counters.simulations + 2 * DIRECTIONS > most:
                raise BudgetExhausted(f"simulation budget of {most} spent (the gradient check needs "
                                      f"{2 * DIRECTIONS} more simulations)")
            done = self.self_check(ctx.problem, ev, grad)   # its own seed: the search's stream is untouched
            ctx.counters.simulations += done.simulations
            ctx.gradient_check = done
        return done.ok

    def self_check(self, problem, ev: Evaluation, grad: Gradient | ParameterGradient, seed: int = 0) -> SelfCheck:
        """This mode's gradient ``grad`` at ``ev`` against differences of the simulation (no counting)."""
        rob = ev.robustness
        if isinstance(grad, ParameterGradient):
            par = self._bound(problem)
            theta = ev.candidate.params if ev.candidate.params is not None else par.nominal()
            # forward differences from ev's trajectory only when it is the family's member at theta
            return check_vector(problem, par.candidate, np.asarray(theta, float), grad.dtheta, rob,
                                cost=grad.cost_kind, width=par.upper - par.lower, mode=self.mode, seed=seed,
                                nominal=ev.trace if ev.candidate.params is not None else None)
        z0, g, width = signal_vector(problem, ev.candidate, grad.dx0, grad.dw, parameters=self.mode != "sampled")
        return check_vector(problem, signal_members(ev.candidate, len(problem.initial.names)), z0, g, rob,
                            cost=grad.cost_kind, width=width, mode=self.mode, seed=seed, nominal=ev.trace)

    def _bound(self, problem):
        par = self.parameterization
        return par if isinstance(par, Parameterization) else bind(as_scheme(par), problem)

    def _jump(self, ctx: SearchContext, best: Evaluation) -> Evaluation:
        """Successive worst-vertex jumps while they improve (``vertex_jumps`` at most)."""
        for _ in range(self.vertex_jumps):
            par = self._bound(ctx.problem) if self.parameterization is not None else None
            lw = linearized_worst_case(ctx.problem, best.candidate, best.trace, parameterization=par)
            lw.vertex = dataclasses.replace(lw.vertex, origin=f"{self.name}-vertex")   # the search's jump
            if ctx.problem.offers("plain trace", ctx.problem.run_key(lw.vertex, None, None, 1)):
                # the margin simulated this vertex already: its run falsifies (and ends the search)
                # or decides whether the vertex is worth its Jacobians
                ev = ctx.evaluate(lw.vertex)
                if ev.failed or ev.value >= best.value or ev.robustness.critical_index is None:
                    break
            ev = ctx.evaluate(lw.vertex, linearize="stages", stride=self.stride)
            if ev.failed or ev.value >= best.value or ev.robustness.critical_index is None:
                break
            best = ev
        return best

    def _jump_by_sign(self, ctx: SearchContext, best: Evaluation, grad: ParameterGradient):
        """Jumps to the parameter box's first-order worst vertex (θ_m at the bound its gradient
        points away from), up to ``vertex_jumps`` times while it improves; without a family, to the
        input box's (every grid sample and searched start value at the bound its gradient picks)."""
        for _ in range(self.vertex_jumps):
            if self.parameterization is not None:
                par = self._bound(ctx.problem)
                theta = best.candidate.params if best.candidate.params is not None else par.nominal()
                vertex = np.where(grad.dtheta > 0, par.lower, np.where(grad.dtheta < 0, par.upper, theta))
                cand = par.candidate(vertex, origin=self.name)
            else:
                cand = sign_vertex(ctx.problem, best.candidate, grad, self.name)
            ev = ctx.evaluate(cand)
            if ev.failed or ev.value >= best.value or ev.robustness.critical_index is None:
                break
            best, nxt = ev, self._gradient_at(ctx, ev)
            if nxt is None:
                break
            grad = nxt
        return best, grad

    def _gradient(self, ev: Evaluation, problem) -> Gradient:
        g = gradient(ev.trace, ev.robustness, mode=self.mode, cost=self.cost, initial_states=problem.initial.names)
        return searched_inputs(g, ev.trace, problem.inputs.names)

    def direction(self, grad: Gradient, w_width: np.ndarray, x_width: np.ndarray, times: np.ndarray):
        """The descent direction: normalized so that its largest component, in box-width units, is
        one width (``normalize``); else the paper's raw δx0 = λ(0), δw(t) = B(t)ᵀλ(t)."""
        if not self.normalize:
            dt = np.diff(times, append=times[-1] + (times[-1] - times[-2]))
            if not np.any(grad.dw) and not np.any(grad.dx0):
                return None, None
            return grad.dw / dt[None, :], grad.dx0
        gw = grad.dw * w_width
        gx = grad.dx0 * x_width
        scale = max(np.abs(gw).max(initial=0.0), np.abs(gx).max(initial=0.0))
        if not math.isfinite(scale) or scale == 0.0:
            return None, None
        return gw / scale * w_width, gx / scale * x_width


class _FreeForm:
    """Steps on the whole input signal on the grid (the paper's variable) and x0."""

    def __init__(self, problem) -> None:
        self.problem = problem
        self.w_width = (problem.inputs.upper - problem.inputs.lower)[:, None]
        self.x_width = problem.initial.upper - problem.initial.lower

    def step(self, gd: GradientDescent, cand: Candidate, grad: Gradient, h: float, projected: bool = False):
        """``projected``: first drop the components that point out of the box where ``cand`` is at its
        bound (the projected gradient), so that a blocked component does not set the step's scale."""
        p = self.problem
        if projected:
            lo, hi = p.inputs.lower[:, None], p.inputs.upper[:, None]
            dw, dx0 = np.asarray(grad.dw, dtype=float), np.asarray(grad.dx0, dtype=float)
            w = cand.w[:, : dw.shape[1]]
            grad = dataclasses.replace(
                grad, dw=np.where(((dw > 0) & (w <= lo)) | ((dw < 0) & (w >= hi)), 0.0, dw),
                dx0=np.where(((dx0 > 0) & (cand.x0 <= p.initial.lower)) | ((dx0 < 0) & (cand.x0 >= p.initial.upper)),
                             0.0, dx0))
        dw, dx = gd.direction(grad, self.w_width, self.x_width, p.times)
        if dw is None:
            return None
        new = Candidate(p.initial.project(cand.x0 - h * dx), p.inputs.project(cand.w - h * dw), origin=gd.name)
        moved = max(np.abs(new.w - cand.w).max(initial=0.0) / max(self.w_width.max(initial=1.0), 1e-300),
                    np.abs(new.x0 - cand.x0).max(initial=0.0) / max(self.x_width.max(initial=1.0), 1e-300))
        return new, moved


class _Family:
    """Steps on the parameters θ of an input family (chain rule through the parameterization)."""

    def __init__(self, par) -> None:
        self.par = par
        self.width = np.maximum(par.upper - par.lower, 1e-300)

    def step(self, gd: GradientDescent, cand: Candidate, grad: Gradient, h: float, projected: bool = False):
        """``projected``: as :meth:`_FreeForm.step`, in θ."""
        par = self.par
        theta = cand.params if cand.params is not None else par.nominal()
        if isinstance(grad, ParameterGradient) or getattr(grad, "dtheta", None) is not None:  # already in θ
            g = grad.dtheta
        else:
            g = np.zeros(len(theta))
            for m, dx, dw, dtheta in parameter_differences(par, theta):
                g[m] = (np.sum(grad.dw * dw) + np.sum(grad.dx0 * dx)) / dtheta
        if projected:
            g = np.where(((g > 0) & (theta <= par.lower)) | ((g < 0) & (theta >= par.upper)), 0.0, g)
        gn = g * self.width
        scale = np.abs(gn).max(initial=0.0)
        if not math.isfinite(scale) or scale == 0.0:
            return None
        new_theta = np.clip(theta - h * gn / scale * self.width, par.lower, par.upper)
        moved = float(np.abs(new_theta - theta).max() / self.width.max())
        return par.candidate(new_theta, origin=gd.name), moved


def sign_vertex(problem, cand: Candidate, grad: Any, origin: str) -> Candidate:
    """The input box's first-order worst vertex for ``grad`` over (x0, every grid sample): each at
    the bound its gradient points away from, unchanged where the gradient is zero."""
    lo, hi = problem.inputs.lower[:, None], problem.inputs.upper[:, None]
    dw = np.asarray(grad.dw, dtype=float)
    w = np.where(dw > 0, lo, np.where(dw < 0, hi, cand.w))
    dx = np.asarray(grad.dx0, dtype=float).reshape(-1)
    x0 = np.where(dx > 0, problem.initial.lower, np.where(dx < 0, problem.initial.upper, cand.x0))
    return Candidate(x0, w, origin=origin)
