"""The confirmation ensemble and the solver-robust search, on the real SteamCondenser FMUs.

Measured on SteamCondenser (nominal Fs = 4, grid 0.01 s), min of p over [30, 35] s minus 87:
RK4 on the grid 0.292877384, CVode rtol 1e-12 0.292877384, CVode rtol 1e-3 / atol 1e-6 0.263037.
The loose CVode run lies 0.03 low, so a band edge between the two (p >= 87.28) is violated
under the loose setting and met under the tight one: a counterexample that holds under one
setting and not under another, built from two real simulations rather than assumed.
"""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from fmu_falsifier.budget import Budget
from fmu_falsifier.errors import SpecError
from fmu_falsifier.fmu import FmuSystem
from fmu_falsifier.problem import TIGHT, Problem, Requirement, SimulationOptions
from fmu_falsifier.report import confirmation_text
from fmu_falsifier.search.base import SearchContext
from fmu_falsifier.signals import InputRange, InputSpace
from fmu_falsifier.spec import load_spec

ROOT = Path(__file__).resolve().parent.parent
LOOSE = SimulationOptions(solver="cvode", rtol=1e-3, atol=1e-6)
FINE_RK4 = SimulationOptions(step=0.001)


def steam_problem(path: Path, formula: str, *, grid: float = 0.01, options: SimulationOptions | None = None,
                  confirm=None, robust: bool = False) -> Problem:
    times = np.arange(int(round(35 / grid)) + 1) * grid
    return Problem(FmuSystem(path), Requirement.parse(formula), InputSpace((InputRange("Fs", 3.99, 4.01, 4.0),), times),
                   options=options or SimulationOptions(), confirm_options=confirm, robust=robust)


@pytest.fixture(scope="module")
def steam(shipped_fmus):
    return shipped_fmus / "SteamCondenser.fmu"


def test_co_simulation_confirms_at_a_finer_communication_step(shipped_fmus):
    problem = steam_problem(shipped_fmus / "SteamCondenserCS.fmu", "always[30,35] (p >= 87 and p <= 87.5)")
    assert problem.interface == "cs"
    (setting,) = problem.confirmation_settings()
    assert setting.step == pytest.approx(0.001)  # 10x finer than the search's grid step
    ev = problem.evaluate(problem.nominal())
    (entry,) = problem.confirm(ev)[0]
    assert entry["solver"] == "co-simulation" and entry["rtol"] is None and entry["step"] == pytest.approx(0.001)
    # a real re-simulation: not the search's value bit for bit (the FMU's own RK4 at 1 ms is converged,
    # so the two agree to round-off)
    assert entry["robustness"] != ev.value
    assert entry["robustness"] == pytest.approx(ev.value, abs=1e-9)
    assert entry["holds"] is False and entry["note"] is None


def test_co_simulation_at_the_search_step_is_not_a_confirmation(shipped_fmus):
    problem = steam_problem(shipped_fmus / "SteamCondenserCS.fmu", "always[30,35] (p >= 87.5)",
                            confirm=(SimulationOptions(solver="cvode", rtol=1e-12, step=0.01),))
    ev = problem.evaluate(problem.nominal())
    assert ev.value < 0
    ctx = SearchContext(problem, Budget(max_simulations=5), seed=0)
    ctx.evaluate(problem.nominal())  # negative, but the confirmation cannot differ: no Falsified raised
    (rejected,) = ctx.unconfirmed
    (entry,) = rejected.confirmations
    assert entry["holds"] is None and "cannot differ" in entry["note"]
    assert ctx.counters.confirmations == 0 and ctx.falsification is None
    assert "not confirmed" in confirmation_text(rejected.confirmations)


def test_ensemble_reports_one_entry_per_setting(steam):
    problem = steam_problem(steam, "always[30,35] (p >= 87.5)",
                            confirm=(LOOSE, SimulationOptions(solver="cvode", rtol=1e-10, atol=1e-12), FINE_RK4))
    ev = problem.evaluate(problem.nominal())
    entries, runs = problem.confirm(ev)
    assert runs == 3
    assert [(e["solver"], e["rtol"], e["step"]) for e in entries] == [
        ("cvode", 1e-3, None), ("cvode", 1e-10, None), ("rk4", None, pytest.approx(0.001))]
    assert all(e["holds"] is True for e in entries)
    assert len({e["robustness"] for e in entries}) == 3  # three different simulations
    assert confirmation_text(entries).startswith("confirmations=robust (violated under all settings)")


