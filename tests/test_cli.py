"""The fmu-falsify command line, run as real subprocesses (exit codes, JSON contracts, messages)."""

from __future__ import annotations

import json
import subprocess
from pathlib import Path

import pytest
from cli_run import cli

ROOT = Path(__file__).resolve().parent.parent


def assert_clean_error(proc: subprocess.CompletedProcess, *fragments: str) -> None:
    """Exit 2, a message on stderr naming what is wrong, no traceback."""
    assert proc.returncode == 2, (proc.returncode, proc.stdout, proc.stderr)
    assert "Traceback" not in proc.stderr, proc.stderr
    ours = [ln for ln in proc.stderr.splitlines() if ln.startswith("fmu-falsify: error: ")]
    assert len(ours) == 1, proc.stderr      # one message (FMU log lines may come before it)
    for f in fragments:
        assert f in proc.stderr, (f, proc.stderr)


@pytest.fixture(scope="module")
def linear(fmu_path):
    from fmu_falsifier.fmu import FmuSystem
    path = fmu_path("LinearTest")
    system = FmuSystem(path)
    return path, system


def linear_spec(tmp_path: Path, linear, formula: str, *, budget: int = 10, method: str = "ur",
                name: str = "lin") -> Path:
    path, system = linear
    inputs = "\n".join(f'[inputs.{n}]\nrange = [-1.0, 1.0]\nnominal = 0.0\nparameterization = "hold"\n'
                       f"control_points = 3\n" for n in system.input_names)
    spec = tmp_path / f"{name}.toml"
    spec.write_text(f'name = "{name}"\nfmu = "{path}"\nhorizon = 2.0\ngrid = 0.01\nseed = 0\n\n{inputs}\n'
                    f'[requirements.bound]\nformula = "{formula}"\ndescription = "a bound"\n\n'
                    f'[search]\nmethod = "{method}"\n\n[budget]\nmax_simulations = {budget}\n')
    return spec


# -- info, simulate, linearize, robustness --------------------------------------------------------

def test_info_json(linear):
    path, system = linear
    proc = cli("info", path, "--json")
    assert proc.returncode == 0, proc.stderr
    doc = json.loads(proc.stdout)
    assert doc["name"] == system.name and doc["sha256"] == system.sha256
    assert doc["inputs"] == list(system.input_names) and doc["outputs"] == list(system.output_names)
    assert doc["states"] == list(system.state_names)
    var = doc["variables"][system.input_names[0]]
    assert var["causality"] == "input"
    assert set(doc["capabilities"]) >= {"model_exchange", "co_simulation", "directional_derivatives"}


def test_info_text(linear):
    path, system = linear
    proc = cli("info", path)
    assert proc.returncode == 0, proc.stderr
    assert system.sha256 in proc.stdout and system.input_names[0] in proc.stdout
    assert "\x1b[" not in proc.stdout   # not a terminal: no colours


def test_simulate_csv(tmp_path, linear):
    path, system = linear
    out = tmp_path / "sim.csv"
    u = system.input_names[0]
    proc = cli("simulate", path, "--input", f"{u}=0.5", "--stop", "1", "--grid", "0.1", "--csv", out)
    assert proc.returncode == 0, proc.stderr
    lines = out.read_text().splitlines()
    assert lines[0] == ",".join(["time", *system.output_names])
    assert len(lines) == 12 and float(lines[-1].split(",")[0]) == pytest.approx(1.0)
    # the same to standard output
    proc2 = cli("simulate", path, "--input", f"{u}=0.5", "--stop", "1", "--grid", "0.1")
    assert proc2.stdout.splitlines() == lines


