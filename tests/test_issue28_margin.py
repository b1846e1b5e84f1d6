"""Issue 28, item 7: the margin that is printed is the one its own vertex simulation bears out, and
Python computes what the command line computes from the same spec.

The linearized estimate is a first-order prediction; the margin's worst vertex is then simulated.
The worst case is at most that vertex's robustness, so the margin reported is the lower of the two,
and an estimate that its vertex contradicts by an order of magnitude (the Van der Pol oscillator
over its start values: -283 against +0.09) is said not to be trusted instead of printed as a margin.
"""

from __future__ import annotations

import json
import re
from pathlib import Path

import pytest
from cli_run import ROOT, cli, one_error_line
from shipped_specs import shipped_spec

from fmu_falsifier import load_spec, worst_case_margin
from fmu_falsifier.margin import MarginEstimate


def tank_spec(tmp_path: Path, fmu: Path) -> Path:
    """specs/tank_pi_band.toml (d in [-0.1, 0.1] held on 6 pieces of 5 s, nominal 0, grid 0.1 s, 30 s) on ``fmu``."""
    return shipped_spec(tmp_path, "tank_pi_band", fmu, budget=30, name=fmu.stem)


def vanderpol_spec(tmp_path: Path, fmu: Path) -> Path:
    path = tmp_path / "vanderpol.toml"
    path.write_text((ROOT / "specs" / "vanderpol.toml").read_text()
                    .replace('"../fmus/build/VanDerPol.fmu"', f'"{fmu.as_posix()}"'))
    return path


def margin_field(line: str) -> str:
    return next(part for part in line.split("\t") if part.startswith("worst_case_margin="))


def test_a_margin_its_vertex_contradicts_by_orders_of_magnitude_is_not_printed_as_one(fmu_path, tmp_path):
    spec = vanderpol_spec(tmp_path, fmu_path("VanDerPol"))
    args = ("--requirement", "within_2_1", "--max-sims", "12", "--method", "ur")   # the margin fits
    doc = json.loads(cli("run", spec, *args, "--json").stdout)["margin"]
    assert doc["estimate"] < -100 < 0 < doc["vertex_robustness"] < 0.2, doc   # -283 against +0.09
    assert doc["trusted"] is False and doc["holds_with_room"] is False
    assert doc["value"] == doc["vertex_robustness"]
    line = margin_field(cli("run", spec, *args).stdout)
    assert re.match(r"worst_case_margin=0\.09\d* \(over searched start values x0, x1, mu; the linearization is "
                    r"not trusted over this box: its estimate -28\d\.\d+ is contradicted by its own vertex", line), line


@pytest.mark.parametrize("name", ["TankPI", "TankPICS"])
def test_a_margin_is_never_above_its_own_simulated_vertex(fmu_path, tmp_path, name):
    spec = tank_spec(tmp_path, fmu_path(name))
    doc = json.loads(cli("run", spec, "--json", "--max-sims", "12", "--method", "ur").stdout)["margin"]
    assert doc["estimate"] > 0 > doc["vertex_robustness"], doc      # +0.087 linearized, -0.179 simulated
    assert doc["trusted"] is True and doc["value"] == doc["vertex_robustness"]
    line = margin_field(cli("run", spec, "--max-sims", "12", "--method", "ur").stdout)
    assert re.match(r"worst_case_margin=-0\.17\d+ \(over d: 6 pieces of 5 s; the simulated vertex, below the "
                    r"linearized estimate 0\.08\d+\)$", line), line


@pytest.mark.parametrize("name", ["TankPI", "TankPICS"])
def test_python_gives_the_command_lines_margin_from_the_same_spec(fmu_path, tmp_path, name):
    spec_path = tank_spec(tmp_path, fmu_path(name))
    cli_doc = json.loads(cli("run", spec_path, "--json", "--max-sims", "12", "--method", "ur").stdout)["margin"]
    spec = load_spec(spec_path)
    same = worst_case_margin(spec.problem(), parameterization=spec.parameterization())
    assert same.estimate == pytest.approx(cli_doc["estimate"], rel=1e-9, abs=1e-12)
    assert same.value == pytest.approx(cli_doc["value"], rel=1e-9, abs=1e-12)
    free = worst_case_margin(load_spec(spec_path).problem())   # every grid sample free: another class
    assert free.space.startswith("free-form input on the grid") and cli_doc["input_class"] == "d: 6 pieces of 5 s"
    assert free.estimate <= same.estimate + 1e-9   # the free signal admits more, so it is no better


def test_an_untrusted_margin_never_holds_with_room():
    def margin(estimate: float, vertex: float, nominal: float = 1.0) -> MarginEstimate:
        return MarginEstimate(nominal, estimate, vertex, None, None, None, None, "box", 0.0)

    agreed = margin(0.8, 0.85)
    assert agreed.trusted and agreed.value == 0.8 and agreed.holds_with_room
    assert not margin(0.8, 0.3).holds_with_room and margin(0.8, 0.3).value == 0.3       # the vertex overrules
    wild = margin(500.0, 0.9)                                                            # +500 against +0.9
    assert not wild.trusted and wild.value == 0.9 and not wild.holds_with_room
    assert "not trusted" in wild.describe() and "not trusted" in wild.checked
    assert not margin(float("nan"), 0.9).trusted


def spec_without_margin(tmp_path: Path, fmu: Path, value: str = "false") -> Path:
    path = tank_spec(tmp_path, fmu)
    path.write_text(path.read_text().replace("[search]\n", f"[search]\nmargin = {value}\n", 1))
    return path


def test_a_spec_can_turn_the_margin_off(fmu_path, tmp_path):
    """``[search] margin = false``: no margin simulations, the note says why; --stop-on-margin still asks."""
    on = json.loads(cli("run", tank_spec(tmp_path, fmu_path("TankPI")), "--json", "--max-sims", "12",
                        "--method", "ur", "--seed", "3").stdout)
    spec = spec_without_margin(tmp_path, fmu_path("TankPI"))
    off = json.loads(cli("run", spec, "--json", "--max-sims", "12", "--method", "ur", "--seed", "3").stdout)
    assert on["margin"] is not None and off.get("margin") is None
    assert off["margin_note"] == "the spec turns the margin off ([search] margin = false)"
    assert "worst-case margin not available" not in cli("run", spec, "--max-sims", "12", "--method", "ur").stderr
    asked = json.loads(cli("run", spec, "--json", "--max-sims", "12", "--method", "ur",
                           "--stop-on-margin", "100").stdout)
    assert asked["margin"] is not None   # an explicit request on the command line beats the spec


def test_a_margin_switch_that_is_not_a_boolean_is_refused(fmu_path, tmp_path):
    spec = spec_without_margin(tmp_path, fmu_path("TankPI"), '"no"')
    line = one_error_line(cli("run", spec, "--max-sims", "12"))
    assert str(spec) in line and "margin" in line and "expected true or false, found" in line, line