def test_counterexample_holding_under_one_setting_only(steam):
    problem = steam_problem(steam, "always[30,35] (p >= 87.28)", options=LOOSE, confirm=(LOOSE, TIGHT, FINE_RK4))
    ev = problem.evaluate(problem.nominal())
    assert ev.value == pytest.approx(-0.017, abs=2e-3)
    entries, runs = problem.confirm(ev)
    assert runs == 2  # the first setting is the search's own: not simulated again
    own, tight, fine = entries
    assert own["holds"] is None and "cannot differ" in own["note"]
    assert tight["holds"] is False and tight["robustness"] == pytest.approx(0.0129, abs=2e-3)
    assert fine["holds"] is False
    # searched with RK4 instead, the loose CVode run is the only one where it holds
    problem = steam_problem(steam, "always[30,35] (p >= 87.28)", confirm=(LOOSE, TIGHT, FINE_RK4))
    entries, _ = problem.confirm(problem.evaluate(problem.nominal()))
    assert [e["holds"] for e in entries] == [True, False, False]
    text = confirmation_text(entries)
    assert text.startswith("confirmations=confirmed; violated under cvode rtol=0.001 atol=1e-06;")
    assert "cvode rtol=1e-12 atol=1e-14: 0.0128774 (not violated there)" in text


def test_robust_search_scores_the_worst_setting_and_counts_every_simulation(steam):
    plain = steam_problem(steam, "always[30,35] (p >= 87.28)", options=LOOSE, confirm=(TIGHT, FINE_RK4))
    robust = steam_problem(steam, "always[30,35] (p >= 87.28)", options=LOOSE, confirm=(TIGHT, FINE_RK4), robust=True)
    ctx = SearchContext(plain, Budget(max_simulations=10), seed=0)
    ctx.evaluate(plain.nominal())  # negative under the loose search setting, not confirmed
    assert ctx.unconfirmed and ctx.counters.simulations == 1 and ctx.counters.confirmations == 2
    ctx = SearchContext(robust, Budget(max_simulations=10), seed=0)
    ev = ctx.evaluate(robust.nominal())
    assert ev.value == pytest.approx(0.0129, abs=2e-3)  # the largest: no setting violates by less
    assert ctx.counters.simulations == 3 and ctx.counters.confirmations == 0 and not ctx.unconfirmed


def _spec(tmp_path: Path, steam: Path, body: str, top: str = "") -> Path:
    p = tmp_path / "s.toml"
    p.write_text(f'{top}fmu = "{steam}"\nhorizon = 35.0\ngrid = 0.01\n[inputs.Fs]\nrange = [3.99, 4.01]\n'
                 f'nominal = 4.0\nparameterization = "hold"\ncontrol_points = 2\n'
                 f'[requirements.band]\nformula = "always[30,35] (p >= 87.5)"\n{body}')
    return p


def test_spec_reads_an_ensemble_and_rejects_bad_settings(tmp_path, steam):
    body = ('[[confirmation]]\nsolver = "cvode"\nrtol = 1e-3\natol = 1e-6\n'
            '[[confirmation]]\nsolver = "rk4"\nstep = 0.001\n[search]\nrobust = true\n')
    spec = load_spec(_spec(tmp_path, steam, body))
    assert spec.confirmation == LOOSE and spec.robust
    problem = spec.problem()
    assert [problem.setting_document(s) for s in problem.confirmation_settings()] == [
        {"solver": "cvode", "rtol": 1e-3, "atol": 1e-6, "step": None},
        {"solver": "rk4", "rtol": None, "atol": None, "step": pytest.approx(0.001)}]
    assert problem.robust
    assert load_spec(_spec(tmp_path, steam, "")).problem().confirmation_settings() == (TIGHT,)
    with pytest.raises(SpecError) as err:
        load_spec(_spec(tmp_path, steam, '[[confirmation]]\nstep = 0.02\n[[confirmation]]\nsolverr = "rk4"\n'))
    text = str(err.value)
    assert "[confirmation[0]] step = 0.02: must not exceed the grid" in text
    assert "solverr" in text
    with pytest.raises(SpecError, match="expected a table"):
        load_spec(_spec(tmp_path, steam, "", top='confirmation = "cvode"\n'))


