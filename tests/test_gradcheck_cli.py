"""``fmu-falsify gradcheck``, run as a real subprocess on the shipped specs and real FMUs."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from fmu_falsifier.gradients.verify import GradcheckResult

ROOT = Path(__file__).resolve().parent.parent


def cli(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "fmu_falsifier.cli", *map(str, args)], cwd=ROOT,
                          capture_output=True, text=True, timeout=900)


@pytest.mark.parametrize("spec, mode, variables", [("specs/steam_condenser.toml", "discrete", 3501),
                                                    ("specs/steam_condenser_cs.toml", "perturbation", 175)])
def test_gradcheck_passes_on_steam_condenser(shipped_fmus, spec, mode, variables):
    proc = cli("gradcheck", spec, "--json", "--directions", "6")
    assert proc.returncode == 0, proc.stderr
    doc = json.loads(proc.stdout)
    assert doc["ok"] is True
    (check,) = doc["checks"]
    assert check["mode"] == mode and check["variables"] == variables
    assert check["directions"] == 6 and not check["coordinates"]
    assert check["cosine"] >= 0.999 and check["difference_simulations"] == 12
    if mode == "perturbation":
        assert 1 < check["gradient_simulations"] <= 175 / 2 + 1
    else:
        assert check["gradient_simulations"] == 1


def test_gradcheck_text_and_mode_override(shipped_fmus):
    proc = cli("gradcheck", "specs/steam_condenser.toml", "--mode", "continuous", "--directions", "3",
               "--requirement", "pressure")
    assert proc.returncode == 0, proc.stderr
    first, second = proc.stdout.splitlines()
    assert first.startswith("pressure: gradient OK: cosine ") and "over 3 directions (threshold 0.95)" in first
    assert "mode continuous" in second and "central differences 6" in second


def test_gradcheck_bad_input_is_one_line(shipped_fmus):
    proc = cli("gradcheck", "specs/steam_condenser.toml", "--requirement", "presure")
    assert proc.returncode == 2 and "Traceback" not in proc.stderr
    assert "presure" in proc.stderr and "pressure" in proc.stderr
    proc = cli("gradcheck", "specs/steam_condenser.toml", "--directions", "0")
    assert proc.returncode == 2 and "positive integer" in proc.stderr
    proc = cli("gradcheck", "specs/steam_condenser.toml", "--mode", "perturbation")
    assert proc.returncode == 2 and "co-simulation" in proc.stderr and "Traceback" not in proc.stderr


def test_verdict_names_an_untrustworthy_gradient():
    r = GradcheckResult("continuous", "robustness", 0.42, 0.9, 8, False, 100, 1.0, 16, 0.95,
                        np.ones(8), np.ones(8))
    assert not r.ok
    assert r.verdict.startswith("gradient NOT trustworthy: cosine 0.4200000 over 8 directions is below 0.95")
    assert r.as_dict()["ok"] is False
