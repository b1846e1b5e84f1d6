"""Artifacts: counterexample CSV (replayable by fmpy), its reader's errors, JUnit XML, result JSON, plots."""

from __future__ import annotations

import json

import numpy as np
import pytest

from fmu_falsifier.errors import SignalError
from fmu_falsifier.report import (
    CaseOutcome,
    hold_rows,
    read_counterexample,
    write_counterexample,
    write_junit,
)
from fmu_falsifier.trace import sample_table

TIMES = np.arange(501) * 0.01          # 5 s on a 0.01 s grid


def step_signal() -> np.ndarray:
    w = np.full((2, len(TIMES)), 1.0)
    w[0, 120:] = 2.0                       # a step at t = 1.2
    w[0, 300:] = -0.5                      # and at t = 3.0
    w[1] = np.where(TIMES < 2.5, 0.1, 0.2)
    return w


def test_hold_rows_duplicate_times_at_steps():
    t, v = hold_rows(TIMES, step_signal())
    assert t[0] == 0.0 and t[-1] == pytest.approx(5.0)
    steps = [1.2, 2.5, 3.0]
    for s in steps:
        assert np.sum(np.isclose(t, s)) == 2
    assert len(t) == 2 + 2 * len(steps)
    i = int(np.flatnonzero(np.isclose(t, 1.2))[0])
    assert v[0, i] == 1.0 and v[0, i + 1] == 2.0     # old value, then new value


def test_constant_signal_has_two_rows():
    t, v = hold_rows(TIMES, np.full((1, len(TIMES)), 4.0))
    assert list(t) == [0.0, pytest.approx(5.0)] and list(v[0]) == [4.0, 4.0]


def test_round_trip(tmp_path):
    w = step_signal()
    path = write_counterexample(tmp_path / "cex.csv", TIMES, ["a", "b"], w)
    assert path.read_text().splitlines()[0] == "time,a,b"
    back = read_counterexample(path, ["b", "a"], TIMES)          # columns found by name
    np.testing.assert_array_equal(back, w[::-1])


def test_free_form_round_trip(tmp_path):
    w = np.random.default_rng(1).uniform(-1, 1, (1, len(TIMES)))
    path = write_counterexample(tmp_path / "cex.csv", TIMES, ["w"], w)
    np.testing.assert_array_equal(read_counterexample(path, ["w"], TIMES), w)


def test_sample_table_interpolates_between_rows():
    t = np.array([0.0, 1.0, 1.0, 2.0])
    table = np.array([[0.0, 1.0, 5.0, 7.0]])
    out = sample_table(t, table, np.array([0.0, 0.5, 1.0, 1.5, 2.0]))
    np.testing.assert_allclose(out[0], [0.0, 0.5, 5.0, 6.0, 7.0])


@pytest.mark.parametrize("text, message", [
    ("", "the file is empty"),
    ("t,Fs\n0,4\n5,4\n", "row 1, column 1: the first column must be 'time', found 't'"),
    ("time,Fz\n0,4\n5,4\n", "row 1, column 2: 'Fz' is not an input of the FMU (did you mean 'Fs'?)"),
    ("time\n0\n5\n", "row 1: missing column(s) Fs"),
    ("time,Fs\n0,4\n2,abc\n5,4\n", "row 3, column 2 ('Fs'): expected a number, found 'abc'"),
    ("time,Fs\n0,4\n2,nan\n5,4\n", "row 3, column 2 ('Fs'): expected a finite number"),
    ("time,Fs\n0,4\n3,4\n2,4\n5,4\n", "row 4, column 1 ('time'): times must not decrease"),
    ("time,Fs\n0,4\n4,4\n", "row 3, column 1 ('time'): the signal ends at 4 s but the horizon is 5 s"),
    ("time,Fs\n1,4\n5,4\n", "row 2, column 1 ('time'): the signal starts at 1 s"),
    ("time,Fs\n0,4,1\n5,4\n", "row 2: 3 cell(s), expected 2"),
])
def test_reader_errors_name_file_row_column(tmp_path, text, message):
    p = tmp_path / "bad.csv"
    p.write_text(text)
    with pytest.raises(SignalError) as info:
        read_counterexample(p, ["Fs"], TIMES)
    assert str(info.value).startswith(f"{p}: ")
    assert message in str(info.value)


def test_reader_missing_file(tmp_path):
    with pytest.raises(SignalError, match="no such file"):
        read_counterexample(tmp_path / "nope.csv", ["Fs"], TIMES)