def test_simulate_input_file(tmp_path, linear):
    path, system = linear
    u = system.input_names[0]
    sig = tmp_path / "u.csv"
    sig.write_text(f"time,{u}\n0,0\n0.5,0\n0.5,1\n1,1\n")
    proc = cli("simulate", path, "--input", f"{u}={sig}", "--stop", "1", "--grid", "0.1")
    assert proc.returncode == 0, proc.stderr
    const = cli("simulate", path, "--input", f"{u}=0", "--stop", "1", "--grid", "0.1")
    assert proc.stdout.splitlines()[:6] == const.stdout.splitlines()[:6]     # same before the step at 0.5
    assert proc.stdout.splitlines()[-1] != const.stdout.splitlines()[-1]


def test_linearize_json(linear):
    path, system = linear
    proc = cli("linearize", path, "--at", "0", "--at", "0.5", "--json")
    assert proc.returncode == 0, proc.stderr
    doc = json.loads(proc.stdout)
    assert doc["times"] == [0.0, 0.5]
    nx, nu, ny = len(system.state_names), len(system.input_names), len(system.output_names)
    assert doc["states"] == list(system.state_names) and doc["inputs"] == list(system.input_names)
    assert doc["outputs"] == list(system.output_names)
    for m, shape in (("A", (nx, nx)), ("B", (nx, nu)), ("C", (ny, nx)), ("D", (ny, nu))):
        assert len(doc[m]) == 2 and all((len(M), len(M[0]) if M else 0) == shape for M in doc[m]), m


def test_robustness_json(tmp_path):
    trace = tmp_path / "trace.csv"
    trace.write_text("time,p\n" + "".join(f"{k * 0.5},{87.2 if k != 65 else 87.7}\n" for k in range(71)))
    proc = cli("robustness", "always[30,35] (p >= 87 and p <= 87.5)", "--trace", trace, "--json")
    assert proc.returncode == 0, proc.stderr
    doc = json.loads(proc.stdout)
    assert set(doc) == {"robustness", "critical_time", "critical_predicate", "critical_point"}
    assert doc["robustness"] == pytest.approx(-0.2)
    assert doc["critical_time"] == pytest.approx(32.5) and doc["critical_predicate"] == "p <= 87.5"
    text = cli("robustness", "always[30,35] (p >= 87 and p <= 87.5)", "--trace", trace)
    assert text.returncode == 0 and "robustness -0.2" in text.stdout


# -- run, check, replay --------------------------------------------------------------------------

RUN_KEYS = {"falsified", "robustness", "critical_time", "critical_predicate", "simulations", "linearizations",
            "wall_seconds", "counterexample"}


def test_run_json_contract(tmp_path, linear):
    spec = linear_spec(tmp_path, linear, f"always ({linear[1].output_names[0]} < 1000000)", budget=5)
    proc = cli("run", spec, "--json", "--seed", "3")
    assert proc.returncode == 0, proc.stderr
    doc = json.loads(proc.stdout)
    assert RUN_KEYS <= set(doc)
    assert doc["falsified"] is False and doc["simulations"] == 5 and doc["counterexample"] is None
    assert doc["seed"] == 3


def test_run_falsified_writes_artifacts(tmp_path, linear):
    spec = linear_spec(tmp_path, linear, f"always ({linear[1].output_names[0]} < -1000000)")
    out = tmp_path / "out"
    proc = cli("run", spec, "--json", "--out", out)
    assert proc.returncode == 0, proc.stderr
    doc = json.loads(proc.stdout)
    assert doc["falsified"] is True and doc["robustness"] < 0
    cex = Path(doc["counterexample"])
    assert cex.exists() and cex.parent == out / "lin" / "bound"
    result = json.loads((cex.parent / "result.json").read_text())
    assert result["verdict"] == "falsified" and result["fmu"]["sha256"] == linear[1].sha256
    assert {p.name for p in cex.parent.glob("*.png")} == {"inputs.png", "signals.png", "search.png"}
    replay = cli("replay", spec, cex, "--json")
    assert replay.returncode == 0, replay.stderr
    rdoc = json.loads(replay.stdout)
    assert rdoc["falsified"] is True and rdoc["robustness"] < 0
    assert {"robustness", "critical_time", "critical_predicate", "critical_point"} <= set(rdoc)


