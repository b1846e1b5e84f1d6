"""The samplers' input parameterization: θ ↦ (x0, w on the grid), S-TaLiRo semantics."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.interpolate import PchipInterpolator

from fmu_falsifier.parameterization import (
    PAPER_STEAM_CONDENSER,
    ControlPoints,
    Parameterization,
    ParameterizationError,
    Scheme,
    as_scheme,
    make_parameterization,
    parameter_differences,
)
from fmu_falsifier.signals import InitialSpace, InputRange, InputSpace

SC = InputSpace((InputRange("Fs", 3.99, 4.01, 4.0),), np.round(np.arange(3501) * 0.01, 10))


def space(n: int = 21, dt: float = 0.5, t0: float = 0.0) -> InputSpace:
    return InputSpace((InputRange("u", -1.0, 1.0, 0.0), InputRange("v", 0.0, 10.0)), t0 + np.arange(n) * dt)


def test_paper_protocol_dimension_and_bounds() -> None:
    par = Parameterization(SC, shapes=(PAPER_STEAM_CONDENSER,))
    assert par.dimension == 12 + 11
    assert np.allclose(par.lower[:12], 3.99) and np.allclose(par.upper[:12], 4.01)
    assert np.allclose(par.lower[12:], 0.0) and np.allclose(par.upper[12:], 35.0)
    assert par.names[0] == "Fs[0]" and par.names[12] == "Fs.t[1]"
    theta = par.sample(np.random.default_rng(0))
    cand = par.candidate(theta, origin="test")
    assert cand.w.shape == (1, 3501)
    assert np.array_equal(cand.params, theta) and cand.origin == "test"
    # a piecewise-constant signal with at most 12 levels, starting with the first control point
    assert len(np.unique(cand.w)) <= 12 and cand.w[0, 0] == theta[0]


def test_hold_fixed_times_are_equal_pieces_as_staliro() -> None:
    # horizon 10 s, 5 control points: pieces [0,2), [2,4), ..., [8,10]
    par = Parameterization(space(), shapes=(ControlPoints("hold", 5), ControlPoints("hold", 1)))
    theta = np.array([-1.0, -0.5, 0.0, 0.5, 1.0, 7.0])
    x0, w = par.signals(theta)
    assert x0.shape == (0,)
    t = space().times
    expected = np.array([-1.0, -0.5, 0.0, 0.5, 1.0])[np.minimum((t // 2).astype(int), 4)]
    assert np.array_equal(w[0], expected)
    assert np.all(w[1] == 7.0)


def test_hold_varying_times_first_point_at_zero_and_times_sorted() -> None:
    par = Parameterization(space(), shapes=(ControlPoints("hold", 3, varying_times=True),
                                            ControlPoints("hold", 1)))
    assert par.dimension == 3 + 1 + 2
    values = [0.1, 0.2, 0.3]
    a = par.signals(np.array([*values, 5.0, 6.0, 2.5]))[1]
    b = par.signals(np.array([*values, 5.0, 2.5, 6.0]))[1]   # same times in another order
    assert np.array_equal(a, b)
    t = space().times
    assert np.array_equal(a[0], np.where(t < 2.5, 0.1, np.where(t < 6.0, 0.2, 0.3)))


def test_grid_start_offset_uses_relative_times() -> None:
    par = Parameterization(space(t0=100.0), shapes=(ControlPoints("hold", 2), ControlPoints("grid")))
    theta = np.concatenate(([-1.0, 1.0], np.linspace(0, 10, 21)))
    _, w = par.signals(theta)
    assert np.array_equal(w[0], np.where(np.arange(21) < 10, -1.0, 1.0))
    assert np.array_equal(w[1], np.linspace(0, 10, 21))   # grid: θ is the signal itself


def test_linear_and_pchip_interpolate_through_the_control_points() -> None:
    sp = space()
    lin = Parameterization(sp, shapes=(ControlPoints("linear", 3),
                                       ControlPoints("pchip", 4, varying_times=True)))
    assert lin.dimension == 3 + 4 + 2          # pchip: 2 interior times searched
    theta = np.array([-1.0, 1.0, 0.0, 0.0, 10.0, 2.0, 8.0, 7.0, 2.0])
    _, w = lin.signals(theta)
    t = sp.times
    assert np.allclose(w[0], np.interp(t, [0, 5, 10], [-1, 1, 0]))
    ref = PchipInterpolator([0.0, 2.0, 7.0, 10.0], [0.0, 10.0, 2.0, 8.0])(t)
    assert np.allclose(w[1], ref)


def test_coinciding_times_do_not_break_interpolation() -> None:
    par = Parameterization(space(), shapes=(ControlPoints("pchip", 4, varying_times=True),
                                            ControlPoints("linear", 2)))
    _, w = par.signals(np.array([0.0, 1.0, -1.0, 0.5, 0.0, 10.0, 4.0, 4.0]))
    assert np.all(np.isfinite(w))


def test_min_step_keeps_times_apart() -> None:
    shape = ControlPoints("hold", 4, varying_times=True, min_step=2.0)
    par = Parameterization(space(), shapes=(shape, ControlPoints("hold", 1)))
    assert np.allclose(par.upper[-3:], 10.0 - 3 * 2.0)
    rng = np.random.default_rng(3)
    for _ in range(50):
        theta = par.sample(rng)
        times = par.split(theta)[2][0]
        assert times[0] == 0.0 and np.all(np.diff(times) >= 2.0 - 1e-12) and times[-1] <= 10.0
    with pytest.raises(ParameterizationError, match="do not fit"):
        Parameterization(space(), shapes=(ControlPoints("hold", 6, True, 2.5), ControlPoints("hold", 1)))


def test_initial_box_comes_first_and_is_respected() -> None:
    init = InitialSpace((InputRange("x1", 0.0, 1.0), InputRange("x2", -5.0, 5.0, 2.0)))
    par = Parameterization(space(), init, (ControlPoints("hold", 2), ControlPoints("hold", 2)))
    assert par.dimension == 2 + 4
    assert par.names[:2] == ("x0:x1", "x0:x2")
    assert np.allclose(par.nominal()[:2], [0.5, 2.0])
    x0, _ = par.signals(np.array([2.0, -9.0, 0, 0, 0, 0]))   # outside the box: clipped
    assert np.array_equal(x0, [1.0, -5.0])


@settings(max_examples=60, deadline=None)
@given(kind=st.sampled_from(["hold", "linear", "pchip"]), count=st.integers(2, 8), varying=st.booleans(),
       seed=st.integers(0, 2**31))
def test_any_theta_in_the_box_gives_signals_in_the_box(kind: str, count: int, varying: bool,
                                                        seed: int) -> None:
    sp = space(n=41, dt=0.25)
    par = Parameterization(sp, InitialSpace((InputRange("x", -2.0, 2.0),)),
                           (ControlPoints(kind, count, varying), ControlPoints("pchip", 3)))
    rng = np.random.default_rng(seed)
    theta = par.sample(rng)
    assert theta.shape == (par.dimension,)
    assert np.all(theta >= par.lower) and np.all(theta <= par.upper)
    x0, w = par.signals(theta)
    assert w.shape == sp.shape
    assert np.all(w >= sp.lower[:, None]) and np.all(w <= sp.upper[:, None])
    assert -2.0 <= x0[0] <= 2.0
    assert np.allclose(par.from_unit(par.to_unit(theta)), theta)


def test_errors_are_clear() -> None:
    with pytest.raises(ParameterizationError, match="unknown interpolation 'spline'"):
        ControlPoints("spline", 3)
    with pytest.raises(ParameterizationError, match="at least 2"):
        ControlPoints("linear", 1)
    with pytest.raises(ParameterizationError, match="grid has only 21"):
        Parameterization(space(), shapes=(ControlPoints("hold", 30), ControlPoints("hold", 1)))
    par = Parameterization(space(), shapes=(ControlPoints("hold", 2), ControlPoints("hold", 2)))
    with pytest.raises(ParameterizationError, match="expected 4"):
        par.signals(np.zeros(3))


def test_builders_from_mappings() -> None:
    scheme = make_parameterization(
        [{"name": "u", "kind": "linear", "control_points": 4, "varying_times": True, "min_step": None},
         {"name": "v", "kind": "grid", "control_points": None, "varying_times": False, "min_step": None}],
        space())
    assert scheme.shape_of("u") == ControlPoints("linear", 4, True)
    assert scheme.shape_of("v").kind == "grid"
    s2 = as_scheme({"kind": "pconst", "control_points": 5, "varying_cp_times": True})
    assert isinstance(s2, Scheme) and s2.default == ControlPoints("hold", 5, True)
    with pytest.raises(ParameterizationError, match="unknown parameterization key"):
        as_scheme({"kind": "hold", "points": 3})


def test_parameter_differences_of_a_hold_value_are_its_piece() -> None:
    """∂w/∂θ of a held control-point value: one on its piece, zero elsewhere; zero-width boxes skipped."""
    par = Parameterization(space(), shapes=(ControlPoints("hold", 5), ControlPoints("hold", 1)))
    theta = np.array([-1.0, -0.5, 0.0, 0.5, 1.0, 7.0])
    diffs = {m: (dx, dw, d) for m, dx, dw, d in parameter_differences(par, theta)}
    assert sorted(diffs) == [0, 1, 2, 3, 4, 5]
    t = space().times
    dx, dw, d = diffs[2]                        # the value held on [4, 6)
    assert dx.shape == (0,) and d == pytest.approx(2e-6 * 2.0)   # 1e-6 of the width 2, both sides
    np.testing.assert_allclose(dw[0] / d, ((t >= 4) & (t < 6)).astype(float), atol=1e-9)
    assert not dw[1].any()
    dx, dw, d = diffs[0]                        # the value at -1 sits on its lower bound: one-sided
    assert d == pytest.approx(1e-6 * 2.0)
    flat = Parameterization(InputSpace((InputRange("u", 1.0, 1.0),), np.arange(5.0)),
                            shapes=(ControlPoints("hold", 1),))
    assert parameter_differences(flat, flat.nominal()) == []


def test_corner_samples_put_values_at_their_bounds_and_leave_times_free() -> None:
    initial = InitialSpace((InputRange("x", -2.0, 2.0, 0.0),))
    par = Parameterization(SC, initial, shapes=(PAPER_STEAM_CONDENSER,))
    rng = np.random.default_rng(3)
    thetas = np.array([par.sample(rng, corners=1.0) for _ in range(200)])
    values = par.value_mask
    assert values.sum() == 1 + 12 and not values[1 + 12:].any()         # x0 and the 12 levels, not the times
    lo, hi = par.lower[values], par.upper[values]
    at = (thetas[:, values] == lo) | (thetas[:, values] == hi)
    assert at.all()                                                      # every value is at a bound
    assert 0.35 < (thetas[:, values] == hi).mean() < 0.65                # both bounds, even odds
    times = thetas[:, ~values]
    assert ((times > par.lower[~values]) & (times < par.upper[~values])).all()   # times stay uniform
    half = np.array([par.sample(rng, corners=0.5) for _ in range(400)])[:, values]
    share = ((half == lo) | (half == hi)).mean()
    assert 0.42 < share < 0.58                                           # about half the values at a bound
    assert not ((par.sample(rng)[values] == lo) | (par.sample(rng)[values] == hi)).any()


def test_uniform_random_refuses_a_corner_probability_outside_0_1() -> None:
    from fmu_falsifier.search.registry import StrategyError, make_strategy

    assert make_strategy("ur", corners=1.0).sampler.corners == 1.0
    with pytest.raises(StrategyError, match="corners must be a probability"):
        make_strategy("ur", corners=1.5)


def test_alternating_corner_samples_are_a_random_phase_square_wave_near_the_bounds() -> None:
    par = Parameterization(SC, shapes=(PAPER_STEAM_CONDENSER,))
    rng = np.random.default_rng(5)
    lo, hi = 3.99, 4.01
    phases = set()
    for _ in range(100):
        theta = par.sample(rng, corners=1.0, spread=0.1, alternate=True)
        levels = theta[:12]
        high = levels > 4.0
        assert (high[1:] != high[:-1]).all()                        # the ends in turn
        phases.add(bool(high[0]))
        assert (levels[high] >= hi - 0.1 * (hi - lo)).all() and (levels[high] <= hi).all()
        assert (levels[~high] <= lo + 0.1 * (hi - lo)).all() and (levels[~high] >= lo).all()
        assert len(np.unique(levels)) == 12                         # each switch lands somewhere new
    assert phases == {True, False}                                  # a random first end


def test_corner_options_are_checked() -> None:
    from fmu_falsifier.search.registry import StrategyError, make_strategy

    with pytest.raises(StrategyError, match="spread must be"):
        make_strategy("ur", corners=1.0, spread=2.0)
    with pytest.raises(StrategyError, match="need corners > 0"):
        make_strategy("ur", alternate=True)


def test_constant_corners_are_every_bound_combination_once_or_a_random_subset() -> None:
    initial = InitialSpace((InputRange("x", -2.0, 2.0, 0.0),))
    par = Parameterization(SC, initial, shapes=(PAPER_STEAM_CONDENSER,))
    corners = par.constant_corners(np.random.default_rng(0))
    assert len(corners) == 4                                   # x0 and Fs, each at one of two bounds
    keys = set()
    for theta in corners:
        x0, (levels,), _ = par.split(theta)
        assert x0[0] in (-2.0, 2.0) and len(set(levels)) == 1 and levels[0] in (3.99, 4.01)
        keys.add((x0[0], levels[0]))
        assert par.contains(par.candidate(theta))             # a member of the class
    assert len(keys) == 4
    few = par.constant_corners(np.random.default_rng(1), limit=3)
    assert len({tuple(t[:2]) for t in few}) == 3              # distinct, at most the limit


def test_constant_corners_of_many_start_values_are_distinct_random_ones() -> None:
    """100 start values: 2**100 corners, beyond any integer draw; 64 distinct ones at random."""
    initial = InitialSpace(tuple(InputRange(f"x{i}", -1.0, 1.0, 0.0) for i in range(100)))
    par = Parameterization(SC, initial, shapes=(PAPER_STEAM_CONDENSER,))
    corners = par.constant_corners(np.random.default_rng(2))
    assert len(corners) == 64 and len({t[:101].tobytes() for t in corners}) == 64
    assert all(set(np.abs(t[:100])) == {1.0} for t in corners)