def test_junit_parses_with_a_standard_parser(tmp_path):
    junitparser = pytest.importorskip("junitparser")
    path = write_junit(tmp_path / "junit.xml", [
        CaseOutcome("sc", "pressure", "falsified", 1.5, "falsified: robustness -0.01 at t = 31 s", "details"),
        CaseOutcome("sc", "other", "held", 0.5, details="held within budget"),
        CaseOutcome("broken", "spec", "error", message="2 problem(s) in broken.toml"),
    ])
    xml = junitparser.JUnitXml.fromfile(str(path))
    cases = {(suite.name, case.name): case for suite in xml for case in suite}
    assert set(cases) == {("sc", "pressure"), ("sc", "other"), ("broken", "spec")}
    assert isinstance(cases["sc", "pressure"].result[0], junitparser.Failure)
    assert cases["sc", "pressure"].result[0].message.startswith("falsified: robustness -0.01")
    assert cases["sc", "other"].is_passed
    assert isinstance(cases["broken", "spec"].result[0], junitparser.Error)
    assert xml.tests == 3 and xml.failures == 1 and xml.errors == 1


# -- with a real FMU ------------------------------------------------------------------------------

@pytest.fixture(scope="module")
def linear(fmu_path):
    from fmu_falsifier.fmu import FmuSystem
    return FmuSystem(fmu_path("LinearTest"))


def test_fmpy_replays_the_counterexample(tmp_path, linear, fmu_path):
    """fmpy.simulate_fmu(input=read_csv(cex)) reproduces our simulation of the held signal."""
    import fmpy

    times = np.arange(301) * 0.01
    names = linear.input_names
    rng = np.random.default_rng(0)
    w = np.empty((len(names), len(times)))
    for i in range(len(names)):
        levels = rng.uniform(-1, 1, 6)
        w[i] = levels[np.minimum((times / 0.5).astype(int), 5)]
    ours = linear.simulate(dict(zip(names, w, strict=True)), times, solver="cvode", rtol=1e-10, atol=1e-12)
    path = write_counterexample(tmp_path / "cex.csv", times, names, w)
    signals = fmpy.read_csv(str(path))
    res = fmpy.simulate_fmu(str(fmu_path("LinearTest")), input=signals, stop_time=float(times[-1]),
                            output_interval=0.01, relative_tolerance=1e-10, solver="CVode",
                            output=[*linear.output_names, *linear.state_names])
    # fmpy records one row per output time; at a step it records the value before the event, we
    # the value after: the states are continuous and agree everywhere, outputs away from steps.
    idx = np.searchsorted(res["time"], times - 1e-9)
    np.testing.assert_allclose(res["time"][idx], times, atol=1e-9)
    for name in linear.state_names:
        np.testing.assert_allclose(res[name][idx], ours[name], atol=1e-6, rtol=1e-6, err_msg=name)
    steady = np.ones(len(times), bool)
    steady[1:] = np.all(w[:, 1:] == w[:, :-1], axis=0)
    assert (~steady).sum() >= 5
    for name in linear.output_names:
        np.testing.assert_allclose(res[name][idx][steady], ours[name][steady], atol=1e-6, rtol=1e-6,
                                   err_msg=name)


def test_result_document_and_plots(tmp_path, linear):
    """write_artifacts: JSON with verdict, versions, SHA-256 and spec; CSV; three PNG plots."""
    from fmu_falsifier.report import write_artifacts
    from fmu_falsifier.search.base import falsify
    from fmu_falsifier.spec import load_spec

    out_name = linear.output_names[0]
    spec_path = tmp_path / "lin.toml"
    inputs = "\n".join(f'[inputs.{n}]\nrange = [-1.0, 1.0]\nparameterization = "hold"\ncontrol_points = 4\n'
                       for n in linear.input_names)
    spec_path.write_text(f'fmu = "{linear.path}"\nhorizon = 3.0\ngrid = 0.01\nseed = 1\n{inputs}\n'
                         f'[requirements.bound]\nformula = "always ({out_name} < 0.05)"\n'
                         f'[search]\nmethod = "ur"\n[budget]\nmax_simulations = 20\n')
    spec = load_spec(spec_path)
    problem = spec.problem()
    result = falsify(problem, search=spec.strategy(), budget=spec.budget(), seed=1)
    art = write_artifacts(tmp_path / "out", spec, "bound", problem, result)
    doc = json.loads(art.result.read_text())
    assert doc["verdict"] in ("falsified", "not falsified")
    assert doc["fmu"]["sha256"] == linear.sha256 and len(doc["fmu"]["sha256"]) == 64
    assert {"fmpy", "fmu-falsifier", "numpy", "python"} <= set(doc["versions"])
    assert doc["spec"]["data"]["requirements"]["bound"]["formula"] == f"always ({out_name} < 0.05)"
    assert doc["seed"] == 1 and doc["simulations"] == result.simulations
    csv_name = doc["counterexample"] or doc["best_input"]
    assert (art.directory / csv_name).exists()
    for name in ("inputs", "signals", "search"):
        png = art.directory / f"{name}.png"
        assert png.exists() and png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