def test_run_inline_counterexample_without_out(tmp_path, linear):
    spec = linear_spec(tmp_path, linear, f"always ({linear[1].output_names[0]} < -1000000)")
    doc = json.loads(cli("run", spec, "--json").stdout)
    assert doc["falsified"] and doc["counterexample"]["time"][0] == 0.0
    assert set(doc["counterexample"]) == {"time", *linear[1].input_names}


def test_run_text_output_is_quiet_and_parsable(tmp_path, linear):
    spec = linear_spec(tmp_path, linear, f"always ({linear[1].output_names[0]} < 1000000)", budget=3)
    proc = cli("run", spec)
    assert proc.returncode == 0, proc.stderr
    assert proc.stderr == "" and "\x1b[" not in proc.stdout
    (line,) = proc.stdout.splitlines()
    fields = line.split("\t")
    assert fields[0] == "held" and fields[1] == "lin/bound" and "simulations=3" in fields


def test_method_typo_gets_a_suggestion(tmp_path, linear):
    spec = linear_spec(tmp_path, linear, f"always ({linear[1].output_names[0]} < 1000000)", budget=3)
    for command in ("run", "check"):
        proc = cli(command, spec, "--method", "sa+dg")
        assert_clean_error(proc, "unknown search method 'sa+dg' (did you mean 'sa+gd'?)")


def test_isolate_is_a_flag_that_keeps_the_spec_path(tmp_path, linear):
    spec = linear_spec(tmp_path, linear, f"always ({linear[1].output_names[0]} < 1000000)", budget=3)
    for argv in (("run", "--isolate", spec), ("check", "--isolate", "--isolate-timeout", "20", spec)):
        proc = cli(*argv, "--no-margin")
        assert proc.returncode == 0, proc.stderr
        assert proc.stdout.startswith("held\tlin/bound\t")


def test_verdict_junit_and_artifacts_use_the_spec_name(tmp_path, linear):
    spec = linear_spec(tmp_path, linear, f"always ({linear[1].output_names[0]} < -1000000)", name="named")
    other = spec.rename(tmp_path / "file_stem.toml")
    proc = cli("check", other, "--junit", tmp_path / "j.xml", "--out", tmp_path / "out", "--no-margin")
    assert proc.returncode == 1, proc.stderr
    assert proc.stdout.startswith("FALSIFIED\tnamed/bound\t")
    assert (tmp_path / "out" / "named" / "bound" / "counterexample.csv").is_file()
    assert 'name="named"' in (tmp_path / "j.xml").read_text()


def test_horizon_past_stop_time_is_one_note(tmp_path, linear):
    stop = float(linear[1].description.defaultExperiment.stopTime)
    spec = linear_spec(tmp_path, linear, f"always ({linear[1].output_names[0]} < 1000000)", budget=2)
    spec.write_text(spec.read_text().replace("horizon = 2.0", f"horizon = {stop + 2:g}"))
    proc = cli("run", spec, "--no-margin")
    assert proc.returncode == 0, proc.stderr
    notes = [ln for ln in proc.stderr.splitlines() if "stopTime" in ln]
    assert len(notes) == 1 and notes[0].startswith("fmu-falsify: note: ") and "not a limit" in notes[0]


