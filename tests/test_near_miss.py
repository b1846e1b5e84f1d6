"""Near-miss confirmation (``confirm_below``): a fast search setting, the verdict from the primary one.

LinearTest on a 0.5 s grid: one RK4 step per interval is off by about 1e-3, so a threshold set
between the RK4 and the tight-CVode extremum of ``y1`` makes the search say "holds" where the
tight simulation says "violated". The threshold is computed from the two simulations, not typed in.
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from fmu_falsifier.budget import Budget
from fmu_falsifier.errors import Falsified, SpecError
from fmu_falsifier.fmu import FmuSystem
from fmu_falsifier.problem import TIGHT, Problem, Requirement, SimulationOptions
from fmu_falsifier.search.base import SearchContext
from fmu_falsifier.signals import InputRange, InputSpace
from fmu_falsifier.spec import load_spec_text


@pytest.fixture(scope="module")
def setup(fmu_path):
    system = FmuSystem(fmu_path("LinearTest"))
    times = np.arange(11) * 0.5
    inputs = InputSpace((InputRange("u1", 0.0, 1.0, 0.5), InputRange("u2", 0.0, 1.0, 0.5)), times)

    def problem(formula: str, **kw) -> Problem:
        kw.setdefault("confirm_options", (TIGHT,))
        return Problem(system, Requirement.parse(formula), inputs, **kw)

    probe = problem("always (y1 > -100)")
    cand = probe.nominal()
    search = probe.evaluate(cand).trace.outputs[0]
    tight = probe.evaluate(cand, options=TIGHT).trace.outputs[0]
    # at the grid points, the extremum where the two disagree most
    k = int(np.argmax(np.abs(search - tight)))
    lo, hi = sorted((search[k], tight[k]))
    c = float(0.5 * (lo + hi))
    # the predicate that RK4 satisfies and tight CVode violates at the grid point k
    op = ">" if search[k] > tight[k] else "<"
    t = float(times[k])
    formula = f"always[{t:g},{t:g}] (y1 {op} {c!r})"
    return problem, cand, formula, abs(search[k] - c), abs(search[k] - tight[k])


def evaluate(problem: Problem, cand) -> tuple[SearchContext, BaseException | None]:
    ctx = SearchContext(problem, Budget(max_simulations=5), seed=0)
    try:
        ctx.evaluate(cand)
    except Falsified as exc:
        return ctx, exc
    return ctx, None


def test_the_fixture_is_a_real_near_miss(setup) -> None:
    problem, cand, formula, gap, spread = setup
    p = problem(formula)
    assert spread > 1e-5                        # the coarse RK4 really is off
    assert p.evaluate(cand).value == pytest.approx(gap) and gap > 0
    assert p.evaluate(cand, options=TIGHT).value < 0


def test_a_near_miss_is_not_checked_by_default(setup) -> None:
    problem, cand, formula, _, _ = setup
    ctx, raised = evaluate(problem(formula), cand)
    assert raised is None and ctx.counters.confirmations == 0 and ctx.falsification is None


def test_a_near_miss_below_the_margin_is_confirmed_under_the_primary_setting(setup) -> None:
    problem, cand, formula, gap, _ = setup
    second = SimulationOptions(solver="rk4", substeps=20)
    p = replace(problem(formula, confirm_below=2 * gap), confirm_options=(TIGHT, second))
    ctx, raised = evaluate(p, cand)
    assert raised is not None and ctx.falsification is not None
    ev = ctx.falsification
    assert ev.value > 0 and ev.confirmed and ev.confirmed_value < 0       # search: holds; primary: violated
    assert [e["solver"] for e in ev.confirmations] == ["cvode", "rk4"]    # then the whole ensemble
    assert ev.confirmations[0]["holds"] is True and ctx.counters.confirmations == 2
    assert ctx.counters.simulations == 1                                  # confirmations are counted apart


def test_a_candidate_above_the_margin_is_not_checked(setup) -> None:
    problem, cand, formula, gap, _ = setup
    ctx, raised = evaluate(problem(formula, confirm_below=0.5 * gap), cand)
    assert raised is None and ctx.counters.confirmations == 0


def test_a_near_miss_that_the_primary_rejects_costs_one_confirmation(setup) -> None:
    problem, cand, formula, gap, spread = setup
    # move the threshold by the spread away from both: the search and the tight run both say "holds"
    head, op, c = formula.rsplit(" ", 2)
    c = float(c.rstrip(")"))
    moved = float(c - 2 * spread if op == ">" else c + 2 * spread)
    p = problem(f"{head} {op} {moved!r})", confirm_below=10 * spread,
                confirm_options=(TIGHT, SimulationOptions(solver="rk4", substeps=20)))
    assert 0 < p.evaluate(cand).value < 10 * spread and p.evaluate(cand, options=TIGHT).value > 0
    ctx, raised = evaluate(p, cand)
    assert raised is None and ctx.counters.confirmations == 1     # the primary only: it was not violated


def spec_text(fmu: str, margin: str) -> str:
    return f"""
fmu = "{fmu}"
horizon = 5.0
grid = 0.5
[inputs.u1]
range = [0.0, 1.0]
[requirements.r]
formula = "always (y1 < 10)"
[search]
method = "ur"
confirm_below = {margin}
"""


@pytest.mark.parametrize("value", ["-0.1", '"big"', "true", "inf"])
def test_a_bad_margin_in_a_spec_is_named(fmu_path, tmp_path, value) -> None:
    with pytest.raises(SpecError, match=r"confirm_below.*finite number >= 0"):
        load_spec_text(spec_text(fmu_path("LinearTest"), value), tmp_path / "s.toml")


def test_a_spec_margin_reaches_the_problem(fmu_path, tmp_path) -> None:
    spec = load_spec_text(spec_text(fmu_path("LinearTest"), "0.01"), tmp_path / "s.toml")
    assert spec.problem().confirm_below == 0.01
