"""FMUs without inputs (issue 13, item 3): a spec that searches only start values, through the real CLI.

VanDerPol has no inputs (states x0, x1; tunable parameter mu); the Thermostat has an input that a
spec may leave out (it keeps its start value) and search only the room's initial temperature.
"""

from __future__ import annotations

import json
import xml.etree.ElementTree as ET
from pathlib import Path

import pytest
from cli_run import cli, one_error_line

ROOT = Path(__file__).resolve().parent.parent
VDP = ROOT / "specs" / "vanderpol.toml"


def thermostat_spec(tmp_path: Path, shipped_fmus: Path) -> Path:
    """The Thermostat with its input T_amb not named (it keeps 10 degC): only T(0) is searched."""
    p = tmp_path / "thermostat_initial.toml"
    p.write_text(f'''name = "thermostat_initial"
fmu = "{shipped_fmus / 'Thermostat.fmu'}"
horizon = 10.0
grid = 0.05
[initial]
T = [10.0, 25.0]
[requirements.warm]
formula = "always[2,10] (T >= 17)"
[search]
method = "ur"
[budget]
max_simulations = 30
''', encoding="utf-8")
    return p


def test_run_json_names_the_searched_start_values(shipped_fmus):
    proc = cli("run", VDP, "--requirement", "within_2_1", "--max-sims", "15", "--json")
    assert proc.returncode == 0, proc.stderr
    doc = json.loads(proc.stdout)
    assert doc["falsified"] is False and doc["simulations"] == 15
    assert doc["searched_start"] == ["x0", "x1", "mu"]
    assert set(doc["start"]) == {"x0", "x1", "mu"}
    assert -1.0 <= doc["start"]["x0"] <= 1.0 and 0.5 <= doc["start"]["mu"] <= 1.5
    m = doc["margin"]
    assert m is not None and "searched start values x0, x1, mu" in m["space"]
    assert isinstance(m["estimate"], float) and isinstance(m["vertex_robustness"], float)


def test_check_with_junit_and_out_writes_every_artifact(shipped_fmus, tmp_path):
    junit, out = tmp_path / "report.xml", tmp_path / "out"
    proc = cli("check", VDP, "--junit", junit, "--out", out, "--max-sims", "20")
    assert proc.returncode == 1, (proc.stdout, proc.stderr)        # within_2 is falsified
    assert "Traceback" not in proc.stderr
    lines = dict(ln.split("\t", 2)[1:] for ln in proc.stdout.splitlines())
    assert "start=x0=" in lines["vanderpol/within_2"] and ",mu=" in lines["vanderpol/within_2"]
    root = ET.parse(junit).getroot()
    assert root.get("tests") == "2" and root.get("failures") == "1" and root.get("errors") == "0"
    props = {p.get("name"): p.get("value") for p in root.iter("property")}
    assert props["start"].startswith("x0=")
    for req in ("within_2", "within_2_1"):
        d = out / "vanderpol" / req
        names = {p.name for p in d.iterdir()}
        assert {"result.json", "signals.png", "search.png"} <= names, names
        assert "inputs.png" not in names                               # no input: no input figure
        doc = json.loads((d / "result.json").read_text())
        assert doc["inputs"] == [] and doc["searched_start"] == ["x0", "x1", "mu"]
        assert doc["plots"] == {"signals": "signals.png", "search": "search.png"}
    cex = out / "vanderpol" / "within_2" / "counterexample.csv"
    assert cex.read_text().splitlines()[0] == "time"                   # the time column only


@pytest.mark.parametrize("method", ["ur", "sa", "gd", "ur+gd", "sa+gd", "cmaes", "cmaes+gd"])
def test_every_method_searches_start_values_only(shipped_fmus, method):
    proc = cli("run", VDP, "--requirement", "within_2", "--method", method, "--max-sims", "25",
               "--no-margin", "--json")
    assert proc.returncode == 0, (method, proc.stderr)
    doc = json.loads(proc.stdout)
    assert doc["simulations"] <= 25 and doc["robustness"] is not None
    assert doc["method"] == method and set(doc["start"]) == {"x0", "x1", "mu"}


def test_gradient_descent_moves_the_initial_states(shipped_fmus):
    """gd over start values only: the costate λ(0) steps x0, x1 (the nominal start is not the answer)."""
    proc = cli("run", VDP, "--requirement", "within_2", "--method", "gd", "--max-sims", "25",
               "--no-margin", "--json")
    doc = json.loads(proc.stdout)
    assert doc["linearizations"] >= 1
    assert (doc["start"]["x0"], doc["start"]["x1"]) != (0.0, 0.0)


