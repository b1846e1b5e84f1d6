"""Small runs of the benchmark scripts (Maglev, check speed), so that what the results docs quote keeps running.

The real figures come from the full runs (``python benchmarks/maglev_arch.py --runs 50``); here each
script runs once, in a subprocess, on the FMUs the test session built.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent


@pytest.fixture(scope="module")
def maglev_built(shipped_fmus: Path) -> Path:
    """The shipped specs point to fmus/build/Maglev.fmu."""
    path = shipped_fmus / "Maglev.fmu"
    assert path.exists(), path
    return path


def script(*args: str, timeout: float = 300) -> subprocess.CompletedProcess:
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    return subprocess.run([sys.executable, *args], cwd=ROOT, env=env, capture_output=True, text=True,
                          timeout=timeout)


def test_the_arch_campaign_runs_the_shipped_spec_and_counts_by_the_benchmark_setting(maglev_built, tmp_path):
    out = tmp_path / "arch"
    done = script("benchmarks/maglev_arch.py", "--runs", "1", "--budget", "10", "--instances", "1",
                  "--requirements", "beta_003", "--workers", "1", "--out", str(out))
    assert done.returncode == 0, done.stderr
    (row,) = [json.loads(line) for line in (out / "results.jsonl").read_text().splitlines()]
    assert row["status"] == "ok" and row["method"] == "ur" and row["simulations"] <= 10
    entries = row["confirmations"]
    if row["falsified"]:   # the verdict is the first setting's: the benchmark's dopri5 at 1 ms
        assert entries[0]["solver"] == "dopri5" and entries[0]["step"] == pytest.approx(0.001)
        assert entries[0]["holds"] is True and row["confirmed_robustness"] < 0
        assert [e["solver"] for e in entries] == ["dopri5", "cvode", "rk4"]
    falsified = f"{int(row['falsified'])}/1"
    assert f"| 1 | 0.03 | ur | {falsified} |" in done.stdout
    again = script("benchmarks/maglev_arch.py", "--summarize", "--out", str(out))
    assert again.returncode == 0 and again.stdout == done.stdout     # the table is made from the file


def test_the_class_study_prints_a_row_per_class(maglev_built):
    done = script("benchmarks/maglev_arch.py", "--classes", "1", "--workers", "1")
    assert done.returncode == 0, done.stderr
    rows = [line for line in done.stdout.splitlines() if line.startswith("| 1 |") or line.startswith("| 2 |")]
    assert len(rows) == 9 + 6
    assert "correlation of RK4 and dopri5" in done.stdout and "correlation RK4 / dopri5 |" in done.stdout


def test_the_cs_gradient_table_runs_on_the_heat_rod(shipped_fmus):
    done = script("benchmarks/cs_gradient.py", "--smoke")
    assert done.returncode == 0, done.stderr
    rows = [line for line in done.stdout.splitlines() if line.startswith("| HeatRod10 (")]
    assert [r.split(" | ")[2] for r in rows] == ["impulse, 1 raise per input (unchecked)",
                                                 "escalated by the self-check (the search's)", "resumed perturbation"]
    for row in rows:   # the heat rod is linear along this trajectory: every gradient agrees
        assert float(row.split(" | ")[4]) >= 0.9999, row
    assert "(central differences, the reference) | 70 |" in done.stdout


def test_check_speed_alternates_check_and_fmpy_and_prints_the_profile(shipped_fmus):
    """benchmarks/check_speed.py --smoke: one alternation, the medians, the ratio and the --profile table."""
    done = script("benchmarks/check_speed.py", "--smoke")
    assert done.returncode == 0, done.stderr
    out = done.stdout
    assert "median: fmu-falsify check" in out and "one fmpy.simulate_fmu process" in out and "ratio" in out
    assert "where the time went (--profile)" in out
    for phase in ("import", "simulation", "jacobians", "confirmation", "margin", "other", "total"):
        assert f"\n{phase} " in out, phase


def test_reference_fmus_compares_each_fmu_of_a_folder_with_fmpy_and_prints_refusals(tmp_path):
    """benchmarks/reference_fmus.py on two FMI 3.0 twins and a clocked variant of one (its one-line refusal)."""
    import shutil
    import zipfile

    twins = ROOT / "fmus" / "build" / "fmi3"
    if not (twins / "VanDerPol.fmu").exists():
        pytest.skip("no FMI 3.0 twins built (python fmus/build.py)")
    for name in ("VanDerPol", "BouncingBall"):
        shutil.copy(twins / f"{name}.fmu", tmp_path / f"{name}.fmu")
    with zipfile.ZipFile(twins / "VanDerPol.fmu") as zin, zipfile.ZipFile(tmp_path / "Clocked.fmu", "w") as zout:
        for info in zin.infolist():
            data = zin.read(info.filename)
            if info.filename == "modelDescription.xml":
                data = data.replace(b"</ModelVariables>", b'<Clock name="tick" valueReference="90" causality="input" '
                                    b'intervalVariability="constant" intervalDecimal="0.1"/></ModelVariables>')
            zout.writestr(info, data)
    done = script("benchmarks/reference_fmus.py", str(tmp_path))
    assert done.returncode == 0, done.stderr
    rows = [line for line in done.stdout.splitlines() if line.startswith("| ") and "---" not in line][1:]
    by = {(r.split("|")[1].strip(), r.split("|")[2].strip()): r for r in rows}
    assert set(by) == {("BouncingBall", "me"), ("BouncingBall", "cs"), ("VanDerPol", "me"), ("VanDerPol", "cs"),
                       ("Clocked", "-")}, by
    assert all(r.rstrip(" |").endswith("agrees") for k, r in by.items() if k[0] != "Clocked"), rows
    assert "refused:" in by[("Clocked", "-")] and "clocked FMU (clocks: tick) not supported" in by[("Clocked", "-")]


def test_the_scale_adjoint_table_pairs_fmi2_and_fmi3_gradients(shipped_fmus, tmp_path):
    """``scale.py --fmi 3``: the FMI 2.0 discrete gradient and the FMI 3.0 twin's from stage points
    and fmi3GetAdjointDerivative, one adjoint call per stage, the same gradient to round-off."""
    out = tmp_path / "scale.json"
    done = script("benchmarks/scale.py", "--fmi", "3", "--sizes", "10", "--dense-horizon", "0", "--json", str(out))
    assert done.returncode == 0, done.stderr
    assert "FMI 3.0: adjoint derivatives" in done.stdout
    fmi2, fmi3 = json.loads(out.read_text())
    assert (fmi2["model"], fmi2["fmi"], fmi2["mode"]) == ("HeatRod10", "2.0", "discrete")
    assert (fmi3["fmi"], fmi3["mode"], fmi3["gradient_storage"]) == ("3.0", "adjoint", "adjoint")
    assert fmi3["jacobian_calls_per_point"] == 1 and fmi3["adjoint_calls"] >= fmi3["backward_stage_calls"] > 0
    assert fmi3["relative_difference"] <= 1e-12
    assert fmi3["critical_time"] == fmi2["critical_time"]


def test_the_network_loop_table_times_a_loop_against_numpy_and_checks_its_gradient(shipped_fmus):
    done = script("benchmarks/nn_loops.py", "--only", "single_pendulum", "--repeat", "1")
    assert done.returncode == 0, done.stderr
    (row,) = [line for line in done.stdout.splitlines() if line.startswith("SinglePendulum")]
    cells = row.split()
    assert float(cells[-1]) >= 0.999, row          # the sampled gradient's cosine against differences
    assert float(cells[-2]) > 0, row               # its cost in simulations
    bad = script("benchmarks/nn_loops.py", "--only", "pendulum")
    assert bad.returncode == 2 and "--only: unknown benchmark 'pendulum'" in bad.stderr


def test_the_smooth_gradient_table_runs_one_case(shipped_fmus):
    done = script("benchmarks/soft_gradient.py", "--seeds", "1", "--smooth", "on", "--no-margin",
                  "--cases", "mss0_free")
    assert done.returncode == 0, done.stderr
    rows = [line for line in done.stdout.splitlines() if line.startswith("mss0_free")]
    assert rows and all("smooth=on" in r and "falsified 1/1" in r for r in rows), done.stdout


def test_the_zelus_port_comparison_tells_the_two_cc_models_apart_at_a_corner(shipped_fmus):
    """zlscheck's CC5 anchor comes from its Euler port: there full throttle and brake violate CC5, on the FMU not."""
    done = script("benchmarks/cc_zelus_port.py", "--scan", "0")
    assert done.returncode == 0, done.stderr
    rows = {tuple(c.strip() for c in line.split("|")[1:3]): [c.strip().strip("*") for c in line.split("|")[3:-1]]
            for line in done.stdout.splitlines() if line.startswith("| 1, ")}
    names = ["CC1", "CC2", "CC3", "CC4", "CC5", "CCx"]
    fmu, ported = (dict(zip(names, map(float, rows[("1, 1", m)]), strict=True)) for m in ("FMU (fmpy)", "Zélus port"))
    assert fmu["CC5"] > 0.5 and ported["CC5"] < -0.2, (fmu, ported)       # +0.550 against -0.277
    full = dict(zip(names, map(float, rows[("1, 0", "FMU (fmpy)")]), strict=True))
    assert full["CC1"] == pytest.approx(-251.228, abs=1e-3)                 # the spec's CC1 at full throttle
