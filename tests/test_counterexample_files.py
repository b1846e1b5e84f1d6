"""Self-contained counterexamples (issue 13, item 4): the start values travel beside the CSV.

``run --out`` writes ``counterexample.csv`` and ``counterexample.start.json`` (every start value
the harness set, as fmpy's ``start_values``); ``replay`` uses that file, or refuses in one line
when the spec searches start values and the file is missing. fmpy replays the pair on its own.
"""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import pytest
from cli_run import cli, one_error_line

ROOT = Path(__file__).resolve().parent.parent
FORMULA = "always[2,10] (T >= 17.5)"


@pytest.fixture(scope="module")
def falsified(shipped_fmus, tmp_path_factory):
    """A Thermostat counterexample: ambient temperature (input) and T(0) (start value) searched."""
    tmp = tmp_path_factory.mktemp("cex")
    spec = tmp / "thermostat_cex.toml"
    spec.write_text(f'''name = "thermostat_cex"
fmu = "{shipped_fmus / 'Thermostat.fmu'}"
horizon = 10.0
grid = 0.05
[inputs.T_amb]
range = [-20.0, 10.0]
parameterization = "hold"
control_points = 3
[initial]
T = [10.0, 25.0]
[requirements.warm]
formula = "{FORMULA}"
[search]
method = "ur"
[budget]
max_simulations = 40
''', encoding="utf-8")
    proc = cli("run", spec, "--out", tmp / "out", "--json", "--seed", "1")
    assert proc.returncode == 0, proc.stderr
    doc = json.loads(proc.stdout)
    assert doc["falsified"] is True, doc
    return spec, doc, tmp / "out" / "thermostat_cex" / "warm"


def test_start_file_beside_the_csv(falsified):
    spec, doc, d = falsified
    start = json.loads((d / "counterexample.start.json").read_text())
    assert start == doc["start"] and set(start) == {"T"} and 10.0 <= start["T"] <= 25.0
    assert doc["start_file"] == str(d / "counterexample.start.json")
    result = json.loads((d / "result.json").read_text())
    assert result["start"] == start and result["start_file"] == "counterexample.start.json"
    assert result["searched_start"] == ["T"]


def test_fmpy_replays_the_pair_to_the_same_robustness(falsified, tmp_path):
    """fmpy alone (start_values from the JSON, input from the CSV) reproduces the harness's replay."""
    import fmpy
    from fmpy.util import write_csv

    spec, doc, d = falsified
    start = json.loads((d / "counterexample.start.json").read_text())
    res = fmpy.simulate_fmu(str(Path(json.loads((d / "result.json").read_text())["fmu"]["path"])),
                            start_values=start, input=fmpy.read_csv(str(d / "counterexample.csv")),
                            stop_time=10.0, output_interval=0.05, relative_tolerance=1e-10, output=["T"])
    trace = tmp_path / "fmpy.csv"
    write_csv(str(trace), res)
    theirs = cli("robustness", FORMULA, "--trace", trace, "--json")
    assert theirs.returncode == 0, theirs.stderr
    ours = cli("replay", spec, d / "counterexample.csv", "--json")
    assert ours.returncode == 0, ours.stderr
    rob_fmpy, rob_ours = json.loads(theirs.stdout)["robustness"], json.loads(ours.stdout)["robustness"]
    assert rob_ours < 0 and rob_fmpy == pytest.approx(rob_ours, abs=1e-4)
    assert rob_ours == pytest.approx(doc["robustness"], abs=1e-3)
    assert json.loads(ours.stdout)["start"] == start


def test_replay_refuses_a_csv_without_its_start_values(falsified, tmp_path):
    spec, doc, d = falsified
    alone = tmp_path / "copied.csv"
    shutil.copy(d / "counterexample.csv", alone)
    line = one_error_line(cli("replay", spec, alone))
    assert "copied.csv" in line and "searches start value(s) T" in line and "--start-file" in line


def test_replay_with_start_file_option(falsified, tmp_path):
    spec, doc, d = falsified
    alone = tmp_path / "copied.csv"
    shutil.copy(d / "counterexample.csv", alone)
    proc = cli("replay", spec, alone, "--start-file", d / "counterexample.start.json")
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout.startswith("FALSIFIED") and f"start=T={doc['start']['T']:.6g}" in proc.stdout


def test_replay_refuses_bad_start_files(falsified, tmp_path):
    spec, doc, d = falsified
    listed = tmp_path / "list.json"
    listed.write_text("[1, 2]")
    line = one_error_line(cli("replay", spec, d / "counterexample.csv", "--start-file", listed))
    assert "list.json" in line and "expected a JSON object" in line
    outside = tmp_path / "outside.json"
    outside.write_text('{"T": 40.0}')
    line = one_error_line(cli("replay", spec, d / "counterexample.csv", "--start-file", outside))
    assert "T = 40" in line and "[10, 25]" in line
    wrong = tmp_path / "other.json"
    wrong.write_text('{"x0": 1.0}')
    line = one_error_line(cli("replay", spec, d / "counterexample.csv", "--start-file", wrong))
    assert "other.json has no value for them" in line
