"""The contract every registered strategy keeps, on real FMUs (no mocks, no skip lists).

For each name of :func:`fmu_falsifier.search.registry.available` with its default options:
it respects a simulation budget and a time budget, the same seed gives the same run, it
survives failed simulations (FaultyError returns fmi2Error whenever w > 0.9) and it stops at
the first confirmed falsification.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from fmu_falsifier.budget import Budget
from fmu_falsifier.fmu import FmuSystem
from fmu_falsifier.problem import Problem, Requirement
from fmu_falsifier.search.base import falsify
from fmu_falsifier.search.registry import StrategyError, available, make_strategy
from fmu_falsifier.signals import InputRange, InputSpace

METHODS = available()
GRID = np.round(np.arange(101) * 0.02, 10)   # 2 s on a 0.02 s grid: fast simulations


@pytest.fixture(scope="module")
def faulty(fmu_path) -> FmuSystem:
    """dx/dt = -x + w, y = x; returns fmi2Error while w > 0.9."""
    return FmuSystem(str(fmu_path("FaultyError")))


@pytest.fixture(scope="module")
def linear(fmu_path) -> FmuSystem:
    return FmuSystem(str(fmu_path("LinearTest")))


def faulty_problem(system: FmuSystem, formula: str, nominal: float = 0.0, faults: bool = True) -> Problem:
    """The Faulty plant; ``faults=False`` sets its parameter fault_mode to 0 (it never fails)."""
    space = InputSpace((InputRange("w", -1.0, 1.0, nominal),), GRID)
    fixed = {} if faults else {"fault_mode": 0.0}
    return Problem(system, Requirement.parse(formula), space, fixed_start=fixed)


def linear_problem(system: FmuSystem, formula: str) -> Problem:
    space = InputSpace((InputRange("u1", -1.0, 1.0, 0.0), InputRange("u2", -1.0, 1.0, 0.0)), GRID)
    return Problem(system, Requirement.parse(formula), space, fixed_start={"x1": 0.0, "x2": 0.0, "x3": 0.0})


def check_simulations(result) -> int:
    """The simulations of the run's gradient check and of the smooth gradient's check (counted in
    ``simulations``; in the history only when they are whole simulations: ``Result.extra["smooth"]``)."""
    smooth = (result.extra.get("smooth") or {}).get("simulations", 0)
    return smooth + (0 if result.gradient_check is None else result.gradient_check.simulations)


def values(result) -> list[float]:
    return [h.value for h in result.history]


def same(a: list[float], b: list[float]) -> bool:
    return len(a) == len(b) and all((math.isnan(x) and math.isnan(y)) or x == y
                                    for x, y in zip(a, b, strict=True))


def test_every_documented_name_is_registered() -> None:
    assert set(METHODS) >= {"ur", "sa", "cmaes", "nm", "gd", "ur+gd", "sa+gd", "cmaes+gd"}
    with pytest.raises(StrategyError, match="valid methods are ur, sa"):
        make_strategy("annealing")
    with pytest.raises(StrategyError, match="unknown option"):
        make_strategy("sa", temperature=3)


@pytest.mark.parametrize("method", METHODS)
def test_respects_the_simulation_budget(method: str, linear: FmuSystem) -> None:
    problem = linear_problem(linear, "always (y1 < 100)")           # cannot be falsified
    result = falsify(problem, search=make_strategy(method), budget=Budget(max_simulations=25), seed=1)
    assert not result.falsified
    assert 1 <= result.simulations <= 25
    # every whole simulation of the run is in its history (witnesses included); only the checks'
    # difference runs that end at t* may be missing, and nothing is recorded that was not counted
    assert result.simulations - check_simulations(result) <= len(result.history) <= result.simulations
    if result.simulations < 25:                                      # only a local search may stop early
        assert result.stop_reason == "search converged"
    assert make_strategy(method).name == method


@pytest.mark.parametrize("method", METHODS)
def test_respects_the_time_budget(method: str, linear: FmuSystem) -> None:
    problem = linear_problem(linear, "always (y1 < 100)")
    result = falsify(problem, search=make_strategy(method),
                     budget=Budget(max_simulations=None, max_seconds=0.4), seed=1)
    assert result.wall_seconds < 0.4 + 0.5                           # one simulation takes milliseconds
    assert result.stop_reason in ("time budget of 0.4 s spent", "search converged")


@pytest.mark.parametrize("method", METHODS)
def test_same_seed_same_run(method: str, faulty: FmuSystem) -> None:
    problem = faulty_problem(faulty, "always[1.5,2] (y < 0.8)")
    runs = [falsify(problem, search=make_strategy(method), budget=Budget(max_simulations=40), seed=7)
            for _ in range(2)]
    assert same(values(runs[0]), values(runs[1]))
    assert runs[0].simulations == runs[1].simulations
    if runs[0].best is not None:
        assert np.array_equal(runs[0].best.candidate.w, runs[1].best.candidate.w)


@pytest.mark.parametrize("method", METHODS)
def test_survives_failed_simulations(method: str, faulty: FmuSystem) -> None:
    # the nominal input (0.95) already fails, and so does every sample with a control point above 0.9
    problem = faulty_problem(faulty, "always (y < 5)", nominal=0.95)
    result = falsify(problem, search=make_strategy(method), budget=Budget(max_simulations=30), seed=2)
    assert result.failed_simulations >= 1
    assert result.simulations <= 30
    assert any(h.error and "fmi2Error" in h.error for h in result.history)
    if result.best is not None:                                      # a failure never becomes the best
        assert not result.best.failed and math.isfinite(result.best.value)
    assert not result.falsified


@pytest.mark.parametrize("method", METHODS)
def test_stops_at_the_first_confirmed_falsification(method: str, faulty: FmuSystem) -> None:
    problem = faulty_problem(faulty, "always[1.5,2] (y < 0.4)", faults=False)
    result = falsify(problem, search=make_strategy(method), budget=Budget(max_simulations=150), seed=3)
    assert result.falsified, f"{method} did not falsify an easy requirement in 150 simulations"
    vals = values(result)
    unconfirmed = {e.index for e in result.unconfirmed}              # RK4 said < 0, the tight re-run did not
    indices = [h.index for h in result.history]                      # the gradient check's runs have none
    first = next(i for i, v in zip(indices, vals, strict=True) if v < 0 and i not in unconfirmed)
    assert result.simulations == first == indices[-1]                # nothing simulated after it
    assert len(vals) == result.simulations - check_simulations(result)
    assert result.best.index == first and result.best.confirmed
    assert result.confirmed_robustness is not None and result.confirmed_robustness < 0
    assert result.stop_reason == "falsified"


# -- what the hybrids and samplers promise beyond the contract ------------------------------------------

class RecordingLocal:
    """The real gradient descent, remembering where each descent started."""

    def __init__(self) -> None:
        from fmu_falsifier.search.gradient import GradientDescent

        self.gd = GradientDescent(max_iterations=5)
        self.name = "gd"
        self.starts: list = []
        self.at: list[int] = []
        self.spans: list[range] = []       # the simulation indices each descent spent

    def descend(self, ctx, start):
        self.starts.append(start)
        self.at.append(ctx.counters.simulations)
        try:
            return self.gd.descend(ctx, start)
        finally:
            self.spans.append(range(self.at[-1] + 1, ctx.counters.simulations + 1))


def test_hybrid_descends_from_the_best_sample_after_patience_stalls(faulty: FmuSystem) -> None:
    from fmu_falsifier.search.hybrid import Hybrid
    from fmu_falsifier.search.samplers import UniformRandom

    problem = faulty_problem(faulty, "always (y < 5)", faults=False)    # never falsified: runs to the end
    local = RecordingLocal()
    result = falsify(problem, search=Hybrid(UniformRandom(), local, patience=10),
                     budget=Budget(max_simulations=160), seed=4)
    assert result.simulations == 160 and len(local.starts) >= 2
    local_sims = {i for span in local.spans for i in span}
    samples = [h for h in result.history if h.index not in local_sims]
    assert {h.origin for h in samples} == {"ur"}
    # replay the rule: a descent when `patience` samples in a row did not improve the sampler's best
    expected, best, since = [], math.inf, 0
    for h in samples:
        if h.value < best:
            best, since = h.value, 0
        else:
            since += 1
        if since >= 10:
            expected.append(h.index)
            since = 0
    assert local.at == expected[:len(local.at)]
    previous = 0
    for start, at in zip(local.starts, local.at, strict=True):
        # from the best sample drawn since the previous descent, lifted to the full grid
        since_last = [h for h in samples if previous < h.index <= at]
        assert start.candidate.origin == "ur" and start.value == min(h.value for h in since_last)
        assert start.candidate.w.shape == problem.inputs.shape and start.candidate.params is not None
        previous = at
    assert samples[-1].index > local.at[0]                             # sampling went on after a descent


def test_sa_and_hit_and_run_stay_in_the_box() -> None:
    from fmu_falsifier.search.samplers import hit_and_run, truncated_normal

    rng = np.random.default_rng(0)
    u = rng.uniform(size=23)
    for disp in (0.01, 0.3, 0.99):
        for _ in range(200):
            v = hit_and_run(u, disp, rng)
            assert v.shape == u.shape and np.all((v >= 0) & (v <= 1))
            u = v
    draws = [truncated_normal(0.5, -0.2, 3.0, rng) for _ in range(2000)]
    assert min(draws) >= -0.2 and max(draws) <= 3.0 and 0.1 < np.mean(draws) < 0.5


def _run_collecting(problem: Problem, method: str, sims: int, seed: int, **opts):
    seen: list = []
    result = falsify(problem, search=make_strategy(method, **opts), budget=Budget(max_simulations=sims),
                     seed=seed, callback=seen.append)
    return result, seen


@pytest.mark.parametrize("method", ["ur", "sa", "cmaes", "sa+gd"])
def test_nominal_first_comes_before_the_corners(linear, method):
    """``nominal_first = true``: the spec's nominal input once, first (not the box's centre); then the
    corners, then the sampler; alone, it is followed by the sampler at once."""
    space = InputSpace((InputRange("u1", -1.0, 1.0, 0.3), InputRange("u2", -1.0, 1.0, -0.6)), GRID)
    problem = Problem(linear, Requirement.parse("always[0,2] (y1 <= 100)"), space,
                      fixed_start={"x1": 0.0, "x2": 0.0, "x3": 0.0})
    hold = {"kind": "hold", "control_points": 4}
    _, seen = _run_collecting(problem, method, 7, 3, nominal_first=True, constant_corners=True, parameterization=hold)
    assert [e.candidate.origin for e in seen[:5]] == ["nominal"] + ["constant-corner"] * 4
    assert np.allclose(seen[0].candidate.w[0], 0.3) and np.allclose(seen[0].candidate.w[1], -0.6)
    assert all(e.candidate.origin not in ("nominal", "constant-corner") for e in seen[5:])
    _, alone = _run_collecting(problem, method, 2, 3, nominal_first=True, parameterization=hold)
    assert alone[0].candidate.origin == "nominal" and alone[1].candidate.origin != "nominal"


@pytest.mark.parametrize("method", ["ur", "sa", "cmaes", "sa+gd"])
def test_constant_corners_come_first_then_the_sampler(linear, method):
    """``constant_corners = true``: the 4 constant signals at the corners of the (u1, u2) box, each once,
    in a seeded order, then the sampler's own samples."""
    problem = linear_problem(linear, "always[0,2] (y1 <= 100)")   # holds: the whole budget is spent
    opts = {"constant_corners": True, "parameterization": {"kind": "hold", "control_points": 4}}
    result, seen = _run_collecting(problem, method, 8, 3, **opts)
    assert len(seen) == 8 and not result.falsified
    corners = seen[:4]
    assert [e.candidate.origin for e in corners] == ["constant-corner"] * 4
    levels = {tuple(tuple(np.unique(e.candidate.w[i]).tolist()) for i in range(2)) for e in corners}
    assert levels == {((a,), (b,)) for a in (-1.0, 1.0) for b in (-1.0, 1.0)}   # every corner, constant
    assert all(e.candidate.origin != "constant-corner" for e in seen[4:])
    _, again = _run_collecting(problem, method, 8, 3, **opts)
    assert [e.candidate.w.tolist() for e in again] == [e.candidate.w.tolist() for e in seen]
    orders = {tuple(tuple(e.candidate.w[:, 0].tolist()) for e in _run_collecting(problem, method, 4, s, **opts)[1])
              for s in range(4)}
    assert len(orders) > 1                                           # the order is the seed's
