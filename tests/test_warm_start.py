"""Warm starts: counterexample CSVs a run simulates first and searches from (fmu_falsifier.search.warm).

The projection into a parameterization is checked on its own (a member comes back exactly, any other
signal goes to its nearest member); the searches on real FMUs: the warm start is the run's first
simulation, CMA-ES's first mean, simulated annealing's first state and a descent's start, a violating
one ends the run at once, and ``run --warm-start`` / ``[search] warm_start`` do it from a CSV.
"""

from __future__ import annotations

import json

import numpy as np
import pytest
from cli_run import cli, one_error_line
from shipped_specs import shipped_spec

from fmu_falsifier.budget import Budget
from fmu_falsifier.fmu import FmuSystem
from fmu_falsifier.parameterization import ControlPoints, Parameterization
from fmu_falsifier.problem import Problem, Requirement
from fmu_falsifier.search.base import falsify
from fmu_falsifier.search.registry import make_strategy
from fmu_falsifier.search.warm import ORIGIN, project
from fmu_falsifier.signals import Candidate, InputRange, InputSpace

GRID = np.round(np.arange(101) * 0.02, 10)


def space() -> InputSpace:
    return InputSpace((InputRange("u", -1.0, 1.0, 0.0), InputRange("v", 0.0, 10.0)), np.arange(21) * 0.5)


def misfit(par: Parameterization, theta: np.ndarray, cand: Candidate) -> float:
    _, w = par.signals(theta)
    return float(np.sum((w - cand.w) ** 2))


@pytest.mark.parametrize("shapes", [(ControlPoints("hold", 5), ControlPoints("hold", 1)),
                                    (ControlPoints("linear", 3), ControlPoints("hold", 2))])
def test_a_member_is_read_back_exactly_and_any_signal_goes_to_its_nearest_member(shapes):
    par = Parameterization(space(), shapes=shapes)
    rng = np.random.default_rng(4)
    theta = par.sample(rng)
    member = par.candidate(theta)
    assert np.allclose(project(par, Candidate(member.x0, member.w)), theta, atol=1e-9)   # without its θ
    other = Candidate(np.zeros(0), np.vstack([rng.uniform(-1, 1, 21), rng.uniform(0, 10, 21)]))
    best = project(par, other)
    assert par.contains(par.candidate(best))
    for j in range(par.dimension):   # no value entry can be moved to fit better
        for eps in (-1e-3, 1e-3):
            moved = best.copy()
            moved[j] += eps
            assert misfit(par, par.clip(moved), other) >= misfit(par, best, other) - 1e-12


def test_a_candidate_that_carries_its_own_theta_keeps_it():
    par = Parameterization(space(), shapes=(ControlPoints("hold", 3, varying_times=True), ControlPoints("hold", 1)))
    theta = par.sample(np.random.default_rng(1))
    assert np.array_equal(project(par, par.candidate(theta)), theta)


@pytest.fixture(scope="module")
def linear(fmu_path) -> FmuSystem:
    return FmuSystem(str(fmu_path("LinearTest")))


def linear_problem(system: FmuSystem, formula: str) -> Problem:
    sp = InputSpace((InputRange("u1", -1.0, 1.0, 0.0), InputRange("u2", -1.0, 1.0, 0.0)), GRID)
    return Problem(system, Requirement.parse(formula), sp, fixed_start={"x1": 0.0, "x2": 0.0, "x3": 0.0})


def constant(problem: Problem, a: float, b: float) -> Candidate:
    return Candidate(np.zeros(0), np.vstack([np.full(len(GRID), a), np.full(len(GRID), b)]))


HOLDS = "always (y1 < 1000)"
HOLD4 = {"parameterization": ControlPoints("hold", 4)}   # every input: 4 pieces


def run(problem: Problem, method: str, warm: list[Candidate], budget: int, **options):
    seen: list[Candidate] = []
    result = falsify(problem, search=make_strategy(method, **options), budget=Budget(max_simulations=budget),
                     seed=3, callback=lambda ev: seen.append(ev.candidate), warm_start=warm)
    return result, seen


