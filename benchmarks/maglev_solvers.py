"""Maglev with each model-exchange solver: wall time, dopri5's step statistics, agreement with a tight CVode.

    python benchmarks/maglev_solvers.py [--repeat 3] [--json OUT]

Ref constant 1.0, 40 s on the 0.01 s grid. Settings: rk4 with one step per grid interval, rk4 at
1 ms, dopri5 at 1 ms pieces with rtol 1e-3 / atol 1e-6 (Simulink's ode45 run of the ARCH model:
its 1 ms zero-order hold makes ode45 step at most 1 ms), cvode at rtol 1e-3 and at 1e-10. Wall time
is the best of ``--repeat`` runs (the FMU is opened once). Then: dopri5's rejected steps and
largest accepted error ratio, and max |Pos − Pos_cvode(rtol 1e-12)| over [0, 1.5] s for each setting
(the loop is chaotic later: differences grow about 1e3 times per 0.5 s).
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _common import fmu, grid  # noqa: E402

from fmu_falsifier.fmu import FmuSystem  # noqa: E402

SETTINGS = {
    "rk4 1 step/grid": dict(solver="rk4", substeps=1),
    "rk4 1 ms": dict(solver="rk4", substeps=10),
    "dopri5 1 ms rtol 1e-3 atol 1e-6": dict(solver="dopri5", substeps=10, rtol=1e-3, atol=1e-6),
    "cvode rtol 1e-3 atol 1e-6": dict(solver="cvode", rtol=1e-3, atol=1e-6),
    "cvode rtol 1e-10 atol 1e-12": dict(solver="cvode", rtol=1e-10, atol=1e-12),
}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--horizon", type=float, default=40.0)
    ap.add_argument("--json", metavar="OUT")
    args = ap.parse_args()
    system = FmuSystem(fmu("Maglev"))
    times = grid(args.horizon)
    ref_in = {"Ref": np.ones(len(times))}
    pos = system.output_names.index("Pos")
    tight = system.simulate(ref_in, times, solver="cvode", rtol=1e-12, atol=1e-14)
    early = times <= 1.5 + 1e-9
    rows = {}
    for name, kw in SETTINGS.items():
        best = float("inf")
        for _ in range(args.repeat):
            t0 = time.perf_counter()
            tr = system.simulate(ref_in, times, **kw)
            best = min(best, time.perf_counter() - t0)
        diff = float(np.abs(tr.outputs[pos, early] - tight.outputs[pos, early]).max())
        rows[name] = {"wall_s": best, "max_abs_dPos_0_1.5": diff, "dopri5": tr.info.get("dopri5")}
        extra = f"  {tr.info['dopri5']}" if "dopri5" in tr.info else ""
        print(f"{name:34s} {best:8.3f} s   max|Pos - Pos_cvode1e-12| on [0,1.5] = {diff:.3g}{extra}")
    if args.json:
        Path(args.json).write_text(json.dumps(rows, indent=1), encoding="utf-8")


if __name__ == "__main__":
    main()
