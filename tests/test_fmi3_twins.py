"""Our C test FMUs as FMI 3.0 twins (fmus/build/fmi3/<Name>.fmu, ME + CS, with fmi3GetAdjointDerivative)
through the same harness as their FMI 2.0 builds: the same numbers, and the adjoint gradient storage.

The twins are built by fmus/build.py into ``fmus/build/fmi3`` (next to the FMI 2.0 builds); until
that build is there, ``FMU_FALSIFIER_FMI3_BUILD`` names such a folder (its parent holds the FMI 2.0
builds of the same sources). Without either the module is skipped.
"""

from __future__ import annotations

import json
import os
from pathlib import Path

import numpy as np
import pytest
from cli_run import cli

from fmu_falsifier.errors import FmuError
from fmu_falsifier.fmu import FmuSystem
from fmu_falsifier.gradients.adjoint import gradient
from fmu_falsifier.stl import parse, robustness

ROOT = Path(__file__).resolve().parent.parent
FOUND = [p for p in (ROOT / "fmus" / "build" / "fmi3", Path(os.environ.get("FMU_FALSIFIER_FMI3_BUILD", "/nonexistent")))
         if (p / "LinearTest.fmu").exists()]
pytestmark = pytest.mark.skipif(not FOUND, reason="no FMI 3.0 twins built (fmus/build/fmi3, or set "
                                "FMU_FALSIFIER_FMI3_BUILD)")
TWINS = FOUND[0] if FOUND else Path()


def pair(name: str) -> tuple[Path, Path]:
    """The FMI 3.0 twin and the FMI 2.0 build of ``name`` (same sources)."""
    return TWINS / f"{name}.fmu", TWINS.parent / f"{name}.fmu"


def inputs_for(s: FmuSystem, times: np.ndarray) -> dict[str, np.ndarray]:
    """A varying signal on every Float64 continuous input (the others keep their start values)."""
    return {u: (s.variables[u].start or 0.0) + 0.2 * np.sin(3 * times) for u in s.input_names
            if s.variables[u].type == "Real" and s.variables[u].variability == "continuous"}


@pytest.mark.parametrize("name", ["LinearTest", "SteamCondenser", "BouncingBall", "DiscreteController",
                                  "StepEvents", "Terminator", "Thermostat", "HeatRod10", "SampledTest"])
def test_the_fmi3_twin_simulates_bit_for_bit_like_the_fmi2_build(name):
    """RK4 and CVode runs of the harness: identical traces, events and terminations, FMI 2.0 or 3.0."""
    f3, f2 = pair(name)
    with FmuSystem(f3) as s3, FmuSystem(f2) as s2:
        assert s3.fmi_version == "3.0" and s2.fmi_version == "2.0"
        assert (s3.state_names, s3.input_names, s3.output_names) == (s2.state_names, s2.input_names, s2.output_names)
        times = np.linspace(0, 3.0, 301)
        u = inputs_for(s2, times)
        for solver in ("rk4", "cvode"):
            a, b = s3.simulate(u, times, solver=solver, substeps=2), s2.simulate(u, times, solver=solver, substeps=2)
            assert a.events == b.events and a.termination == (None if b.termination is None else
                                                              b.termination.replace("fmi2", "fmi3"))
            for o in s2.output_names:
                assert np.array_equal(a[o], b[o]), (solver, o)


@pytest.mark.parametrize("name", ["LinearTest", "SteamCondenser", "DiscreteController", "Terminator", "HeatRod10"])
def test_the_fmi3_twin_co_simulates_like_the_fmi2_build(name):
    f3, f2 = pair(name)
    with FmuSystem(f3, interface="cs") as s3, FmuSystem(f2, interface="cs") as s2:
        times = np.linspace(0, 3.0, 151)
        u = inputs_for(s2, times)
        a, b = s3.simulate(u, times), s2.simulate(u, times)
        assert (a.termination is None) == (b.termination is None)
        for o in s2.output_names:
            assert np.array_equal(a[o], b[o]), o


