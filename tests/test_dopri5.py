"""``solver="dopri5"``: Dormand–Prince 5(4) with ode45's error control inside fixed pieces (Simulink's ode45).

Real FMUs from ``fmus/build``: the order of convergence on a smooth FMU, agreement with a tight
CVode across the bouncing ball's state events, through time and step events, and on Maglev's first
1.5 s; the tolerance binding (rejected steps) or not (none at 1 ms on Maglev); the one solver list
shared by specs, the CLI and the runtime; gradients refused with a clear error.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from cli_run import cli, one_error_line

from fmu_falsifier.errors import FalsifierError, SpecError
from fmu_falsifier.fmu import FmuSystem
from fmu_falsifier.fmu.system import SOLVERS
from fmu_falsifier.problem import SimulationOptions
from fmu_falsifier.spec import SOLVERS as SPEC_SOLVERS
from fmu_falsifier.spec import load_spec

TIGHT = dict(solver="cvode", rtol=1e-12, atol=1e-14)
LOOSE = dict(rtol=1e3, atol=1e3)   # the error control never binds: each piece is one step


@pytest.fixture(scope="module")
def build(shipped_fmus):
    return lambda name: shipped_fmus / f"{name}.fmu"


def maglev_grid(horizon: float) -> np.ndarray:
    return np.round(np.arange(int(round(horizon / 0.01)) + 1) * 0.01, 10)


def test_order_of_convergence_is_five_on_a_smooth_fmu(build):
    """LinearTest (3 states, no events), inputs held per 0.5 s interval: halving the piece divides
    the error by about 2^5."""
    with FmuSystem(build("LinearTest")) as system:
        t = np.linspace(0.0, 5.0, 11)
        u = {n: np.sin(t + i) for i, n in enumerate(system.input_names)}
        ref = system.simulate(u, t, solver="cvode", rtol=1e-13, atol=1e-15)
        errors = []
        for m in (4, 8, 16):
            tr = system.simulate(u, t, solver="dopri5", substeps=m, **LOOSE)
            assert tr.info["dopri5"]["rejected"] == 0 and tr.info["dopri5"]["accepted"] == 10 * m
            errors.append(float(np.abs(tr.states - ref.states).max()))
    orders = [math.log2(a / b) for a, b in zip(errors, errors[1:], strict=False)]
    assert all(4.6 < p < 6.0 for p in orders), (errors, orders)


def test_tight_tolerance_on_a_coarse_piece_rejects_steps_and_stays_accurate(build):
    """VanDerPol on a 0.5 s grid with one piece per interval: the error control cuts the piece."""
    with FmuSystem(build("VanDerPol")) as system:
        t = np.linspace(0.0, 5.0, 11)
        ref = system.simulate({}, t, **TIGHT)
        loose = system.simulate({}, t, solver="dopri5", **LOOSE)
        tight = system.simulate({}, t, solver="dopri5", rtol=1e-8, atol=1e-8)
    stats = tight.info["dopri5"]
    assert stats["rejected"] > 0 and stats["accepted"] > 10
    assert 0.0 < stats["max_error_ratio"] <= 1.0
    err_loose = np.abs(loose.states - ref.states).max()
    err_tight = np.abs(tight.states - ref.states).max()
    assert err_tight < 1e-6 and err_tight < err_loose / 100, (err_tight, err_loose)


def test_bouncing_ball_agrees_with_tight_cvode_across_bounces(build):
    with FmuSystem(build("BouncingBall")) as system:
        t = np.arange(301) * 0.01
        inputs = {"F": np.where((t >= 1.2) & (t < 1.5), 15.0, 0.0)}   # an upward push while flying
        ref = system.simulate(inputs, t, **TIGHT)
        tr = system.simulate(inputs, t, solver="dopri5", substeps=2, rtol=1e-10, atol=1e-12)
    assert len(tr.events) == len(ref.events) >= 4
    assert np.allclose(tr.events, ref.events, rtol=0, atol=1e-8), (tr.events, ref.events)
    assert {e.kind for e in tr.info["events"]} == {"state"}
    assert np.abs(tr.states - ref.states).max() < 1e-7
    assert tr.info["dopri5"]["max_error_ratio"] <= 1.0   # free flight is a parabola: 5th order is exact


@pytest.mark.parametrize("name,start", [("DiscreteController", {}), ("StepEvents", {"x": 0.005})])
def test_time_and_step_events_as_with_cvode(build, name, start):
    with FmuSystem(build(name)) as system:
        t = np.arange(401) * 0.01
        ref = system.simulate({}, t, start, **TIGHT)
        tr = system.simulate({}, t, start, solver="dopri5", rtol=1e-10, atol=1e-12)
    assert len(tr.events) == len(ref.events) > 0
    assert np.allclose(tr.events, ref.events, rtol=0, atol=1e-9)
    assert [e.kind for e in tr.info["events"]] == [e.kind for e in ref.info["events"]]
    assert np.abs(tr.outputs - ref.outputs).max() < 1e-6 * max(1.0, np.abs(ref.outputs).max())


def test_maglev_at_1ms_pieces_never_rejects_and_agrees_with_tight_cvode_early(build):
    """ode45's ARCH setting (1 ms sample hits, RelTol 1e-3, AbsTol 1e-6): the pieces, not the
    tolerance, bind; over the first 1.5 s (before the chaotic loop separates) Pos is CVode's."""
    with FmuSystem(build("Maglev")) as system:
        t = maglev_grid(40.0)
        tr = system.simulate({"Ref": np.ones(len(t))}, t, solver="dopri5", substeps=10, rtol=1e-3, atol=1e-6)
        early = t <= 1.5 + 1e-9
        ref = system.simulate({"Ref": np.ones(early.sum())}, t[early], **TIGHT)
    stats = tr.info["dopri5"]
    assert stats["rejected"] == 0 and stats["accepted"] == 10 * (len(t) - 1)
    assert stats["max_error_ratio"] < 1e-3, stats     # far from binding
    pos = system.output_names.index("Pos")
    assert np.abs(tr.outputs[pos, early] - ref.outputs[pos]).max() < 1e-6


