"""The FMU adapter against closed-form truth, the paper's oracle values and finite differences."""

from __future__ import annotations

import json
from pathlib import Path

import control
import numpy as np
import pytest

from fmu_falsifier.errors import FmuError, SignalError
from fmu_falsifier.fmu import FmuSystem

ROOT = Path(__file__).resolve().parent.parent
SC_GRID = np.arange(3501) * 0.01


def sc_margin(trace) -> float:
    """min over t in [30, 35] of min(p - 87, 87.5 - p): the SC requirement's robustness by hand."""
    sel = trace.times >= 30 - 1e-9
    p = trace["p"][sel]
    return float(np.min(np.minimum(p - 87.0, 87.5 - p)))


@pytest.fixture(scope="module")
def sc(fmu_path):
    with FmuSystem(fmu_path("SteamCondenser")) as s:
        yield s


@pytest.fixture(scope="module")
def lin(fmu_path):
    with FmuSystem(fmu_path("LinearTest")) as s:
        yield s


def linear_matrices():
    model = json.loads((ROOT / "fmus" / "LinearTest" / "model.json").read_text())
    data = model["data"]
    lin = next(iter(data.values()))
    if isinstance(lin, str):
        lin = json.loads((ROOT / "fmus" / "LinearTest" / lin).read_text())
    return tuple(np.array(lin[k], dtype=float) for k in "ABCD")


@pytest.mark.parametrize("solver", ["rk4", "cvode"])
@pytest.mark.parametrize("fs, expected", [(4.00, 0.20633), (3.99, 0.24131), (4.01, 0.17133)])
def test_steam_condenser_oracle(sc, solver, fs, expected):
    tr = sc.simulate({"Fs": fs}, SC_GRID, solver=solver, rtol=1e-9, atol=1e-11)
    assert abs(sc_margin(tr) - expected) < 5e-4


def test_steam_condenser_square_wave_violates(sc):
    w = np.where(np.floor(SC_GRID / 2.15) % 2 == 0, 4.01, 3.99)
    tr = sc.simulate({"Fs": w}, SC_GRID, solver="cvode", rtol=1e-9, atol=1e-11)
    assert sc_margin(tr) < 0


def test_rk4_and_cvode_agree(sc):
    w = 4.0 + 0.01 * np.sin(SC_GRID)
    a = sc.simulate({"Fs": w}, SC_GRID)
    b = sc.simulate({"Fs": w}, SC_GRID, solver="cvode", rtol=1e-12, atol=1e-14)
    assert np.max(np.abs(a["p"] - b["p"])) < 1e-7


def test_reset_gives_identical_runs(sc):
    a = sc.simulate({"Fs": 4.005}, SC_GRID[:500])
    sc.simulate({"Fs": 3.99}, SC_GRID[:300])
    b = sc.simulate({"Fs": 4.005}, SC_GRID[:500])
    assert np.array_equal(a.outputs, b.outputs)


def test_linear_matches_control_zoh(lin):
    A, B, C, D = linear_matrices()
    t = np.arange(501) * 0.01
    rng = np.random.default_rng(1)
    u = rng.uniform(-1, 1, size=(B.shape[1], len(t)))
    tr = lin.simulate(dict(zip(lin.input_names, u, strict=True)), t, solver="cvode", rtol=1e-11, atol=1e-13)
    sysd = control.sample_system(control.ss(A, B, C, D), 0.01, method="zoh")
    x0 = [lin.start_value(x) for x in lin.state_names]
    ref = control.forced_response(sysd, T=t, U=u, X0=x0)
    assert np.max(np.abs(tr.outputs - ref.outputs)) < 1e-6
    tr4 = lin.simulate(dict(zip(lin.input_names, u, strict=True)), t)
    assert np.max(np.abs(tr4.outputs - ref.outputs)) < 1e-6


@pytest.mark.parametrize("method", ["directional", "fd"])
def test_linear_linearize_exact(lin, method):
    A, B, C, D = linear_matrices()
    t = np.arange(101) * 0.01
    tr = lin.simulate({}, t)
    L = lin.linearize(tr, times=[0.0, 0.5, 1.0], method=method)
    tol = 1e-9 if method == "directional" else 1e-7
    for k in range(3):
        for got, want in zip((L.A[k], L.B[k], L.C[k], L.D[k]), (A, B, C, D), strict=True):
            np.testing.assert_allclose(got, want, atol=tol, rtol=0)
    ss = L.to_statespace(1)
    assert ss.nstates == A.shape[0] and list(ss.input_labels) == list(lin.input_names)


