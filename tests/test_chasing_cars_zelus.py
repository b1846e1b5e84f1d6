"""The ChasingCarsZelus FMU (zlscheck's Zélus port of CC, cc_d.zls) through real fmpy and the harness.

Checked: the trajectories zlscheck itself recorded for its CC4 and CC5 counterexamples (its ARCH-COMP
2020 dumps), reproduced to the digits of its files by plain fmpy on the FMU, ME and CS, FMI 2.0 and
3.0; the same FMU against the numpy transcription of ``benchmarks/cc_zelus_port.py`` on a random
piecewise-constant input (to rounding); the port's zero first step and one-step-late switches; the
difference that makes zlscheck's CC5 anchor easier than the official model (the corner u1 = u2 = 1
violates CC5 on the port, not on ChasingCars); and the port's specs against the official ones,
which they must follow word for word from the inputs on.
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import pytest
import tomllib
from fmpy import simulate_fmu

from fmu_falsifier.stl import parse, robustness

ROOT = Path(__file__).resolve().parents[1]
OUTPUTS = [f"y{i}" for i in range(1, 6)]

#: zlscheck's CC4 and CC5 counterexamples (github.com/ismailbennani/zlscheck_arch20_counterexamples,
#: bench_results/cc/dump_cc4_online_UR_GD_Classic/dump_1_2fd46e.csv, dump_cc5_.../dump_0_4e1264.csv):
#: the input (time of the first step of a new value, throttle, brake) and rows (time, y1..y5) that
#: zlscheck recorded on its port
RECORDED = {
    "CC4": ([(0.0, 0.0402461, 0.51656), (10.01, 0.00437497, 0.518124), (15.01, 0.0825365, 0.513443),
             (20.01, 0.0, 0.519868), (25.01, 0.142802, 0.511189), (30.01, 0.0, 0.522352),
             (35.01, 0.192201, 0.507903), (40.01, 0.0, 0.526253), (45.01, 0.233236, 0.503806),
             (50.01, 0.0, 0.530978)],
            [(10.0, -0.628365, 10, 20, 30, 40), (50.0, -6.33992, 4.2862, 19.8515, 30, 40),
             (90.0, -7.15007, 4.2369, 19.9841, 29.8933, 40), (99.99, -7.15007, 4.8844, 16.021, 31.9406, 40)]),
    "CC5": ([(0.0, 0.638882, 0.982007), (60.01, 0.48642, 1.0), (70.01, 0.318383, 1.0), (90.01, 0.123194, 1.0)],
            [(10.0, -5.8369, 9.1999, 20, 30, 40), (50.0, -31.8604, -16.7277, -7.7037, 4.9213, 20.4595),
             (90.0, -49.9336, -36.5282, -23.9559, -15.3816, 0.4202),
             (99.99, -51.3615, -38.7441, -24.1869, -16.0456, -1.4793)]),
}


def table(pieces: list[tuple[float, float, float]]) -> np.ndarray:
    """fmpy's input table of piecewise-constant (start, u1, u2) pieces (a step: two rows at its time)."""
    rows = [pieces[0]]
    for (t, a, b), before in zip(pieces[1:], pieces, strict=False):
        rows += [(t, before[1], before[2]), (t, a, b)]
    rows.append((100.0, pieces[-1][1], pieces[-1][2]))
    return np.array(rows, dtype=[("time", float), ("u1", float), ("u2", float)])


def positions(fmu: Path, pieces: list[tuple[float, float, float]]) -> np.ndarray:
    r = simulate_fmu(str(fmu), stop_time=100.0, output_interval=0.01, input=table(pieces), output=OUTPUTS)
    assert len(r) == 10001
    return np.column_stack([r[y] for y in OUTPUTS])


@pytest.fixture(scope="module")
def fmus(tmp_path_factory) -> dict[str, Path]:
    """The port (ME + CS, CS only) and the official model (CS), FMI 2.0 and 3.0, built here with real gcc."""
    sys.path.insert(0, str(ROOT / "fmus"))
    try:
        from fmu_build.driver import build_all
    finally:
        sys.path.pop(0)
    out = tmp_path_factory.mktemp("chasing_cars_zelus")
    paths = build_all(out, ["ChasingCarsZelus", "ChasingCarsCS"], versions=("2", "3"))
    return {(f"fmi3/{p.stem}" if p.parent.name == "fmi3" else p.stem): p for p in paths}