def test_gradients_need_rk4(build):
    with FmuSystem(build("VanDerPol")) as system:
        t = np.linspace(0.0, 1.0, 11)
        with pytest.raises(FalsifierError, match="needs solver 'rk4'"):
            system.simulate({}, t, solver="dopri5", record_stages=True)
        tr = system.simulate({}, t, solver="dopri5")
        with pytest.raises(FalsifierError, match="needs solver 'rk4'"):
            system.linearize(tr, [0.5])


def test_stage_jacobians_are_refused_for_adaptive_solvers(build):
    """Only RK4 has stages: a CVode run asked for them used to hand back an unfilled buffer."""
    with FmuSystem(build("VanDerPol")) as system:
        t = np.linspace(0.0, 1.0, 11)
        with pytest.raises(FalsifierError, match="needs solver 'rk4': a 'cvode' run has no RK4 stages"):
            system.simulate({}, t, solver="cvode", record_stages=True)
        grid = system.simulate({}, t, solver="cvode", jacobians_at=[0, 5])   # grid Jacobians: still fine
        assert sorted(grid.info["jacobians"]) == [0, 5]


def test_co_simulation_ignores_the_solver(build):
    t = np.linspace(0.0, 1.0, 11)
    with FmuSystem(build("VanDerPolCS")) as cs:
        a, b = cs.simulate({}, t, solver="dopri5"), cs.simulate({}, t, solver="rk4")
    assert cs.interface == "cs" and "dopri5" not in a.info
    assert np.array_equal(a.outputs, b.outputs)


def test_one_solver_list_for_specs_and_runtime():
    assert SPEC_SOLVERS == SOLVERS == ("rk4", "cvode", "dopri5")


def _maglev_spec(tmp_path, build, body: str):
    p = tmp_path / "m.toml"
    p.write_text(f'name = "m"\nfmu = "{build("Maglev")}"\nhorizon = 2.0\ngrid = 0.01\n'
                 '[inputs.Ref]\nrange = [1.0, 3.0]\nnominal = 1.0\nparameterization = "hold"\ncontrol_points = 1\n'
                 '[requirements.r]\nformula = "always[1,2] (Pos < 10)"\n' + body, encoding="utf-8")
    return p


def test_spec_confirmation_with_dopri5_at_1ms_loads_and_runs(tmp_path, build):
    spec = load_spec(_maglev_spec(tmp_path, build, '[[confirmation]]\nsolver = "dopri5"\nstep = 0.001\n'
                                  'rtol = 1e-3\natol = 1e-6\n[simulation]\nsolver = "dopri5"\n'))
    problem = spec.problem()
    (setting,) = problem.confirmation_settings()
    assert setting == SimulationOptions(solver="dopri5", rtol=1e-3, atol=1e-6, step=0.001)
    assert problem.setting_document(setting) == {"solver": "dopri5", "rtol": 1e-3, "atol": 1e-6,
                                                 "step": pytest.approx(0.001)}
    trace = problem.simulate(problem.nominal(), setting)
    assert trace.info["dopri5"]["accepted"] == 10 * (len(problem.times) - 1)
    search = problem.simulate(problem.nominal())        # [simulation] solver = "dopri5": one piece per grid step
    assert search.info["solver"] == "dopri5" and search.info["dopri5"]["accepted"] >= len(problem.times) - 1
    with pytest.raises(FalsifierError, match="needs solver 'rk4'"):
        problem.simulate(problem.nominal(), linearize="stages")


def test_a_solver_the_runtime_lacks_is_refused_when_the_spec_loads(tmp_path, build):
    with pytest.raises(SpecError) as err:
        load_spec(_maglev_spec(tmp_path, build, '[simulation]\nsolver = "radau"\n'))
    text = str(err.value)
    assert "[simulation] solver" in text and "dopri5" in text and "\n" not in text.strip()


def test_cli_simulate_with_dopri5(build, tmp_path):
    out = tmp_path / "vdp.csv"
    proc = cli("simulate", build("VanDerPol"), "--stop", "1", "--grid", "0.1", "--solver", "dopri5",
               "--substeps", "4", "--rtol", "1e-6", "--atol", "1e-9", "--csv", out)
    assert proc.returncode == 0, proc.stderr
    rows = out.read_text().splitlines()
    assert rows[0] == "time,x0,x1" and len(rows) == 12
    with FmuSystem(build("VanDerPol")) as system:
        ref = system.simulate({}, np.linspace(0, 1, 11), **TIGHT)
    last = np.array([float(v) for v in rows[-1].split(",")[1:]])
    assert np.abs(last - ref.states[:, -1]).max() < 1e-6
    assert "invalid choice: 'radau'" in one_error_line(cli("simulate", build("VanDerPol"), "--stop", "1",
                                                           "--solver", "radau"))