@pytest.mark.parametrize("name", ["LinearTest", "SteamCondenser", "DiscreteController", "HeatRod10"])
def test_directional_derivatives_of_the_twins_agree(name):
    """fmi3GetDirectionalDerivative (its nSeed/nSensitivity added by the protocol) = fmi2's, entry by entry."""
    f3, f2 = pair(name)
    with FmuSystem(f3) as s3, FmuSystem(f2) as s2:
        assert s3.capabilities.directional_derivatives and s3.capabilities.adjoint_derivatives
        times = np.linspace(0, 1.0, 101)
        u = inputs_for(s2, times)
        a = s3.linearize(s3.simulate(u, times), times=[0.5], method="directional")
        b = s2.linearize(s2.simulate(u, times), times=[0.5], method="directional")
        for m in "ABCD":
            assert np.array_equal(getattr(a, m), getattr(b, m)), m


@pytest.mark.parametrize("name", ["SteamCondenser", "HeatRod10", "Maglev", "BouncingBall", "Terminator"])
def test_fmi3_runs_agree_with_fmpy(name):
    """Model exchange (CVode at 1e-10) and co-simulation against fmpy.simulate_fmu on the grid."""
    from fmpy import simulate_fmu

    f3, _ = pair(name)
    times = np.linspace(0, 1.0, 101)
    for iface, fmi_type in (("me", "ModelExchange"), ("cs", "CoSimulation")):
        with FmuSystem(f3, interface=iface) as s:
            tr = s.simulate({}, times, solver="cvode" if iface == "me" else "rk4", rtol=1e-10, atol=1e-12)
            outs = [o for o in s.output_names[: s.structure.n_fmu_outputs] if s.variables[o].type == "Real"]
        r = simulate_fmu(str(f3), fmi_type=fmi_type, stop_time=1.0, output_interval=0.01, relative_tolerance=1e-10,
                         output=outs)
        kept = len(tr.times)
        rows = [int(np.flatnonzero(np.abs(r["time"] - t) < 1e-9)[-1]) for t in times[:kept]]
        for o in outs:
            b = np.asarray(r[o], float)[rows]
            assert np.all(np.abs(tr[o] - b) <= 1e-6 * np.abs(b) + 1e-7), (iface, o)


# -- the adjoint gradient storage ---------------------------------------------------------------

@pytest.mark.parametrize("name,formula", [("LinearTest", "always[2,3] (y1 <= 10)"),
                                          ("HeatRod10", "always[2,3] (T_sensor <= 300)")])
def test_the_adjoint_storage_gives_the_dense_gradient_without_jacobians(name, formula):
    f3, _ = pair(name)
    req = parse(formula)
    with FmuSystem(f3) as s:
        times = np.linspace(0, 3.0, 301)
        u = inputs_for(s, times)
        dense = s.simulate(u, times, record_stages=True, gradient_storage="dense")
        adj = s.simulate(u, times, record_stages=True)          # auto: the FMU provides adjoint derivatives
        assert adj.info["gradient_storage"] == "adjoint" and adj.info["jacobian_method"] == "adjoint"
        nx, nu = len(s.state_names), len(s.input_names)
        # each stage's point and the index of its FMU-state snapshot (the FMU can get and set its state)
        assert adj.stages.jac.shape[-1] == 2 + nx + nu < dense.stages.jac.shape[-2] * dense.stages.jac.shape[-1]
        rob = robustness(req, dense)
        assert rob.critical_index > 0
        gd = gradient(dense, rob, mode="discrete")
        s.simulate(u, times, start={"x1": 0.3} if name == "LinearTest" else {})   # another run in between
        ga = gradient(adj, robustness(req, adj), mode="discrete")
        assert ga.storage == "adjoint" and np.abs(gd.dw).max() > 0
        assert np.max(np.abs(ga.dw - gd.dw)) <= 1e-12 * np.abs(gd.dw).max()
        # one call per stage (4 per substep per grid step before t*), plus the critical output's row of
        # [C, D] at t* (no grid Jacobian is taken during the run)
        assert adj.stages.adjoint.calls == 4 * rob.critical_index + 1
        assert not adj.info["jacobians"]