@pytest.fixture(scope="module")
def port_module():
    sys.path.insert(0, str(ROOT / "benchmarks"))
    try:
        import cc_zelus_port
    finally:
        sys.path.pop(0)
    return cc_zelus_port


@pytest.mark.parametrize("name", ["ChasingCarsZelus", "ChasingCarsZelusCS", "fmi3/ChasingCarsZelus"])
@pytest.mark.parametrize("req", sorted(RECORDED))
def test_fmpy_reproduces_the_trajectory_zlscheck_recorded(fmus, name, req):
    pieces, rows = RECORDED[req]
    pos = positions(fmus[name], pieces)
    for t, *y in rows:
        # zlscheck's files print 6 significant digits: 5e-5 m at |y| ~ 50
        assert np.abs(pos[int(round(t / 0.01))] - y).max() < 6e-5, (t, pos[int(round(t / 0.01))], y)


def test_the_fmu_is_the_numpy_transcription_of_the_port(fmus, port_module):
    """A random 20-piece input: the FMU and ``benchmarks/cc_zelus_port.port`` agree to rounding."""
    rng = np.random.default_rng(7)
    pieces = [(5.0 * k, float(a), float(b)) for k, (a, b) in enumerate(rng.uniform(0, 1, (20, 2)))]
    pos = positions(fmus["ChasingCarsZelusCS"], pieces)
    times = np.round(np.arange(10001) * 0.01, 10)
    k = np.minimum((times / 5.0 + 1e-9).astype(int), 19)   # the piece in force at each sample (right limit)
    u1 = np.array([[pieces[i][1] for i in k]])
    u2 = np.array([[pieces[i][2] for i in k]])
    assert np.abs(pos - port_module.port(u1, u2)[0]).max() < 1e-9


def test_zero_first_step_then_euler(fmus):
    """Full throttle: the port holds every state over its first step (t = 0 to 0.01), then Euler at
    0.01 s: y1 at 0.02 is still 0 (v1 was 0 when the step from 0.01 began), v1(0.02) = -0.01."""
    pos = positions(fmus["ChasingCarsZelusCS"], [(0.0, 1.0, 0.0)])
    assert pos[0].tolist() == pos[1].tolist() == [0.0, 10.0, 20.0, 30.0, 40.0]
    assert pos[2, 0] == 0.0 and pos[3, 0] == pytest.approx(-1e-4, abs=1e-15)
    # y1(t_k) = -h^2 (k - 1)(k - 2) / 2 under Euler with a zero first step
    assert pos[1000, 0] == pytest.approx(-1e-4 * 999 * 998 / 2, rel=1e-12)


def test_cc5_corner_violates_on_the_port_and_holds_on_the_official_model(fmus):
    formula = parse(tomllib.loads((ROOT / "specs/arch/cars_i2.toml").read_text())["requirements"]["CC5"]["formula"])
    times = np.round(np.arange(10001) * 0.01, 10)
    values = {}
    for name in ("ChasingCarsZelusCS", "ChasingCarsCS"):
        pos = positions(fmus[name], [(0.0, 1.0, 1.0)])
        values[name] = robustness(formula, {y: pos[:, i] for i, y in enumerate(OUTPUTS)}, times=times).value
    assert values["ChasingCarsZelusCS"] == pytest.approx(-0.277, abs=1e-3)
    assert values["ChasingCarsCS"] == pytest.approx(0.550, abs=1e-3)


@pytest.mark.parametrize("instance", ["i1", "i2"])
def test_port_specs_follow_the_official_ones_word_for_word(instance):
    """The like-for-like rows search the port with the official spec's inputs, requirements, search and
    budget: only the head (FMU, simulation, confirmations) differs."""
    official = (ROOT / f"specs/arch/cars_{instance}.toml").read_text()
    port = (ROOT / f"specs/arch/cars_zelus_{instance}.toml").read_text()
    tail = official[official.index("[inputs.u1]"):]
    assert port.endswith(tail)
    data = tomllib.loads(port)
    assert data["fmu"].endswith("ChasingCarsZelus.fmu")