def test_check_exit_codes_and_junit(tmp_path, linear):
    junitparser = pytest.importorskip("junitparser")
    y = linear[1].output_names[0]
    held = linear_spec(tmp_path, linear, f"always ({y} < 1000000)", budget=3, name="held")
    bad = linear_spec(tmp_path, linear, f"always ({linear[1].output_names[0]} < -1000000)", name="bad")
    broken = tmp_path / "broken.toml"
    broken.write_text('fmu = "nope.fmu"\n')

    proc = cli("check", held, "--junit", tmp_path / "held.xml")
    assert proc.returncode == 0, proc.stderr
    proc = cli("check", held, bad, "--junit", tmp_path / "bad.xml", "--out", tmp_path / "out")
    assert proc.returncode == 1, proc.stderr
    proc = cli("check", held, broken, "--junit", tmp_path / "broken.xml")
    assert_clean_error(proc, "broken.toml")
    assert "held\theld/bound" in proc.stdout

    xml = junitparser.JUnitXml.fromfile(str(tmp_path / "bad.xml"))
    cases = {(s.name, c.name): c for s in xml for c in s}
    assert set(cases) == {("held", "bound"), ("bad", "bound")}
    assert cases["held", "bound"].is_passed
    (failure,) = cases["bad", "bound"].result
    assert isinstance(failure, junitparser.Failure) and "falsified: robustness" in failure.message
    xml = junitparser.JUnitXml.fromfile(str(tmp_path / "broken.xml"))
    assert any(isinstance(r, junitparser.Error) for s in xml for c in s for r in c.result)


def test_replay_errors_name_file_row_column(tmp_path, linear):
    spec = linear_spec(tmp_path, linear, f"always ({linear[1].output_names[0]} < 1000000)")
    cols = ",".join(linear[1].input_names)
    zeros = ",".join("0" for _ in linear[1].input_names)
    bad = ",".join(["x", *("0" for _ in linear[1].input_names[1:])])
    cases = {
        "short.csv": (f"time,{cols}\n0,{zeros}\n1,{zeros}\n",
                      "row 3, column 1 ('time'): the signal ends at 1 s but the horizon is 2 s"),
        "cols.csv": ("time,zz\n0,0\n2,0\n", "row 1, column 2: 'zz' is not an input of the FMU"),
        "cell.csv": (f"time,{cols}\n0,{zeros}\n1,{bad}\n2,{zeros}\n", "row 3, column 2"),
    }
    for name, (text, message) in cases.items():
        p = tmp_path / name
        p.write_text(text)
        assert_clean_error(cli("replay", spec, p), str(p), message)
    assert_clean_error(cli("replay", spec, tmp_path / "missing.csv"), "missing.csv: no such file")


def test_replay_plot(tmp_path, linear):
    spec = linear_spec(tmp_path, linear, f"always ({linear[1].output_names[0]} < 1000000)")
    cex = tmp_path / "c.csv"
    cex.write_text("time," + ",".join(linear[1].input_names) + "\n"
                   + "0," + ",".join("0.5" for _ in linear[1].input_names) + "\n"
                   + "2," + ",".join("0.5" for _ in linear[1].input_names) + "\n")
    png = tmp_path / "replay.png"
    proc = cli("replay", spec, cex, "--plot", png)
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout.startswith("held\tlin/bound\trobustness ")
    assert png.read_bytes()[:4] == b"\x89PNG"


# -- bad input: exit 2, one message, no traceback -----------------------------------------------

def test_five_mistakes_in_one_run(tmp_path, linear):
    path, system = linear
    u, y = system.input_names[0], system.output_names[0]
    spec = tmp_path / "five.toml"
    spec.write_text(
        f'fmu = "{path}"\nhorizon = 2.0\ngrid = 0.01\nsede = 1\n\n'                    # 1 unknown key
        f"[inputs.{u}]\nrange = [1.0, -1.0]\n\n"                                        # 2 inverted range
        f"[inputs.{u}x]\nrange = [0.0, 1.0]\n\n"                                        # 3 unknown input
        f'[requirements.r1]\nformula = "always ({y} < 1 and and {y} > 0)"\n\n'           # 4 STL syntax
        f'[requirements.r2]\nformula = "always[0,5] ({y} < 1)"\n')                      # 5 horizon too short
    proc = cli("run", spec)
    assert_clean_error(proc, "5 problem(s)")
    body = [ln for ln in proc.stderr.splitlines() if ln.startswith(f"{spec}: ")]
    assert len(body) == 5, proc.stderr
    assert "sede: unknown key (did you mean 'seed'?)" in body[0]
    assert f"[inputs.{u}] range = [1.0, -1.0]: lower bound must be below upper" in proc.stderr
    assert f"the FMU has no input '{u}x' (did you mean '{u}'?)" in proc.stderr
    assert "[requirements.r1] formula: STL syntax error at line 1, column " in proc.stderr
    assert "needs a horizon of 5 s but the spec's horizon is 2 s" in proc.stderr


