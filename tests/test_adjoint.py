"""Adjoint gradients against central finite differences of the real FMU simulation (issue 4)."""

from __future__ import annotations

import numpy as np
import pytest

from fmu_falsifier.fmu import FmuSystem
from fmu_falsifier.gradients.check import check_gradient
from fmu_falsifier.problem import Candidate, Problem, Requirement
from fmu_falsifier.signals import InitialSpace, InputRange, InputSpace

SC_REQ = "always[30,35] (p >= 87 and p <= 87.5)"
FNN_REQ = "always((x1 < 0 and eventually[0,0.01] x1 > 0) -> eventually[0,7] always x1 < 0.1)"


def sc_problem(path, horizon=35.0):
    t = np.round(np.arange(int(round(horizon / 0.01)) + 1) * 0.01, 10)
    return Problem(FmuSystem(path), Requirement.parse(SC_REQ),
                   InputSpace((InputRange("Fs", 3.99, 4.01, 4.0),), t))


@pytest.fixture(scope="module")
def sc(fmu_path):
    return sc_problem(fmu_path("SteamCondenser"))


@pytest.fixture(scope="module")
def fnn(fmu_path):
    t = np.round(np.arange(3001) * 0.01, 10)
    sys = FmuSystem(fmu_path("FnnNonlinear"))
    return Problem(sys, Requirement.parse(FNN_REQ), InputSpace((InputRange("w", -0.1, 0.1, 0.0),), t),
                   initial=InitialSpace((InputRange("x1", -0.25, -0.15, -0.2),)))


@pytest.fixture(scope="module")
def linear(fmu_path):
    sys = FmuSystem(fmu_path("LinearTest"))
    t = np.round(np.arange(501) * 0.01, 10)
    y = sys.output_names[0]
    ranges = tuple(InputRange(u, -1.0, 1.0, 0.0) for u in sys.input_names)
    x = sys.state_names[0]
    return Problem(sys, Requirement.parse(f"always[4,5] ({y} <= 0.5)"), InputSpace(ranges, t),
                   initial=InitialSpace((InputRange(x, -1.0, 1.0, 0.2),)))


def wavy(problem: Problem, amp: float = 0.3, seed: int = 0) -> Candidate:
    rng = np.random.default_rng(seed)
    lo, hi = problem.inputs.lower[:, None], problem.inputs.upper[:, None]
    mid, half = (lo + hi) / 2, (hi - lo) / 2
    t = problem.times
    phase = rng.uniform(0, 6, size=(len(lo), 1))
    w = mid + amp * half * np.sin(0.9 * t[None, :] + phase)
    return Candidate(problem.initial.nominal(), w)


@pytest.mark.parametrize("cost", ["distance", "robustness"])
def test_discrete_gradient_linear(linear, cost):
    r = check_gradient(linear, wavy(linear), mode="discrete", cost=cost, samples=40)
    assert r.cosine >= 0.9999, r
    assert r.max_relative_error < 1e-4


def test_discrete_gradient_fnn(fnn):
    r = check_gradient(fnn, wavy(fnn, 0.5), mode="discrete", cost="distance", samples=40)
    assert r.cosine >= 0.9999, r


def test_discrete_gradient_steam_condenser(sc):
    r = check_gradient(sc, wavy(sc, 0.5), mode="discrete", cost="distance", samples=40)
    assert r.cosine >= 0.999, r


@pytest.mark.parametrize("name", ["linear", "fnn", "sc"])
def test_continuous_gradient_close(name, request):
    problem = request.getfixturevalue(name)
    r = check_gradient(problem, wavy(problem, 0.5), mode="continuous", cost="distance", samples=40)
    assert r.cosine >= 0.95, r


def test_a_cvode_search_descends_with_the_continuous_adjoint(linear):
    """CVode has no RK4 stages: GradientDescent(mode="auto") takes the costate ODE on grid
    Jacobians, whose gradient agrees with differences of the CVode simulation, and descends."""
    import dataclasses

    from fmu_falsifier.budget import Budget
    from fmu_falsifier.search.base import falsify
    from fmu_falsifier.search.gradient import GradientDescent

    cv = dataclasses.replace(linear, options=dataclasses.replace(linear.options, solver="cvode", rtol=1e-10,
                                                                  atol=1e-12))
    assert GradientDescent().resolved(cv).mode == "continuous"
    r = check_gradient(cv, wavy(cv, 0.5), mode="continuous", cost="distance", samples=40)
    assert r.cosine >= 0.95, r
    res = falsify(cv, search=GradientDescent(max_iterations=5), budget=Budget(max_simulations=12), seed=0)
    values = [h.value for h in res.history]
    assert res.linearizations >= 1 and min(values) < values[0]