def test_the_adjoint_storage_falls_back_after_a_run_with_events_without_fmu_state():
    """Runs with events keep the adjoint storage where the FMU can get and set its state (snapshots,
    tests/test_adjoint_events.py); without FMU state they fall back to stage Jacobians, saying why."""
    times = np.linspace(0, 3.0, 301)
    with FmuSystem(pair("SteamCondenserNoState")[0]) as s:
        tr = s.simulate({}, times, record_stages=True)
        assert tr.events and tr.info["gradient_storage"] == "dense" and "FMU state" in s.adjoint_failure
        with pytest.raises(FmuError, match="gradient storage 'adjoint' is not possible: a run with events"):
            s.simulate({}, times, record_stages=True, gradient_storage="adjoint")
    with FmuSystem(pair("BouncingBallNoState")[0]) as s:
        with pytest.raises(FmuError, match="not possible: the FMU has 2 event indicator.*FMU state"):
            s.simulate({}, times, record_stages=True, gradient_storage="adjoint")


def test_a_gradient_run_on_an_fmi3_twin_names_the_adjoint_storage(tmp_path):
    spec = tmp_path / "lin3.toml"
    spec.write_text(f'name = "lin3"\nfmu = "{pair("LinearTest")[0]}"\nhorizon = 3.0\ngrid = 0.01\n'
                    '[inputs.u1]\nrange = [-1.0, 1.0]\n[inputs.u2]\nrange = [-1.0, 1.0]\n'
                    '[requirements.r]\nformula = "always[2,3] (y1 <= 1.3)"\n[search]\nmethod = "gd"\n'
                    '[budget]\nmax_simulations = 30\n', encoding="utf-8")
    proc = cli("run", spec, "--json")
    assert proc.returncode == 0, proc.stderr
    doc = json.loads(proc.stdout)
    # the margin's run (every step matrix read) keeps dense Jacobians and is the search's first;
    # the search's own gradients after it run on the adjoint's stage points
    assert doc["gradient_storage"] == "dense+adjoint", doc.get("gradient_storage")


def test_gradcheck_on_an_fmi3_twin_names_the_adjoint_derivatives(tmp_path):
    spec = tmp_path / "lin3.toml"
    spec.write_text(f'name = "lin3"\nfmu = "{pair("LinearTest")[0]}"\nhorizon = 3.0\ngrid = 0.01\n'
                    '[inputs.u1]\nrange = [-1.0, 1.0]\n[inputs.u2]\nrange = [-1.0, 1.0]\n'
                    '[requirements.r]\nformula = "always[2,3] (y1 <= 1.3)"\n[search]\nmethod = "gd"\n',
                    encoding="utf-8")
    proc = cli("gradcheck", spec, "--json")
    assert proc.returncode == 0, proc.stderr
    check = json.loads(proc.stdout)["checks"][0]
    assert check["ok"] and check["options"]["linearization"] == {"jacobians": "adjoint", "storage": "adjoint"}
    text = cli("gradcheck", spec)
    assert "Jacobians adjoint (storage adjoint)" in text.stdout


def test_impulse_gradient_of_an_fmi3_co_simulation_twin(tmp_path):
    """CS: the impulse responses resumed from FMU states (fmi3GetFMUState/fmi3SetFMUState, fmi3DoStep)."""
    spec = tmp_path / "sc3cs.toml"
    text = (ROOT / "specs" / "steam_condenser.toml").read_text(encoding="utf-8")
    spec.write_text(text.replace('fmu = "../fmus/build/SteamCondenser.fmu"',
                                 f'fmu = "{pair("SteamCondenserCS")[0]}"'), encoding="utf-8")
    proc = cli("gradcheck", spec, "--json")
    assert proc.returncode == 0, proc.stderr
    check = json.loads(proc.stdout)["checks"][0]
    assert check["mode"] == "impulse" and check["ok"], check["verdict"]


