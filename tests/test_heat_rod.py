"""The heat-rod test FMUs (fmus/HeatRod*, issue 15): generated sources up to date, fast build, FMI 2.0
conformance, the true ModelStructure, agreement with fmpy, exact directional derivatives, the
column colouring, the equilibrium start, the stiffness of the explicit step and the requirement of
specs/heat_rod_10.toml (gray-box search falsifies it, uniform random sampling does not)."""

from __future__ import annotations

import importlib.util
import shutil
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

fmpy = pytest.importorskip("fmpy")
from fmpy import read_model_description, simulate_fmu  # noqa: E402
from fmpy.validation import validate_fmu  # noqa: E402

from fmu_falsifier import Budget, FmuSystem, Problem, falsify, load_spec  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
GENERATOR = ROOT / "fmus" / "HeatRod" / "generate.py"
SIZES = (10, 100, 1000)
GRID = np.round(np.arange(3501) * 0.01, 10)
RK4_STABILITY_LIMIT = 2.785  # the real-axis stability interval of classical RK4 is [-2.785, 0]


def _load(path: Path, name: str):
    spec = importlib.util.spec_from_file_location(name, path)
    mod = importlib.util.module_from_spec(spec)
    sys.modules.setdefault(name, mod)
    spec.loader.exec_module(mod)
    return sys.modules[name]


@pytest.fixture(scope="module")
def generator():
    return _load(GENERATOR, "heat_rod_generate")


@pytest.fixture(scope="module")
def rods(tmp_path_factory) -> dict[int, Path]:
    """The three heat-rod FMUs, built from source; HeatRod1000 alone is timed."""
    if shutil.which("gcc") is None:
        pytest.skip("gcc not available")
    build = _load(ROOT / "fmus" / "build.py", "fmus_build")
    out = tmp_path_factory.mktemp("heat_rod")
    t0 = time.perf_counter()
    build.build_all(out, ["HeatRod1000"])
    seconds = time.perf_counter() - t0
    assert seconds < 30.0, f"building HeatRod1000 took {seconds:.1f} s"
    build.build_all(out, ["HeatRod10", "HeatRod100"])
    return {n: out / f"HeatRod{n}.fmu" for n in SIZES}


def _square_wave(t: np.ndarray, period: float = 1.1, start: float = 2.0) -> np.ndarray:
    """Coolant at 20 degC, then swinging between 10 and 30 degC: the loop's ringing period."""
    w = np.where(np.sin(2 * np.pi * (t - start) / period) >= 0, 30.0, 10.0)
    return np.where(t < start, 20.0, w)