def test_bad_command_lines(tmp_path, linear):
    path, system = linear
    u = system.input_names[0]
    assert_clean_error(cli("info", tmp_path / "nope.fmu"), "nope.fmu: no such FMU file")
    assert_clean_error(cli("simulate", path, "--input", f"{u}x=1", "--stop", "1"),
                       f"the FMU has no input '{u}x' (did you mean '{u}'?)")
    assert_clean_error(cli("simulate", path, "--input", f"{u}=abc", "--stop", "1"),
                       "expected a number or a CSV")
    assert_clean_error(cli("simulate", path, "--stop", "-1"), "--stop")
    assert_clean_error(cli("simulate", path), "--stop")
    assert_clean_error(cli("run", tmp_path / "nope.toml"), "nope.toml: no such spec file")
    assert_clean_error(cli("robustness", "always (x >", "--trace", tmp_path / "t.csv"), "no such file")
    notfmu = tmp_path / "junk.fmu"
    notfmu.write_text("not a zip")
    assert_clean_error(cli("info", notfmu), "junk.fmu")
    spec = linear_spec(tmp_path, linear, f"always ({system.output_names[0]} < 1)")
    assert_clean_error(cli("run", spec, "--method", "sa-gd"), "sa-gd")
    assert_clean_error(cli("run", spec, "--max-sims", "0"), "--max-sims")


def test_debug_shows_traceback(tmp_path):
    proc = cli("--debug", "run", tmp_path / "nope.toml")
    assert proc.returncode == 2 and "Traceback" in proc.stderr


# -- experiment ---------------------------------------------------------------------------------

def test_experiment_table_and_resume(tmp_path, linear):
    spec = linear_spec(tmp_path, linear, f"always ({linear[1].output_names[0]} < 1000000)", budget=3)
    out = tmp_path / "exp"
    proc = cli("experiment", spec, "--methods", "ur,sa", "--runs", "2", "--workers", "1", "--out", out)
    assert proc.returncode == 0, proc.stderr
    assert "| lin" in proc.stdout or "| " in proc.stdout
    assert len((out / "results.jsonl").read_text().splitlines()) == 4
    again = cli("experiment", spec, "--methods", "ur,sa", "--runs", "2", "--workers", "1", "--out", out,
                "--resume", "--json")
    assert again.returncode == 0, again.stderr
    doc = json.loads(again.stdout)
    assert doc["skipped"] == 4 and doc["runs"] == 4
    assert_clean_error(cli("experiment", spec, "--methods", "ur,zz", "--runs", "1"), "unknown method 'zz'")


# -- acceptance: the steam condenser gate ---------------------------------------------------------

