"""Run the real ``fmu-falsify`` CLI in a subprocess (``python -m fmu_falsifier.cli``), for the tests."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent


def cli(*args: object, cwd: Path | None = None, timeout: float = 900,
        env: dict[str, str] | None = None) -> subprocess.CompletedProcess:
    """The CLI with ``args``, from ``cwd`` (default: the repository), with extra ``env`` variables."""
    return subprocess.run([sys.executable, "-m", "fmu_falsifier.cli", *map(str, args)], cwd=cwd or ROOT,
                          capture_output=True, text=True, timeout=timeout,
                          env=None if env is None else {**os.environ, **env})


def one_error_line(proc: subprocess.CompletedProcess) -> str:
    """The one ``fmu-falsify: error:`` line of a run that exited 2 without a traceback."""
    assert proc.returncode == 2, (proc.returncode, proc.stdout, proc.stderr)
    assert "Traceback" not in proc.stderr, proc.stderr
    lines = [ln for ln in proc.stderr.splitlines() if ln.startswith("fmu-falsify: error: ")]
    assert len(lines) == 1, proc.stderr
    return lines[0]
