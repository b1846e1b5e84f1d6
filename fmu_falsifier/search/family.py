"""Local search inside a piecewise-constant input family, and random members of it.

A family fixes the piece times of every input (:class:`PiecewiseConstant`); the searched
variables are the piece values. :class:`FamilyDescent` runs Algorithm 1 on them (through the
sampled-data gradient by default), :class:`FamilyRandom` draws members uniformly (its baseline).

>>> gd = FamilyDescent(draw=draw, mode="sampled")                             # doctest: +SKIP
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from ..gradients import Gradient
from ..problem import Candidate, Evaluation, Problem
from .base import SearchContext, Strategy
from .gradient import GradientDescent


@dataclass(frozen=True, eq=False)
class PiecewiseConstant:
    """Inputs constant on the grid pieces ``[starts[j], starts[j+1])``: values ``v[nw, p]``.

    ``lift`` puts the values on the grid; ``pullback`` maps a gradient over the grid samples onto
    the piece values (the sum over each piece: ``∂J/∂v_j = Σ_{k in piece j} ∂J/∂w_k``).
    """

    starts: np.ndarray
    n: int

    def __post_init__(self) -> None:
        s = np.asarray(self.starts, dtype=int)
        if s.ndim != 1 or len(s) == 0 or s[0] != 0 or np.any(np.diff(s) <= 0) or s[-1] >= self.n:
            raise ValueError(f"PiecewiseConstant: piece starts must begin at 0 and increase within the "
                             f"grid of {self.n} points, got {s.tolist()}")
        object.__setattr__(self, "starts", s)

    @property
    def pieces(self) -> int:
        return len(self.starts)

    def lift(self, values: np.ndarray) -> np.ndarray:
        lengths = np.diff(np.append(self.starts, self.n))
        return np.repeat(np.atleast_2d(values), lengths, axis=1)

    def pullback(self, dw: np.ndarray) -> np.ndarray:
        return np.add.reduceat(dw, self.starts, axis=1)


Draw = Callable[[np.random.Generator, Problem], tuple[PiecewiseConstant, np.ndarray]]


@dataclass(frozen=True)
class FamilyDescent(GradientDescent):
    """Algorithm 1 inside a piecewise-constant input family, from random members of it.

    Each restart draws a member (``draw(rng, problem)`` gives the pieces and their values), then
    steps the piece values against the projected gradient (``PiecewiseConstant.pullback``),
    normalized and step-controlled by the same code as :class:`GradientDescent`
    (:meth:`GradientDescent.step_controlled`) (InBox projection, step
    ``× c`` after an improvement, ``/ c`` otherwise; stop on ``max_iterations``, ``patience`` or
    ``min_step``), and restarts until the driver stops it. The piece times stay fixed within a
    descent, so every candidate is in the family.

    Candidates are simulated plainly; only an accepted one is linearized (one more run of the
    same, deterministic simulation with the probes: counted as a linearization, not as a
    simulation). ``mode``: ``"sampled"`` (through the controller) or ``"discrete"`` (frozen z,
    for comparison). ``memory`` truncates the sampled sweep
    (see :func:`~fmu_falsifier.gradients.sampled.sampled_gradient`).
    """

    draw: Draw | None = None
    mode: str = "sampled"
    h0: float = 0.25
    max_iterations: int = 20
    patience: int = 3
    min_step: float = 1e-3
    name: str = "family-gd"

    def run(self, ctx: SearchContext) -> None:
        if self.draw is None:
            raise ValueError("FamilyDescent needs draw(rng, problem) -> (PiecewiseConstant, values)")
        while True:
            family, values = self.draw(ctx.rng, ctx.problem)
            self.descend_family(ctx, family, values)

    def gradient_at(self, ctx: SearchContext, ev: Evaluation) -> Gradient:
        """The gradient at an accepted candidate (one linearization); a subclass may give another
        direction (e.g. a random one, as a null model)."""
        return ctx.gradient(ev, mode=self.mode, cost=self.cost, memory=self.memory,
                            structure=self.structure, initial=False)

    def descend_family(self, ctx: SearchContext, family: PiecewiseConstant, values: np.ndarray) -> Evaluation:
        problem = ctx.problem
        lo, hi = problem.inputs.lower[:, None], problem.inputs.upper[:, None]
        width = hi - lo
        v = np.clip(np.atleast_2d(np.asarray(values, dtype=float)), lo, hi)
        x0 = problem.initial.nominal()
        best = ctx.evaluate(Candidate(x0, family.lift(v), params=v.ravel(), origin=self.name))
        if best.failed or best.robustness is None or best.robustness.critical_index is None:
            return best
        grad = family.pullback(self.gradient_at(ctx, best).dw)
        shape = v.shape

        def propose(cand: Candidate, grad: np.ndarray, h: float) -> tuple[Candidate, float] | None:
            gw = grad * width
            scale = np.abs(gw).max(initial=0.0)
            if not np.isfinite(scale) or scale == 0.0 or h < self.min_step:
                return None
            v = cand.params.reshape(shape)
            cand_v = np.clip(v - h * (gw / scale) * width, lo, hi)
            moved = np.abs(cand_v - v).max() / width.max()
            return Candidate(x0, family.lift(cand_v), params=cand_v.ravel(), origin=self.name), moved

        return self.step_controlled(ctx, best, grad, propose,
                                    lambda ev: family.pullback(self.gradient_at(ctx, ev).dw))


@dataclass(frozen=True)
class FamilyRandom(Strategy):
    """Uniform random members of the family (``draw``), one simulation each, until stopped."""

    draw: Draw | None = None
    name: str = "family-random"

    def run(self, ctx: SearchContext) -> None:
        if self.draw is None:
            raise ValueError("FamilyRandom needs draw(rng, problem) -> (PiecewiseConstant, values)")
        x0 = ctx.problem.initial.nominal()
        while True:
            family, values = self.draw(ctx.rng, ctx.problem)
            ctx.evaluate(Candidate(x0, family.lift(values), params=np.ravel(values), origin=self.name))