def test_run_json_carries_the_confirmations(tmp_path, steam):
    spec = _spec(tmp_path, steam, '[[confirmation]]\nsolver = "cvode"\nrtol = 1e-3\natol = 1e-6\n'
                                  '[[confirmation]]\nsolver = "cvode"\nrtol = 1e-10\natol = 1e-12\n'
                                  '[[confirmation]]\nsolver = "rk4"\nstep = 0.001\n'
                                  '[search]\nmethod = "ur"\n[budget]\nmax_simulations = 3\n')
    out = tmp_path / "out"
    run = [sys.executable, "-m", "fmu_falsifier.cli", "run", str(spec)]
    proc = subprocess.run([*run, "--json", "--out", str(out)], cwd=ROOT, capture_output=True, text=True, timeout=600)
    assert proc.returncode in (0, 1), proc.stderr
    doc = json.loads(proc.stdout)
    assert doc["falsified"] is True
    assert [c["solver"] for c in doc["confirmations"]] == ["cvode", "cvode", "rk4"]
    assert all(c["holds"] for c in doc["confirmations"])
    assert doc["confirmed_robustness"] == doc["confirmations"][0]["robustness"]
    (result,) = out.rglob("result.json")
    assert json.loads(result.read_text())["confirmations"] == doc["confirmations"]
    line = subprocess.run(run, cwd=ROOT, capture_output=True, text=True, timeout=600).stdout
    assert "confirmations=robust (violated under all settings); violated under cvode rtol=0.001 atol=1e-06, " \
           "cvode rtol=1e-10 atol=1e-12, rk4 step=0.001" in line


def test_a_co_simulation_search_is_confirmed_by_integrating_the_model_exchange_interface(tmp_path, steam):
    """The fast search runs the FMU's own steps; the confirmation integrates the model-exchange interface of
    the same FMU with CVode: an independent simulation (not the search's steps again), whose verdict counts."""
    body = ('[simulation]\ninterface = "co-simulation"\n'
            '[[confirmation]]\ninterface = "model-exchange"\nsolver = "cvode"\nrtol = 1e-10\natol = 1e-12\n')
    problem = load_spec(_spec(tmp_path, steam, body)).problem()
    assert problem.interface == "cs"
    (setting,) = problem.confirmation_settings()
    assert setting.interface == "me" and setting.step is None      # not refined as a co-simulation setting
    ev = problem.evaluate(problem.nominal())
    assert ev.value < 0                                             # p dips below 87.5 in [30, 35]
    (entry,), runs = problem.confirm(ev)
    assert runs == 1 and entry["solver"] == "cvode" and entry["rtol"] == 1e-10
    assert entry["holds"] is True and entry["note"] is None         # a real, different re-simulation
    assert entry["robustness"] != ev.value and entry["robustness"] == pytest.approx(ev.value, abs=1e-4)
    assert problem.system_for(setting).interface == "me" and problem.system_for(setting) is not problem.system
    assert problem.system_for(setting) is problem.system_for(setting)   # opened once


def test_a_confirmation_through_an_interface_the_fmu_lacks_is_refused(tmp_path, shipped_fmus):
    body = '[[confirmation]]\ninterface = "model-exchange"\nsolver = "cvode"\n'
    with pytest.raises(SpecError) as err:
        load_spec(_spec(tmp_path, shipped_fmus / "SteamCondenserCS.fmu", body))
    assert ('[confirmation[0]] interface = "model-exchange": the FMU offers no model-exchange interface'
            in str(err.value))


def test_an_isolated_co_simulation_search_confirms_through_an_isolated_model_exchange_twin(steam):
    """``--isolate``: the twin runs in a worker of its own too, with the same limits."""
    from fmu_falsifier.fmu.state.isolated import IsolatedSystem

    system = IsolatedSystem(steam, timeout=60.0, interface="cs")
    me = SimulationOptions(solver="cvode", rtol=1e-10, atol=1e-12, interface="me")
    times = np.arange(3501) * 0.01
    problem = Problem(system, Requirement.parse("always[30,35] (p >= 87.5)"),
                      InputSpace((InputRange("Fs", 3.99, 4.01, 4.0),), times), confirm_options=(me,))
    try:
        twin = problem.system_for(me)
        assert isinstance(twin, IsolatedSystem) and twin is not system and twin.timeout == 60.0
        ev = problem.evaluate(problem.nominal())
        (entry,), runs = problem.confirm(ev)
        assert runs == 1 and entry["solver"] == "cvode" and entry["holds"] is True
        assert entry["robustness"] == pytest.approx(ev.value, abs=1e-4)
    finally:
        system.close()
        problem.system_for(me).close()