def test_an_fmi3_twin_in_a_worker_process():
    from fmu_falsifier.fmu.state.isolated import IsolatedSystem

    f3, f2 = pair("SteamCondenser")
    times = np.arange(301) * 0.01
    with IsolatedSystem(f3) as iso, FmuSystem(f2) as local:
        assert iso.fmi_version == "3.0" and iso.capabilities.adjoint_derivatives
        assert np.array_equal(iso.simulate({"Fs": 4.0}, times)["p"], local.simulate({"Fs": 4.0}, times)["p"])


def test_check_falsifies_a_no_input_fmi3_fmu_over_its_start_values(tmp_path):
    """Issue 24's acceptance: the Van der Pol twin (FMI 3.0, no inputs, adjoint derivatives) is falsified
    by ``check`` over x0(0), x1(0) and mu; the margin is the FMI 2.0 build's (dense stage Jacobians:
    the adjoint's stage points would give only the critical sample's estimate)."""
    text = (ROOT / "specs" / "vanderpol.toml").read_text(encoding="utf-8")
    docs = {}
    for version, fmu in zip(("3.0", "2.0"), pair("VanDerPol"), strict=True):
        spec = tmp_path / f"vdp{version[0]}.toml"
        spec.write_text(text.replace('fmu = "../fmus/build/VanDerPol.fmu"', f'fmu = "{fmu}"'), encoding="utf-8")
        proc = cli("check", spec, "--json")
        assert proc.returncode == 1, proc.stderr
        docs[version] = json.loads(proc.stdout)
    for v3, v2 in zip(docs["3.0"]["verdicts"], docs["2.0"]["verdicts"], strict=True):
        assert v3["falsified"] == v2["falsified"]
        assert v3["margin"]["estimate"] == pytest.approx(v2["margin"]["estimate"], rel=1e-9)
    falsified = [v for v in docs["3.0"]["verdicts"] if v["falsified"]]
    assert [v["requirement"] for v in falsified] == ["within_2"], docs["3.0"]
    assert falsified[0]["confirmed_robustness"] < 0


def test_the_adjoint_storage_is_refused_where_a_run_has_no_stages(tmp_path):
    """``gradient_storage = "adjoint"`` keeps RK4 stage points: a spec with another solver is refused when
    it loads, naming the field, and a run that takes grid Jacobians (the continuous adjoint) in one line."""
    text = (ROOT / "specs" / "vanderpol_fmi3.toml").read_text(encoding="utf-8")
    spec = tmp_path / "vdp3.toml"
    spec.write_text(text.replace('fmu = "../fmus/build/fmi3/VanDerPol.fmu"', f'fmu = "{pair("VanDerPol")[0]}"')
                    .replace('grid = 0.02', 'grid = 0.02\n\n[simulation]\nsolver = "cvode"\n'
                             'gradient_storage = "adjoint"'), encoding="utf-8")
    proc = cli("check", spec)
    assert proc.returncode == 2, proc.stdout
    assert 'gradient_storage: "adjoint" keeps the RK4 stage points' in proc.stderr
    assert 'expected solver = "rk4" (found \'cvode\')' in proc.stderr and "Traceback" not in proc.stderr
    with FmuSystem(pair("VanDerPol")[0]) as s:
        times = np.linspace(0, 1.0, 51)
        with pytest.raises(FmuError, match="takes Jacobians at grid points"):
            s.simulate({}, times, jacobians_at=range(51), gradient_storage="adjoint")
        tr = s.simulate({}, times, record_stages=True, gradient_storage="adjoint")
        assert tr.info["gradient_storage"] == "adjoint"
