"""CC on two models: our FMU (the official Simulink semantics) against the Zélus port zlscheck searched.

zlscheck's CC figures (the anchors of CC1-CC5 in docs/arch-comp.md) were measured on its own port of
``cars.mdl`` (``cc_d.zls``), not on the Simulink model. The port integrates by explicit Euler at 0.01 s,
evaluates each chart's guard on that grid and switches the mode for the *next* step (a weak
transition), and its first step has a zero time step (``tstep = t -> t - pre t``), so every state is
held one extra step at t = 0. This script writes that port in numpy (vectorised over many inputs)
and compares it with ``ChasingCarsCS.fmu`` simulated by plain fmpy, on the requirements of
``specs/arch/cars_i2.toml``:

1. the four constant corners (throttle, brake each at 0 or 1 for 100 s), and
2. a scan of constant inputs on an N x N grid of [0, 1]^2: which fraction violates each requirement.

    python benchmarks/cc_zelus_port.py [--scan 21] [--doc docs/arch-comp.md]

A requirement that a corner violates on the port but not on the FMU is one a corner-first search
falls on in a few simulations on the port, and not on the official model.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _common import ROOT, fmu, write_block  # noqa: E402

from fmu_falsifier import load_spec  # noqa: E402
from fmu_falsifier.stl import parse, robustness  # noqa: E402

CHASING, KEEPING, BRAKING = 0, 1, 2
STEP, HORIZON = 0.01, 100.0
SPEC = ROOT / "specs" / "arch" / "cars_i2.toml"


def port(u1: np.ndarray, u2: np.ndarray, step: float = STEP, horizon: float = HORIZON) -> np.ndarray:
    """Positions ``(batch, samples, 5)`` of the Zélus port for constant inputs ``u1``, ``u2`` (batch,)."""
    n = int(round(horizon / step)) + 1
    batch = len(u1)
    y = np.tile([0.0, 10.0, 20.0, 30.0, 40.0], (batch, 1))
    v = np.zeros((batch, 5))
    mode = np.full((batch, 5), KEEPING)
    out = np.empty((batch, n, 5))
    for k in range(n):
        out[:, k] = y
        h = 0.0 if k == 0 else step                # the port's first step has tstep = 0
        dv, dy = np.empty_like(v), np.empty_like(y)
        dv[:, 0], dy[:, 0] = -u1 - u2 * v[:, 0], v[:, 0]
        gap = y[:, 1:] - y[:, :-1]
        m, vf = mode[:, 1:], v[:, 1:]
        dv[:, 1:] = np.select([m == CHASING, m == KEEPING], [1.0, 0.0], -vf)
        dy[:, 1:] = np.where(m == KEEPING, vf, -vf)
        nxt = m.copy()                             # guards on this step's gaps, effective next step
        nxt[(m == CHASING) & (gap <= 10)] = KEEPING
        nxt[(m == KEEPING) & (gap >= 15)] = CHASING
        nxt[(m == KEEPING) & (gap < 15) & (gap <= 5)] = BRAKING
        nxt[(m == BRAKING) & (gap >= 20)] = CHASING
        y, v = y + h * dy, v + h * dv
        mode[:, 1:] = nxt
    return out


def faithful(u1: float, u2: float) -> np.ndarray:
    """Positions ``(samples, 5)`` of ChasingCarsCS.fmu under plain fmpy for constant inputs."""
    from fmpy import simulate_fmu

    signal = np.array([(0.0, u1, u2), (HORIZON, u1, u2)], dtype=[("time", float), ("u1", float), ("u2", float)])
    r = simulate_fmu(str(fmu("ChasingCarsCS")), stop_time=HORIZON, output_interval=STEP, input=signal,
                     output=[f"y{i}" for i in range(1, 6)])
    return np.column_stack([r[f"y{i}"] for i in range(1, 6)])


def robustnesses(formulas: dict, positions: np.ndarray) -> dict[str, float]:
    times = np.arange(positions.shape[0]) * STEP
    signals = {f"y{i + 1}": positions[:, i] for i in range(5)}
    return {name: robustness(f, signals, times=times).value for name, f in formulas.items()}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--scan", type=int, default=21, metavar="N", help="N x N constant inputs (default 21; 0: none)")
    ap.add_argument("--doc", type=Path, help="also write the tables into this Markdown file (cc-port block)")
    args = ap.parse_args(argv)
    t0 = time.perf_counter()
    spec = load_spec(SPEC)
    formulas = {r.name: parse(r.formula) for r in spec.requirements}
    names = list(formulas)
    corners = [(0.0, 0.0), (0.0, 1.0), (1.0, 0.0), (1.0, 1.0)]
    ported = port(np.array([c[0] for c in corners]), np.array([c[1] for c in corners]))
    head = "| throttle, brake | model | " + " | ".join(names) + " |"
    lines = [head, "|" + "---|" * (len(names) + 2)]
    for i, (a, b) in enumerate(corners):
        for label, pos in (("FMU (fmpy)", faithful(a, b)), ("Zélus port", ported[i])):
            rob = robustnesses(formulas, pos)
            cells = " | ".join(f"**{rob[n]:+.3f}**" if rob[n] < 0 else f"{rob[n]:+.3f}" for n in names)
            lines.append(f"| {a:g}, {b:g} | {label} | {cells} |")
    text = "\n".join(lines) + "\n\nBold: violated."
    if args.scan > 0:
        levels = np.linspace(0.0, 1.0, args.scan)
        grid = [(a, b) for a in levels for b in levels]
        ported = port(np.array([g[0] for g in grid]), np.array([g[1] for g in grid]))
        bad = {"FMU (fmpy)": dict.fromkeys(names, 0), "Zélus port": dict.fromkeys(names, 0)}
        for i, (a, b) in enumerate(grid):
            for label, pos in (("FMU (fmpy)", faithful(a, b)), ("Zélus port", ported[i])):
                for n, r in robustnesses(formulas, pos).items():
                    bad[label][n] += r < 0
        scan = [f"| constant inputs violating ({args.scan} x {args.scan} grid) | " + " | ".join(names) + " |",
                "|" + "---|" * (len(names) + 1)]
        for label, count in bad.items():
            scan.append(f"| {label} | " + " | ".join(f"{count[n]} ({100 * count[n] / len(grid):.1f} %)"
                                                      for n in names) + " |")
        text += "\n\n" + "\n".join(scan)
    print(text)
    if args.doc is not None:
        command = "python benchmarks/cc_zelus_port.py" + (f" --scan {args.scan}" if args.scan != 21 else "")
        write_block(args.doc, "cc-port", text, command + f" --doc {args.doc}", 0.0)
    print(f"\n{time.perf_counter() - t0:.0f} s", file=sys.stderr)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