def test_generated_sources_are_up_to_date():
    r = subprocess.run([sys.executable, str(GENERATOR), "--check"], capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr


def test_controller_imitates_the_saturated_p_law(generator):
    import json

    net = json.loads(generator.CONTROLLER_FILE.read_text())
    e = np.linspace(-generator.E_SCALE, generator.E_SCALE, generator.FIT_POINTS)
    err = np.abs(generator.controller(net, e) - generator.imitated_law(e))
    assert err.max() < 0.03 * generator.U_MAX
    assert err.max() == pytest.approx(net["fit"]["max_abs_error"], rel=1e-9)
    assert net["fit"]["gain_at_zero"] == pytest.approx(generator.KP, rel=0.05)


@pytest.mark.parametrize("n", SIZES)
def test_validates_in_fmpy(rods, n):
    assert validate_fmu(str(rods[n])) == []


@pytest.mark.parametrize("n", SIZES)
def test_model_structure_lists_the_true_dependencies(rods, n, generator):
    md = read_model_description(str(rods[n]))
    s = generator.SENSOR_CELL
    assert len(md.derivatives) == n
    for i, d in enumerate(md.derivatives, start=1):
        expect = {f"T{j}" for j in (i - 1, i, i + 1) if 1 <= j <= n} | {"T_c"}
        if i == 1:
            expect.add(f"T{s}")
        assert d.variable.name == f"der(T{i})"
        assert {v.name for v in d.dependencies} == expect, d.variable.name
    assert {o.variable.name: [v.name for v in o.dependencies] for o in md.outputs} == \
        {"T_sensor": [f"T{s}"], "P_heater": [f"T{s}"]}


@pytest.mark.parametrize("n", SIZES)
def test_colouring_finds_three_colours_and_the_input_column(rods, n):
    system = FmuSystem(rods[n])
    groups = system.coloring.groups
    assert len(groups) == 4
    states = sorted(j for g in groups[:3] for j in g)
    assert states == list(range(n))          # three colours cover every state column ...
    assert groups[3] == [n]                  # ... and the coolant temperature needs its own
    system.close()


@pytest.mark.parametrize("n", [10, 100])
def test_simulation_agrees_with_fmpy(rods, n):
    w = _square_wave(GRID)
    system = FmuSystem(rods[n])
    ours = system.simulate({"T_c": w}, GRID)
    # fmpy reads a repeated time as a step: hold each grid sample until the next grid point
    t_in = np.repeat(GRID, 2)[1:]
    w_in = np.repeat(w, 2)[:-1]
    signals = np.array(list(zip(t_in, w_in, strict=True)), dtype=[("time", float), ("T_c", float)])
    ref = simulate_fmu(str(rods[n]), stop_time=35.0, output_interval=0.01, input=signals,
                       relative_tolerance=1e-10, output=["T_sensor", "P_heater"])
    for name in ("T_sensor", "P_heater"):
        theirs = np.interp(GRID, ref["time"], ref[name])
        mine = ours.outputs[ours.output_names.index(name)]
        scale = 1.0 if name == "T_sensor" else 80.0      # K, and K/s per K of sensor error
        assert np.abs(mine - theirs).max() < 1e-5 * scale, name   # measured: 6e-7 K, 5e-5 K/s
    # the ringing is real: the square wave moves the sensor by about a kelvin
    assert np.abs(ours.outputs[0] - 100.0).max() > 0.5
    system.close()


@pytest.mark.parametrize("n", [10, 100])
def test_directional_derivatives_match_differences(rods, n):
    system = FmuSystem(rods[n])
    dense = FmuSystem(rods[n], sparse_jacobians=False)
    trace = system.simulate({"T_c": _square_wave(GRID)}, GRID)
    at = [3.0, 17.5, 34.0]
    coloured = system.linearize(trace, times=at, method="directional")
    one_by_one = dense.linearize(trace, times=at, method="directional")
    differences = system.linearize(trace, times=at, method="fd")
    for k in range(len(at)):
        blocks = [np.block([[lin.A[k], lin.B[k]], [lin.C[k], lin.D[k]]])
                  for lin in (coloured, one_by_one, differences)]
        assert np.allclose(blocks[0], blocks[1], rtol=1e-13, atol=0.0)
        assert np.allclose(blocks[0], blocks[2], rtol=1e-6, atol=1e-6)
    system.close()
    dense.close()


@pytest.mark.parametrize("n", SIZES)
def test_starts_at_rest_on_the_set_point_and_the_explicit_step_is_stable(rods, n):
    system = FmuSystem(rods[n])
    trace = system.simulate({}, GRID)
    assert np.abs(trace.outputs[0] - 100.0).max() < 1e-9
    assert np.abs(trace.states - trace.states[:, :1]).max() < 1e-9
    short = system.simulate({}, GRID[:3])
    A = system.linearize(short, times=[0.0], method="directional").A[0]
    eig = np.linalg.eigvals(A)
    assert eig.real.max() < 0                                   # the closed loop is stable
    assert np.abs(eig).max() * 0.01 < 0.3 * RK4_STABILITY_LIMIT  # RK4 at 0.01 s, whatever n
    system.close()


def test_heater_power_is_the_network_of_the_data_file(rods, generator):
    import json

    net = json.loads(generator.CONTROLLER_FILE.read_text())
    md = read_model_description(str(rods[10]))
    p_ff = float(next(v.start for v in md.modelVariables if v.name == "p_ff"))
    system = FmuSystem(rods[10])
    trace = system.simulate({"T_c": _square_wave(GRID)}, GRID)
    ts, power = trace.outputs
    expect = p_ff + generator.controller(net, generator.T_SET - ts)
    assert np.abs(power - expect).max() < 1e-9
    system.close()


def test_gray_box_falsifies_what_uniform_random_sampling_misses(rods):
    spec = load_spec(ROOT / "specs" / "heat_rod_10.toml")
    req = spec.requirement()
    problem = Problem(FmuSystem(rods[10]), req.requirement(), spec.input_space(), options=spec.simulation,
                      confirm_options=spec.confirmation)
    gd = falsify(problem, search=spec.strategy("vertex+gd"), budget=Budget(max_simulations=20), seed=0)
    assert gd.falsified and gd.simulations <= 10
    ur = falsify(problem, search=spec.strategy("ur"), budget=Budget(max_simulations=30), seed=0)
    assert not ur.falsified and ur.robustness > 0.1
    problem.system.close()
