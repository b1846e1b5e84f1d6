"""CSV traces for ``fmu-falsify robustness FORMULA --trace CSV``: reading, errors, evaluation."""

from __future__ import annotations

import json
import subprocess
import sys

import numpy as np
import pytest

from fmu_falsifier.errors import SignalError, StlSyntaxError
from fmu_falsifier.stl import read_trace_csv, robustness_from_csv


def write(tmp_path, text: str):
    p = tmp_path / "trace.csv"
    p.write_text(text)
    return p


def test_read(tmp_path):
    p = write(tmp_path, '# made by hand\ntime,x,"a.b[1]"\n0,1.5,2\n0.5,-1,3e-1\n\n1.0,2,4\n')
    t, sig = read_trace_csv(p)
    np.testing.assert_array_equal(t, [0, 0.5, 1])
    assert list(sig) == ["x", "a.b[1]"]
    np.testing.assert_array_equal(sig["x"], [1.5, -1, 2])
    np.testing.assert_array_equal(sig["a.b[1]"], [2, 0.3, 4])


@pytest.mark.parametrize("text, words", [
    ("", "the file is empty; expected a header row 'time,<signal>,...'"),
    ("t,x\n0,1\n", "row 1, column 1: the first column must be 'time'"),
    ("time,x,x\n0,1,2\n", "row 1, column 3: 'x' repeats column 2"),
    ("time,x\n", "a header but no data rows"),
    ("time,x\n0,1\n1,abc\n", "row 3, column 2 ('x'): expected a number, found 'abc'"),
    ("time,x\n0,1\n1\n", "row 3: 1 cell(s), expected 2 (time,x)"),
    ("time,x\n0,1\n1,nan\n", "row 3, column 2 ('x'): expected a finite number, found 'nan'"),
    ("time,x\n0,1\n1,2\n1,3\n", "row 4, column 1 ('time'): times must increase (1 after 1)"),
    ("# comment\n\ntime,x\n0,1\n\n0,2\n", "row 6, column 1 ('time'): times must increase (0 after 0)"),
])
def test_errors_name_file_row_column(tmp_path, text, words):
    p = write(tmp_path, text)
    with pytest.raises(SignalError) as ei:
        read_trace_csv(p)
    assert str(ei.value).startswith(f"{p}: ")
    assert words in str(ei.value)


def test_missing_file(tmp_path):
    with pytest.raises(SignalError, match="nope.csv: no such file"):
        read_trace_csv(tmp_path / "nope.csv")


def test_robustness_from_csv(tmp_path):
    rows = "\n".join(f"{k},{87.2 if k != 32 else 87.6}" for k in range(36))
    p = write(tmp_path, "time,p\n" + rows + "\n")
    r = robustness_from_csv("always[30,35] (p >= 87 and p <= 87.5)", p)
    j = r.to_json()
    assert j["robustness"] == pytest.approx(-0.1)
    assert j["critical_time"] == 32.0
    assert j["critical_predicate"] == "p <= 87.5"
    assert j["critical_point"] == {"p": 87.5}


def test_robustness_from_csv_errors(tmp_path):
    p = write(tmp_path, "time,Pos,Ref\n0,1,1\n1,1,1\n")
    with pytest.raises(SignalError) as ei:
        robustness_from_csv("always abs(Poss - Ref) < 1", p)
    assert "did you mean 'Pos'" in str(ei.value) and str(p) in str(ei.value)
    closing = r"column 16: expected '\)' \(to close the '\(' at line 1, column 8\)"
    with pytest.raises(StlSyntaxError, match=closing):
        robustness_from_csv("always (Pos < 1", p)


VARIABLE_STEP = "time,y\n0,0\n0.3,0.3\n1.0,1.0\n1.0,5.0\n2.0,3.0\n"   # a solver's log: uneven, an event at 1.0


def test_a_variable_step_log_is_read_onto_a_uniform_grid(tmp_path):
    """Simulink and fmpy logs are uneven and repeat the time of an event; read onto a grid they are
    linear between rows and take the value after the step at the event (fmpy's input-table rule)."""
    p = tmp_path / "log.csv"
    p.write_text(VARIABLE_STEP)
    t, sig = read_trace_csv(p, grid=0.05)
    assert len(t) == 41 and t[-1] == pytest.approx(2.0)
    assert sig["y"][20] == 5.0 and sig["y"][19] == pytest.approx(0.95) and sig["y"][30] == pytest.approx(4.0)
    rob = robustness_from_csv("always (y <= 4.5)", p, grid=0.05)
    assert rob.value == pytest.approx(-0.5) and rob.critical_time == pytest.approx(1.0)
    assert robustness_from_csv("always[0,0.95] (y <= 1)", p, grid=0.05).value == pytest.approx(0.05)
    with pytest.raises(SignalError, match=r"row 5, column 1 \('time'\): times must increase .*--grid STEP"):
        robustness_from_csv("always (y <= 4.5)", p)
    p.write_text("time,y\n0,0\n0.3,0.3\n2.0,3.0\n")                 # uneven, no event
    with pytest.raises(SignalError, match="not uniform.*--grid STEP"):
        robustness_from_csv("always (y <= 4.5)", p)
    with pytest.raises(SignalError, match="at most"):
        read_trace_csv(p, grid=1e-9)


def test_the_robustness_command_reads_a_log_with_grid(tmp_path):
    p = tmp_path / "log.csv"
    p.write_text(VARIABLE_STEP)
    out = subprocess.run([sys.executable, "-m", "fmu_falsifier.cli", "robustness", "always (y <= 4.5)",
                          "--trace", str(p), "--grid", "0.05", "--json"], capture_output=True, text=True, timeout=60)
    assert out.returncode == 0, out.stderr
    assert json.loads(out.stdout)["robustness"] == pytest.approx(-0.5)
    bad = subprocess.run([sys.executable, "-m", "fmu_falsifier.cli", "robustness", "always (y <= 4.5)",
                          "--trace", str(p), "--grid", "-1"], capture_output=True, text=True, timeout=60)
    assert bad.returncode == 2 and "Traceback" not in bad.stderr and "--grid" in bad.stderr