def _compare_dd_fd(system, inputs, t, n_points):
    tr = system.simulate(inputs, t)
    # interior points: at t=0 the steam condenser's pressure sits on a lookup-table breakpoint,
    # a kink where one-sided (directional) and central differences rightly disagree
    at = t[np.linspace(0, len(t) - 1, n_points + 1).astype(int)[1:]]
    dd = system.linearize(tr, at, method="directional")
    fd = system.linearize(tr, at, method="fd")
    for M in ("A", "B", "C", "D"):
        a, b = getattr(dd, M), getattr(fd, M)
        scale = np.maximum(np.abs(a), max(1e-3 * np.abs(a).max(), 1e-12))
        assert np.max(np.abs(a - b) / scale) < 1e-5, M


def test_sc_directional_matches_fd(sc):
    _compare_dd_fd(sc, {"Fs": 4.0 + 0.01 * np.sin(0.7 * SC_GRID)}, SC_GRID, 24)


def test_fnn_directional_matches_fd(fmu_path):
    t = np.arange(3001) * 0.01
    with FmuSystem(fmu_path("FnnNonlinear")) as fnn:
        _compare_dd_fd(fnn, {"w": 0.05 * np.sin(t)}, t, 24)


def test_cross_check_runs_once(fmu_path):
    with FmuSystem(fmu_path("SteamCondenser")) as s:
        tr = s.simulate({"Fs": 4.0}, SC_GRID[:201])
        s.linearize(tr, [0.0, 1.0])
        assert s.cross_check["agree"] and s.cross_check["max_rel_difference"] < 1e-4


def test_variant_without_directional_derivatives_falls_back(fmu_path, sc):
    t = SC_GRID[:1001]
    u = {"Fs": 4.0 + 0.01 * np.cos(t)}
    ref = sc.linearize(sc.simulate(u, t), [1.0, 5.0, 10.0], method="directional")
    with FmuSystem(fmu_path("SteamCondenserNoDD")) as s:
        assert not s.capabilities.directional_derivatives
        L = s.linearize(s.simulate(u, t), [1.0, 5.0, 10.0])
        assert L.method == "fd"
        np.testing.assert_allclose(L.A, ref.A, rtol=1e-5, atol=1e-7 * np.abs(ref.A).max())
        with pytest.raises(FmuError, match="directional"):
            s.linearize(s.simulate(u, t), [1.0], method="directional")


def test_variant_without_fmu_state_simulates(fmu_path, sc):
    t = SC_GRID[:1001]
    with FmuSystem(fmu_path("SteamCondenserNoState")) as s:
        assert not s.capabilities.fmu_state
        np.testing.assert_array_equal(s.simulate({"Fs": 4.004}, t).outputs,
                                      sc.simulate({"Fs": 4.004}, t).outputs)


def test_cosimulation_only_variant(fmu_path, sc):
    t = SC_GRID
    with FmuSystem(fmu_path("SteamCondenserCS")) as s:
        assert s.interface == "cs"
        a = s.simulate({"Fs": 4.01}, t)
        b = sc.simulate({"Fs": 4.01}, t)
        assert np.max(np.abs(a["p"] - b["p"])) < 1e-6
        with pytest.raises(FmuError, match="co-simulation"):
            s.linearize(a, [1.0])


def test_input_errors_name_the_input(sc):
    with pytest.raises(SignalError, match="did you mean 'Fs'"):
        sc.simulate({"fs": 4.0}, SC_GRID[:10])
    with pytest.raises(SignalError, match="samples"):
        sc.simulate({"Fs": np.zeros(3)}, SC_GRID[:10])
    with pytest.raises(SignalError, match="NaN"):
        sc.simulate({"Fs": np.full(10, np.nan)}, SC_GRID[:10])


def test_instance_calls_the_functions_fmpy_bound(sc):
    """The hot calls go through fmpy's loaded library with the argument types fmpy declared."""
    sc.simulate({"Fs": 4.0}, np.arange(11) * 0.01)
    inst = sc.instance
    assert {"fmi2SetTime", "fmi2GetDerivatives", "fmi2GetDirectionalDerivative",
            "fmi2GetFMUstate", "fmi2SetFMUstate"} <= set(inst.functions)
    f = inst.functions["fmi2GetReal"]
    assert f.argtypes and f.restype is not None
    p = sc.variables["p"].value_reference
    assert inst.get_real([p])[0] == sc.simulate({"Fs": 4.0}, np.arange(11) * 0.01)["p"][-1]