@pytest.mark.slow
def test_steam_condenser_gate_fails_and_replay_confirms(tmp_path, shipped_fmus):
    """check fails the gate on the paper's spec; replay confirms the counterexample; JUnit names it."""
    junitparser = pytest.importorskip("junitparser")
    spec = ROOT / "specs" / "steam_condenser.toml"
    junit, out = tmp_path / "junit.xml", tmp_path / "out"
    proc = cli("check", spec, "--junit", junit, "--out", out, timeout=1800)
    assert proc.returncode == 1, (proc.stdout, proc.stderr)
    assert proc.stdout.startswith("FALSIFIED\tsteam_condenser/pressure"), proc.stdout
    cex = out / "steam_condenser" / "pressure" / "counterexample.csv"
    assert cex.exists()
    replay = cli("replay", spec, cex, "--json")
    assert replay.returncode == 0, replay.stderr
    doc = json.loads(replay.stdout)
    assert doc["falsified"] is True and doc["robustness"] < 0
    xml = junitparser.JUnitXml.fromfile(str(junit))
    cases = [(s.name, c.name) for s in xml for c in s]
    assert cases == [("steam_condenser", "pressure")]
    assert xml.failures == 1 and xml.errors == 0
    # any FMI tool replays it: fmpy with its own CVode, from the CSV alone
    import fmpy
    import numpy as np

    from fmu_falsifier.stl import parse, robustness
    res = fmpy.simulate_fmu(str(shipped_fmus / "SteamCondenser.fmu"), input=fmpy.read_csv(str(cex)),
                            stop_time=35.0, output_interval=0.01, relative_tolerance=1e-10, output=["p"])
    times = np.arange(3501) * 0.01
    idx = np.searchsorted(res["time"], times - 1e-9)
    rob = robustness(parse("always[30,35] (p >= 87 and p <= 87.5)"), {"p": res["p"][idx]}, times=times)
    assert rob.value < 0 and rob.value == pytest.approx(doc["robustness"], abs=1e-5)


# -- a misbehaving FMU --------------------------------------------------------------------------

def faulty_spec(tmp_path: Path, fmu_path, lower: float) -> Path:
    spec = tmp_path / "faulty.toml"
    spec.write_text(f'fmu = "{fmu_path("FaultyError")}"\nhorizon = 1.0\n\n'
                    f'[inputs.w]\nrange = [{lower}, 1.0]\nparameterization = "hold"\ncontrol_points = 2\n\n'
                    '[requirements.r]\nformula = "always (y < 100)"\n\n'
                    '[search]\nmethod = "ur"\n\n[budget]\nmax_simulations = 6\n')
    return spec


def test_fmu_log_output_does_not_corrupt_json(tmp_path, fmu_path):
    """Some simulations fail (the FMU logs errors): stdout is still exactly the JSON document."""
    proc = cli("run", faulty_spec(tmp_path, fmu_path, 0.0), "--json", "--seed", "1")
    assert proc.returncode == 0, proc.stderr
    doc = json.loads(proc.stdout)
    assert doc["falsified"] is False and doc["simulations"] == 6


def test_every_simulation_failing_is_an_error_not_a_pass(tmp_path, fmu_path):
    junitparser = pytest.importorskip("junitparser")
    spec = faulty_spec(tmp_path, fmu_path, 0.95)          # every w > fault_threshold = 0.9: fmi2Error
    proc = cli("check", spec, "--junit", tmp_path / "j.xml")
    assert_clean_error(proc, "none of the 6 simulation(s) succeeded", "fmi2Error")
    xml = junitparser.JUnitXml.fromfile(str(tmp_path / "j.xml"))
    assert xml.errors == 1 and xml.failures == 0


def test_held_verdict_names_negatives_that_tight_tolerance_rejected():
    from fmu_falsifier.cli import verdict_line

    doc = {"falsified": False, "spec": "specs/maglev_arch1.toml", "requirement": "beta_003",
           "robustness": -0.0079, "confirmed_robustness": None, "critical_time": 5.36, "simulations": 150,
           "wall_seconds": 12.0, "stop_reason": "simulation budget of 150 spent",
           "unconfirmed": [{"index": 40, "value": -0.0079, "confirmed_value": 0.0031},
                           {"index": 77, "value": -0.0012, "confirmed_value": 0.0008}]}
    line = verdict_line(doc)
    assert line.startswith("held\tmaglev_arch1/beta_003")
    assert "unconfirmed=2 (negative with the search's solver only; best when re-simulated 0.0008)" in line
    del doc["unconfirmed"]
    assert "unconfirmed" not in verdict_line(doc)
