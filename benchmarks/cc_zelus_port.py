"""CC on two models: our FMU (the official Simulink semantics) against the Zélus port zlscheck searched.

zlscheck's CC figures (the anchors of CC1-CC5 in docs/arch-comp.md) were measured on its own port of
``cars.mdl`` (``cc_d.zls``), not on the Simulink model. The port integrates by explicit Euler at 0.01 s,
evaluates each chart's guard on that grid and switches the mode for the *next* step (a weak
transition), and its first step has a zero time step (``tstep = t -> t - pre t``), so every state is
held one extra step at t = 0. This script writes that port in numpy (vectorised over many inputs)
and compares it with ``ChasingCarsCS.fmu`` simulated by plain fmpy, on the requirements of
``specs/arch/cars_i2.toml``:

1. the four constant corners (throttle, brake each at 0 or 1 for 100 s), and
2. a scan of constant inputs on an N x N grid of [0, 1]^2: which fraction violates each requirement;
3. zlscheck's own counterexamples of CC4 and CC5 (its ARCH-COMP 2020 dumps, :data:`ZLSCHECK`): the
   transcription is checked against the trajectory zlscheck recorded, then each input is replayed on
   both models.

    python benchmarks/cc_zelus_port.py [--scan 21] [--doc docs/arch-comp.md] [--write-seeds DIR]

``--write-seeds DIR`` writes each zlscheck input as a replayable CSV, for ``fmu-falsify replay`` or
``fmu-falsify run --warm-start``.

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

#: zlscheck's counterexamples (github.com/ismailbennani/zlscheck_arch20_counterexamples,
#: bench_results/cc/dump_cc4_online_UR_GD_Classic/dump_1_2fd46e.csv and dump_cc5_.../dump_0_4e1264.csv):
#: the input as (time of the first step of a new value, throttle, brake), and a few recorded rows
#: (time, y1..y5) of the port's trajectory to check the transcription against
ZLSCHECK = {
    "CC4": {"file": "dump_cc4_online_UR_GD_Classic/dump_1_2fd46e.csv",
            "input": [(0.0, 0.0402461, 0.51656), (10.01, 0.00437497, 0.518124), (15.01, 0.0825365, 0.513443),
                      (20.01, 0.0, 0.519868), (25.01, 0.142802, 0.511189), (30.01, 0.0, 0.522352),
                      (35.01, 0.192201, 0.507903), (40.01, 0.0, 0.526253), (45.01, 0.233236, 0.503806),
                      (50.01, 0.0, 0.530978)],
            "rows": [(10.0, -0.628365, 10, 20, 30, 40), (50.0, -6.33992, 4.2862, 19.8515, 30, 40),
                     (90.0, -7.15007, 4.2369, 19.9841, 29.8933, 40),
                     (99.99, -7.15007, 4.8844, 16.021, 31.9406, 40)]},
    "CC5": {"file": "dump_cc5_online_UR_GD_Classic/dump_0_4e1264.csv",
            "input": [(0.0, 0.638882, 0.982007), (60.01, 0.48642, 1.0), (70.01, 0.318383, 1.0),
                      (90.01, 0.123194, 1.0)],
            "rows": [(10.0, -5.8369, 9.1999, 20, 30, 40), (50.0, -31.8604, -16.7277, -7.7037, 4.9213, 20.4595),
                     (90.0, -49.9336, -36.5282, -23.9559, -15.3816, 0.4202),
                     (99.99, -51.3615, -38.7441, -24.1869, -16.0456, -1.4793)]},
}

CHASING, KEEPING, BRAKING = 0, 1, 2
STEP, HORIZON = 0.01, 100.0
SPEC = ROOT / "specs" / "arch" / "cars_i2.toml"


def port(u1: np.ndarray, u2: np.ndarray, step: float = STEP, horizon: float = HORIZON) -> np.ndarray:
    """Positions ``(batch, samples, 5)`` of the Zélus port for inputs ``u1``, ``u2``: ``(batch,)`` constants
    or ``(batch, samples)`` signals (the value of each step)."""
    n = int(round(horizon / step)) + 1
    batch = len(u1)
    u1, u2 = (np.broadcast_to(np.asarray(u, float).reshape(batch, -1), (batch, n)) for u in (u1, u2))
    y = np.tile([0.0, 10.0, 20.0, 30.0, 40.0], (batch, 1))
    v = np.zeros((batch, 5))
    mode = np.full((batch, 5), KEEPING)
    out = np.empty((batch, n, 5))
    for k in range(n):
        out[:, k] = y
        h = 0.0 if k == 0 else step                # the port's first step has tstep = 0
        dv, dy = np.empty_like(v), np.empty_like(y)
        dv[:, 0], dy[:, 0] = -u1[:, k] - u2[:, k] * v[:, 0], v[:, 0]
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


def hold_table(pieces: list[tuple[float, float, float]]) -> np.ndarray:
    """An fmpy input table of piecewise-constant ``(start, u1, u2)`` pieces: a step is two rows at its time."""
    rows = [pieces[0]]
    for (t, a, b), before in zip(pieces[1:], pieces, strict=False):
        rows += [(t, before[1], before[2]), (t, a, b)]
    rows.append((HORIZON, pieces[-1][1], pieces[-1][2]))
    return np.array(rows, dtype=[("time", float), ("u1", float), ("u2", float)])


def faithful(u1: float, u2: float, pieces: list[tuple[float, float, float]] | None = None) -> np.ndarray:
    """Positions ``(samples, 5)`` of ChasingCarsCS.fmu under plain fmpy for constant inputs (or ``pieces``)."""
    from fmpy import simulate_fmu

    signal = hold_table(pieces or [(0.0, u1, u2)])
    r = simulate_fmu(str(fmu("ChasingCarsCS")), stop_time=HORIZON, output_interval=STEP, input=signal,
                     output=[f"y{i}" for i in range(1, 6)])
    return np.column_stack([r[f"y{i}"] for i in range(1, 6)])


def robustnesses(formulas: dict, positions: np.ndarray) -> dict[str, float]:
    times = np.arange(positions.shape[0]) * STEP
    signals = {f"y{i + 1}": positions[:, i] for i in range(5)}
    return {name: robustness(f, signals, times=times).value for name, f in formulas.items()}


def zlscheck_table(formulas: dict) -> str:
    """zlscheck's counterexamples replayed on the port (checked against its own recorded rows) and on the FMU."""
    names = list(formulas)
    lines = ["| zlscheck counterexample | model | " + " | ".join(names) + " |", "|" + "---|" * (len(names) + 2)]
    times = np.round(np.arange(int(round(HORIZON / STEP)) + 1) * STEP, 10)
    for req, d in ZLSCHECK.items():
        pieces = d["input"]
        at = [max(i for i, p in enumerate(pieces) if p[0] <= t + 1e-9) for t in times]
        u1 = np.array([[pieces[i][1] for i in at]])
        u2 = np.array([[pieces[i][2] for i in at]])
        ported = port(u1, u2)[0]
        off = max(float(np.abs(ported[int(round(r[0] / STEP))] - np.array(r[1:])).max()) for r in d["rows"])
        for label, pos in ((f"Zélus port (recorded trajectory within {off:.1g} m)", ported),
                           ("FMU (fmpy)", faithful(0.0, 0.0, pieces))):
            rob = robustnesses(formulas, pos)
            cells = " | ".join(f"**{rob[n]:+.4f}**" if rob[n] < 0 else f"{rob[n]:+.4f}" for n in names)
            lines.append(f"| {req}: `{d['file']}` | {label} | {cells} |")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--scan", type=int, default=21, metavar="N", help="N x N constant inputs (default 21; 0: none)")
    ap.add_argument("--doc", type=Path, help="also write the tables into this Markdown file (cc-port block)")
    ap.add_argument("--write-seeds", type=Path, metavar="DIR",
                    help="write zlscheck's inputs as replayable CSVs (zlscheck_CC4.csv, zlscheck_CC5.csv) into DIR")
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
    text += "\n\n" + zlscheck_table(formulas)
    print(text)
    if args.write_seeds is not None:
        args.write_seeds.mkdir(parents=True, exist_ok=True)
        for req, d in ZLSCHECK.items():
            path = args.write_seeds / f"zlscheck_{req}.csv"
            table = hold_table(d["input"])
            path.write_text("time,u1,u2\n" + "".join(f"{t!r},{a!r},{b!r}\n" for t, a, b in table.tolist()))
            print(f"wrote {path}", file=sys.stderr)
    if args.doc is not None:
        command = "python benchmarks/cc_zelus_port.py" + (f" --scan {args.scan}" if args.scan != 21 else "")
        write_block(args.doc, "cc-port", text, command + f" --doc {args.doc}", 0.0)
    print(f"\n{time.perf_counter() - t0:.0f} s", file=sys.stderr)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
