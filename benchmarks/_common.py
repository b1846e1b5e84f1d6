"""Shared set-up for the benchmark scripts: build the FMUs if needed, the paper's problems."""

from __future__ import annotations

import importlib.util
import re
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
FMUS = ROOT / "fmus" / "build"
SC_REQ = "always[30,35] (p >= 87 and p <= 87.5)"
FNN_REQ = "always((x1 < 0 and eventually[0,0.01] x1 > 0) -> eventually[0,7] always x1 < 0.1)"


def fmu(name: str) -> Path:
    path = FMUS / f"{name}.fmu"
    if not path.exists():
        spec = importlib.util.spec_from_file_location("fmus_build", ROOT / "fmus" / "build.py")
        mod = importlib.util.module_from_spec(spec)
        sys.modules["fmus_build"] = mod
        spec.loader.exec_module(mod)
        mod.build_all(FMUS)
    return path


def grid(horizon: float, dt: float = 0.01) -> np.ndarray:
    return np.round(np.arange(int(round(horizon / dt)) + 1) * dt, 10)


def sc_problem(fs: float = 4.0):
    from fmu_falsifier.fmu import FmuSystem
    from fmu_falsifier.problem import Problem, Requirement
    from fmu_falsifier.signals import InputRange, InputSpace

    return Problem(FmuSystem(fmu("SteamCondenser")), Requirement.parse(SC_REQ),
                   InputSpace((InputRange("Fs", 3.99, 4.01, fs),), grid(35.0)))


def best_of(f, repeat: int = 5) -> float:
    import time

    best = float("inf")
    for _ in range(repeat):
        t0 = time.perf_counter()
        f()
        best = min(best, time.perf_counter() - t0)
    return best


def write_block(path: Path, marker: str, text: str, command: str, seconds: float) -> None:
    """Replace the block between ``<!-- MARKER:start -->`` and ``<!-- MARKER:end -->`` of ``path``
    (or append it) with the command that made ``text``, its wall time and ``text``."""
    start, end = f"<!-- {marker}:start -->", f"<!-- {marker}:end -->"
    wall = f" ({seconds / 60:.0f} min wall)" if seconds else ""
    block = f"{start}\n\n`{command}`{wall}:\n\n{text}\n\n{end}"
    doc = path.read_text() if path.exists() else ""
    # a marker counts only on a line of its own: a page that quotes a marker (the option that writes
    # the block, in its own table) must keep the quote
    found = re.search(rf"^{re.escape(start)}$.*?^{re.escape(end)}$", doc, flags=re.M | re.S)
    if found:
        doc = doc[: found.start()] + block + doc[found.end():]
    else:
        doc = doc.rstrip() + "\n\n" + block + "\n"
    path.write_text(doc)