def test_experiment_runs_without_inputs(shipped_fmus, tmp_path):
    proc = cli("experiment", VDP, "--methods", "ur,gd", "--runs", "2", "--max-sims", "8",
               "--out", tmp_path / "exp", "--json")
    assert proc.returncode == 0, proc.stderr
    rows = json.loads(proc.stdout)["table"]
    assert {r["method"] for r in rows} == {"ur", "gd"}
    assert all(r["errors"] == 0 and r["finished"] == 2 for r in rows)


def test_spec_without_anything_to_search_is_refused(shipped_fmus, tmp_path):
    p = tmp_path / "nothing.toml"
    p.write_text(f'fmu = "{shipped_fmus / "VanDerPol.fmu"}"\nhorizon = 1.0\n'
                 '[requirements.r]\nformula = "always[0,1] (x0 <= 3)"\n', encoding="utf-8")
    line = one_error_line(cli("run", p))
    assert "nothing.toml: nothing to search" in line and "[initial]" in line


def test_fmu_with_inputs_searched_over_initial_only(shipped_fmus, tmp_path):
    spec = thermostat_spec(tmp_path, shipped_fmus)
    proc = cli("run", spec, "--out", tmp_path / "out", "--json")
    assert proc.returncode == 0, proc.stderr
    doc = json.loads(proc.stdout)
    assert doc["falsified"] is True and doc["searched_start"] == ["T"]
    assert 10.0 <= doc["start"]["T"] < 17.0
    assert doc["margin"] is not None and doc["margin"]["space"] == "searched start values T"
    assert "margin not available" not in proc.stderr
    d = tmp_path / "out" / "thermostat_initial" / "warm"
    assert (d / "counterexample.csv").read_text().splitlines()[0] == "time"
    assert json.loads((d / "counterexample.start.json").read_text()) == doc["start"]
    rep = cli("replay", spec, d / "counterexample.csv", "--json")
    assert rep.returncode == 0, rep.stderr
    assert json.loads(rep.stdout)["robustness"] == pytest.approx(doc["robustness"], abs=1e-4)


def test_margin_over_initial_states_is_exact_for_a_linear_fmu(fmu_path):
    """LinearTest with no input searched, only x(0): the linearized worst case is the worst case."""
    import numpy as np

    from fmu_falsifier.fmu import FmuSystem
    from fmu_falsifier.margin import worst_case_margin
    from fmu_falsifier.problem import Problem, Requirement
    from fmu_falsifier.signals import InitialSpace, InputRange, InputSpace

    with FmuSystem(fmu_path("LinearTest")) as lin:
        t = np.round(np.arange(401) * 0.01, 10)
        box = InitialSpace(tuple(InputRange(s, -1.0, 1.0, 0.2) for s in lin.state_names))
        y = lin.output_names[0]
        for inputs in ((), tuple(InputRange(u, -0.5, 0.5, 0.0) for u in lin.input_names)):
            for req in (f"always[3,4] ({y} <= 0.8)", f"always[2,4] ({y} >= -0.9 and {y} <= 0.9)"):
                problem = Problem(lin, Requirement.parse(req), InputSpace(inputs, t), initial=box)
                m = worst_case_margin(problem)
                assert m.estimate == pytest.approx(m.vertex_robustness, abs=1e-9), (req, inputs)
                assert m.estimate < m.nominal_robustness
                assert np.all(np.isclose(np.abs(m.vertex.x0), 1.0) | np.isclose(m.vertex.x0, 0.2))
                assert "searched start values x1, x2, x3" in m.space


def test_margin_over_a_parameter_uses_one_extra_simulation(fmu_path):
    """mu is a parameter, not a state: its column comes from a forward difference; on a small box
    the linear prediction matches the simulated vertex to first order."""
    import numpy as np

    from fmu_falsifier.fmu import FmuSystem
    from fmu_falsifier.margin import worst_case_margin
    from fmu_falsifier.problem import Problem, Requirement
    from fmu_falsifier.signals import InitialSpace, InputRange, InputSpace

    with FmuSystem(fmu_path("VanDerPol")) as vdp:
        t = np.round(np.arange(301) * 0.01, 10)
        problem = Problem(vdp, Requirement.parse("always[2,3] (x0 >= -1.9)"), InputSpace((), t),
                          initial=InitialSpace((InputRange("mu", 0.98, 1.02, 1.0),)))
        m = worst_case_margin(problem)
        change = m.vertex_robustness - m.nominal_robustness
        assert abs(change) > 1e-4                         # mu matters here ...
        assert m.estimate - m.nominal_robustness == pytest.approx(change, rel=0.1)  # ... to first order
        assert m.vertex.x0[0] in (0.98, 1.02)