def test_cmaes_starts_its_first_generation_around_the_warm_start(linear):
    problem = linear_problem(linear, HOLDS)
    warm = constant(problem, 0.6, -0.4)
    result, seen = run(problem, "cmaes", [warm], 6, warm_sigma=0.01, **HOLD4)
    assert result.history[0].origin == ORIGIN and not result.falsified
    for cand in seen[1:]:
        assert cand.origin == "cmaes"
        assert np.abs(cand.w[0] - 0.6).max() < 0.1 and np.abs(cand.w[1] + 0.4).max() < 0.1, cand.params
    _, cold = run(problem, "cmaes", [], 5, warm_sigma=0.01, **HOLD4)   # the middle of the box, sigma 0.3
    assert not all(np.abs(c.w[0] - 0.6).max() < 0.1 and np.abs(c.w[1] + 0.4).max() < 0.1 for c in cold)


def test_annealing_moves_from_the_warm_start_and_a_descent_starts_there(linear):
    problem = linear_problem(linear, HOLDS)
    warm = constant(problem, 0.5, 0.5)
    _, seen = run(problem, "sa", [warm], 3)
    assert [c.origin for c in seen] == [ORIGIN, "sa", "sa"]          # no random first state
    _, cold = run(problem, "sa", [], 2)
    assert cold[0].origin == "sa:start"
    result, seen = run(problem, "gd", [warm], 3)
    assert [c.origin for c in seen[:2]] == [ORIGIN, ORIGIN]          # the descent's start: the warm start
    assert np.array_equal(seen[1].w, warm.w)


def test_a_violating_warm_start_ends_the_run_in_one_simulation(linear):
    problem = linear_problem(linear, "always (y1 < 0.01)")
    result, seen = run(problem, "cmaes", [constant(problem, 1.0, 1.0)], 50)
    assert result.falsified and result.simulations == 1 and result.best.candidate.origin == ORIGIN


def test_run_warm_start_replays_an_earlier_counterexample_first(fmu_path, tmp_path):
    spec = shipped_spec(tmp_path, "tank_pi_band", fmu_path("TankPI"), budget=60)
    first = json.loads(cli("run", spec, "--no-margin", "--seed", "1", "--out", tmp_path / "a", "--json").stdout)
    assert first["falsified"], first
    (csv,) = (tmp_path / "a").rglob("counterexample.csv")
    again = json.loads(cli("run", spec, "--no-margin", "--seed", "2", "--warm-start", csv, "--json").stdout)
    assert again["falsified"] and again["simulations"] == 1 and again["found_by"] == ORIGIN
    assert again["warm_start"] == [str(csv)]
    assert again["robustness"] == pytest.approx(first["robustness"], abs=1e-9)
    in_spec = tmp_path / "in_spec.toml"
    in_spec.write_text(spec.read_text().replace("[search]\n", f'[search]\nwarm_start = "{csv.as_posix()}"\n', 1))
    same = json.loads(cli("run", in_spec, "--no-margin", "--seed", "2", "--json").stdout)
    assert same["falsified"] and same["simulations"] == 1 and same["found_by"] == ORIGIN


def test_a_warm_start_that_cannot_be_read_is_a_one_line_error(fmu_path, tmp_path):
    spec = shipped_spec(tmp_path, "tank_pi_band", fmu_path("TankPI"), budget=10)
    missing = tmp_path / "missing.toml"
    missing.write_text(spec.read_text().replace("[search]\n", '[search]\nwarm_start = "nope.csv"\n', 1))
    line = one_error_line(cli("run", missing, "--no-margin"))
    assert "warm_start" in line and "no such file" in line and "nope.csv" in line, line
    bad = tmp_path / "bad.csv"
    bad.write_text("time,throttle\n0,1\n30,1\n")
    line = one_error_line(cli("run", spec, "--no-margin", "--warm-start", bad))
    assert str(bad) in line and "'throttle'" in line, line


def test_cmaes_local_restarts_search_around_the_best_point_so_far(linear):
    """Every other restart is local: from the best point of the runs before, with step local_sigma."""
    problem = linear_problem(linear, "always (y1 < 1000)")
    opts = dict(popsize=4, local_restarts=True, local_sigma=0.001, options={"maxiter": 2}, **HOLD4)
    result, seen = run(problem, "cmaes", [], 24, **opts)
    values = [h.value for h in result.history]
    best = seen[int(np.argmin(values[:8]))]                   # the first (global) run: 2 generations of 4
    for cand in seen[8:16]:                                   # the local run around it
        assert np.abs(cand.w - best.w).max() < 0.02, (cand.params, best.params)
    assert max(np.abs(c.w - best.w).max() for c in seen[16:24]) > 0.05   # then a global one again
    with pytest.raises(ValueError, match="restart_patience"):
        make_strategy("cmaes", restart_patience=0)
