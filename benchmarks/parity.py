"""Parity with fmpy: every shipped FMU, every recorded output, our simulation against fmpy's.

For each FMU in ``fmus/build`` (the shipped ones; the Faulty* variants and the large heat
rods excepted) and each input case below, ``FmuSystem.simulate`` with CVode (rtol 1e-12) and
with RK4 (one step per 0.01 s grid interval) is compared with ``fmpy.simulate_fmu``
(model exchange, CVode at relative tolerance 1e-12, the same output grid, the inputs held over
each grid interval as ours are; Maglev: RK4 with 10 steps per interval, see its note) on every
recorded signal: Real, Integer, Boolean (0/1) and
Enumeration outputs and the recorded discrete locals. Where the FMU also has co-simulation, its
``fmi2DoStep`` run on the same grid is compared with our model-exchange CVode run.

Usage::

    python benchmarks/parity.py            # prints the markdown table of docs/results.md
    python benchmarks/parity.py Quantizer  # only the FMUs named

The deviation of a signal is ``max |ours - fmpy|``; ``ratio`` is its largest value of
``|ours - fmpy| / (RTOL |fmpy| + FLOOR max(1, max |fmpy|))``: at most 1 means within tolerance.
``tests/test_parity.py`` asserts ratio <= 1 for every row (ME), using the cases defined here.
"""

from __future__ import annotations

import sys
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
FMU_DIR = ROOT / "fmus" / "build"
RTOL = 1e-6       # relative tolerance against fmpy
FLOOR = 1e-7      # absolute floor, times max(1, the signal's largest magnitude)
CS_RTOL = RTOL    # co-simulation (the FMU's own fmi2DoStep) against our model-exchange CVode run
DT = 0.01
TIGHT = dict(rtol=1e-12, atol=1e-14)


def _window(t: np.ndarray, inside: float, outside: float, a: float = 1.0, b: float = 2.5) -> np.ndarray:
    return np.where((t >= a) & (t < b), inside, outside)


@dataclass(frozen=True)
class Case:
    """One parity run: start values, inputs as functions of the grid, the horizon."""

    fmu: str
    label: str
    inputs: Callable[[np.ndarray], dict[str, np.ndarray]]
    start: dict | None = None
    horizon: float = 5.0
    substeps: int = 1          # RK4 steps per grid interval
    note: str = ""
    solvers: tuple[str, ...] | None = None   # our solvers compared, when not CVode and RK4


def _none(t: np.ndarray) -> dict[str, np.ndarray]:
    return {}


def _resonant(t: np.ndarray) -> dict[str, np.ndarray]:
    """+-300 N at MassSpringDamper's resonance (5 Hz)"""
    return {"f": 300.0 * np.where(np.sin(2 * np.pi * 5 * t + 0.3) >= 0, 1.0, -1.0)}


#: At least one non-trivial input signal for every FMU that has inputs (steps, windows, ramps).
CASES: tuple[Case, ...] = (
    Case("SteamCondenser", "Fs steps", lambda t: {"Fs": 4.0 - 0.01 * (t >= 1.0) + 0.005 * (t >= 3.0)}),
    Case("Maglev", "reference steps", lambda t: {"Ref": _window(t, 1.5, 1.0, 0.5, 2.0)}, horizon=1.2,
         substeps=10, note="the loop (a sampled NN controller that saturates) amplifies round-off: after "
         "about 1.3 s two CVode runs at rtol 1e-12 (fmpy's and ours) drift apart by more than 1e-6, so "
         "parity is claimed up to 1.2 s; its fast current needs RK4 steps of 1 ms"),
    Case("FnnNonlinear", "w window", lambda t: {"w": _window(t, 0.5, -0.3)}),
    Case("LinearTest", "two inputs", lambda t: {"u1": _window(t, 1.0, 0.0), "u2": np.round(np.sin(t), 2)}),
    Case("SampledTest", "r window", lambda t: {"r": _window(t, 1.0, 0.2)}),
    Case("HeatRod10", "cooling window", lambda t: {"T_c": _window(t, 20.0, 60.0)}),
    *(Case(name, "pushed", lambda t: {"F": np.where((t >= 1.2) & (t < 1.5), 15.0, 0.0)
                                      + np.where(t >= 3.2, 12.0, 0.0)})
      for name in ("BouncingBall", "BouncingBallOM")),   # OM: lazy indicators and outputs, state events
    Case("Thermostat", "warm spell", lambda t: {"T_amb": _window(t, 25.0, 10.0)}),
    Case("Quantizer", "steps", lambda t: {"u": _window(t, 1.3, 0.0) - 0.7 * (t >= 3.0)}),
    Case("Terminator", "flood", lambda t: {"q_in": _window(t, 1.8, 1.0)}),
    Case("StepEvents", "faster", lambda t: {"u": _window(t, 0.3, 0.0)}, {"x": 0.005}),
    Case("DiscreteController", "Real inputs", lambda t: {"r": _window(t, 1.5, 1.0),
                                                         "d": _window(t, 0.4, 0.0, 2.0, 3.5)}),
    Case("DiscreteController", "Integer/Boolean/Enumeration inputs and parameters",
         lambda t: {"r": _window(t, 1.5, 1.0) + 3.0 * _window(t, 1.0, 0.0, 3.2, 4.0),
                    "gain_mode": 1.0 + (t >= 1.5) + (t >= 3.0),
                    "enable": 1.0 - _window(t, 1.0, 0.0, 2.2, 2.8), "law_in": 2.0 - _window(t, 1.0, 0.0, 0.5, 4.0)},
         {"window": 2, "default_law": 1, "Kp": 0.8, "label": "parity run"}),
    Case("VanDerPol", "no inputs", _none, {"mu": 1.5}),
    Case("VanDerPolRef", "no inputs", _none, {"mu": 1.5},
         note="its outputs' partial derivatives are 0 (as the Reference-FMUs' VanDerPol's); the values are right"),
    # exporter-like FMUs (tests/test_exporter_fmus.py): the same equations behind OpenModelica's lazy
    # outputs, a failing and a lying fmi2GetDirectionalDerivative; the stateless OpenModelica-like ones
    *(Case(name, "resonant force", _resonant, horizon=2.0, substeps=10,
           note="omega = 31.6 rad/s: RK4 needs 1 ms steps for 1e-6")
      for name in ("MassSpringDamper", "MassSpringDamperOM", "MassSpringDamperDDError", "MassSpringDamperDDWrong")),
    Case("MultiInputOM", "u1 window", lambda t: {"u1": _window(t, 1.0, -0.5)}),
    Case("Add", "windows", lambda t: {"u1": _window(t, 1.0, 0.0), "u2": _window(t, 0.9, 0.1, 2.0, 3.0)}),
    Case("AddStrict", "windows", lambda t: {"u1": _window(t, 1.0, 0.0), "u2": _window(t, 0.9, 0.1, 2.0, 3.0)},
         note="no states, and even an empty SetContinuousStates is refused (as by the Reference-FMUs)"),
    Case("Ramp", "height 1.3", _none, {"height": 1.3}, horizon=1.0),
    Case("TankPI", "disturbance window", lambda t: {"d": _window(t, 0.1, -0.05)},
         note="the valve saturates inside the window (a kink of the right-hand side)"),
    Case("MassSpringSystemOM", "springs that change",
         lambda t: {"k1": _window(t, 1.2, 0.8), "m2": _window(t, 0.8, 1.2, 2.0, 4.0)},
         note="springs and masses as inputs (uncertain constants in its specs); OpenModelica-like lazy outputs"),
    # the ARCH-COMP AINNCS loops: no inputs, the network sampled every T from x(t_k), held (issue 30)
    Case("Airplane", "from its start", _none, horizon=2.0, substeps=2),
    Case("DoublePendulumLessRobust", "from its start", _none, horizon=1.0),
    Case("DoublePendulumMoreRobust", "from its start", _none, horizon=0.4),
    Case("SinglePendulum", "from its start", _none, horizon=1.0),
    Case("ACC", "from its start", _none, horizon=5.0),
    Case("TORA", "from its start", _none, horizon=20.0, substeps=5),
    Case("NnDenseTest", "w window", lambda t: {"w": _window(t, 0.5, -0.5, 0.2, 0.6)}, horizon=1.0,
         solvers=("cvode",), note="every activation of the runtime's network layer, in the continuous equations "
         "and sampled; its ReLU kinks in the right-hand side hold fixed-step RK4 to about 5e-7 (CVode only)"),
    Case("FuelControl", "pedal step", lambda t: {"u1": 8.0 + 50.0 * (t >= 1.0), "u2": np.full(len(t), 1000.0)},
         horizon=2.0, solvers=("cvode",), note="stiff near wide-open throttle (an eigenvalue near -2e4 1/s): "
         "RK4 needs 100 steps per 0.01 s (tests/test_events.py runs it so); a 10 ms float32 controller"),
    Case("AutoTrans", "kick-down and brake",
         lambda t: {"throttle": np.where(t < 4.0, 60.0, np.where(t < 6.0, 100.0, 10.0)),
                    "brake": _window(t, 200.0, 0.0, 7.0, 8.0)},
         horizon=10.0, solvers=("cvode",), note="gear shifts by a Stateflow-like chart ticking every 0.04 s, "
         "engine-speed limits and the standstill as state events; a lookup-table engine map; fixed-step RK4 "
         "converges at first order through the chart's ticks and the table's kinks "
         "(4e-4 mph at 0.01 s, 4e-5 at 1 ms): CVode only"),
    Case("ChasingCars", "throttle then brake", lambda t: {"u1": _window(t, 1.0, 0.2, 0.0, 2.0),
                                                          "u2": _window(t, 1.0, 0.0, 2.0, 5.0)},
         start={"y2": 16.0, "y3": 30.0, "y4": 42.0, "y5": 52.0},
         note="four follower charts whose guards are state events (start gaps 16, 14, 12, 10 m switch them "
         "within 5 s)"),
    Case("ChasingCarsZelus", "throttle then brake", lambda t: {"u1": _window(t, 1.0, 0.2, 0.0, 2.0),
                                                               "u2": _window(t, 1.0, 0.0, 2.0, 5.0)},
         note="zlscheck's port of the same benchmark: a discrete-time model (a time event every 0.01 s, no "
         "continuous states), so every solver gives the same trace"),
    Case("Dense1000", "u window", lambda t: {"u": _window(t, 1.0, -0.5, 0.05, 0.15)}, horizon=0.2,
         solvers=("rk4",), note="1,000 states, every derivative on every state: a short horizon and RK4 "
                                "only (a CVode run, fmpy's or ours, takes ~12 s on its dense 1000 x 1000 "
                                "finite-difference Jacobians)"),
)

#: FMUs whose co-simulation is not expected to agree with model exchange, and why
CS_NOT_COMPARABLE = {"AutoTrans": "its co-simulation is the benchmark's fixed step (RK4 at 0.01 s), first order "
                                  "through the chart's ticks and the engine map's kinks (about 4e-4 mph)",
                     "NnDenseTest": "its co-simulation is RK4 at 1 ms, which the ReLU kinks of its right-hand side "
                                    "hold to about 5e-7",
                     "StepEvents": "step events fire where the integrator's steps end; the co-simulation "
                                   "FMU's internal steps are not the harness's, so the switching differs",
                      **{name: "its co-simulation is explicit Euler at 1 ms, as OpenModelica's (about 4e-2 and "
                               "3e-4 from model exchange)" for name in ("MassSpringDamperOM", "MultiInputOM",
                                                                         "MassSpringSystemOM")}}

SKIP_PREFIXES = ("Faulty",)
SKIP = {"HeatRod100", "HeatRod1000"}  # same equations as HeatRod10, sizes for benchmarks/scale.py


def shipped(folder: Path = FMU_DIR) -> list[str]:
    """The FMUs parity is claimed for: every model-exchange FMU built into ``folder``."""
    from fmpy import read_model_description

    out = []
    for p in sorted(folder.glob("*.fmu")):
        if p.stem in SKIP or p.stem.startswith(SKIP_PREFIXES):
            continue
        if read_model_description(str(p)).modelExchange is not None:
            out.append(p.stem)
    return out


def fmpy_signal(times: np.ndarray, inputs: dict[str, np.ndarray]):
    """Our held inputs as fmpy's input table: at a jump the left value first, then the new one."""
    if not inputs:
        return None
    keys = list(inputs)
    rows = [(times[0], *(inputs[k][0] for k in keys))]
    for k in range(1, len(times)):
        if any(inputs[n][k] != inputs[n][k - 1] for n in keys):
            rows.append((times[k], *(inputs[n][k - 1] for n in keys)))
        rows.append((times[k], *(inputs[n][k] for n in keys)))
    return np.array(rows, dtype=[("time", float)] + [(k, float) for k in keys])


def fmpy_reference(path: Path, times: np.ndarray, inputs: dict[str, np.ndarray], names, start=None):
    """fmpy's model-exchange run on our grid (CVode, relative tolerance 1e-12)."""
    import contextlib
    import io

    import fmpy

    with contextlib.redirect_stdout(io.StringIO()):  # fmpy prints a warning per input not given
        return fmpy.simulate_fmu(str(path), fmi_type="ModelExchange", start_time=float(times[0]),
                                 stop_time=float(times[-1]), output_interval=float(times[1] - times[0]),
                                 relative_tolerance=1e-12, record_events=False, output=list(names),
                                 input=fmpy_signal(times, inputs), start_values=dict(start or {}))


@dataclass(frozen=True)
class Row:
    fmu: str
    case: str
    signal: str
    type: str
    deviation: dict[str, float]   # solver -> max |ours - reference|
    ratio: dict[str, float]       # solver -> max deviation / allowed (<= 1: within tolerance)
    rows: int


def _compare(ours, ref, name: str, rtol: float) -> tuple[float, float]:
    a, b = ours[name], np.asarray(ref[name], dtype=float)
    bound = rtol * np.abs(b) + FLOOR * max(1.0, float(np.abs(b).max()))
    diff = np.abs(a - b)
    return float(diff.max()), float((diff / bound).max())


def compare(case: Case, folder: Path = FMU_DIR, solvers=("cvode", "rk4"), cs: bool = True) -> list[Row]:
    """Every recorded signal of ``case``'s FMU: our runs against fmpy (and ME against CS)."""
    from fmpy import read_model_description

    from fmu_falsifier.fmu import FmuSystem

    path = folder / f"{case.fmu}.fmu"
    times = np.arange(int(round(case.horizon / DT)) + 1) * DT
    inputs = case.inputs(times)
    dev: dict[str, dict[str, float]] = {}
    ratio: dict[str, dict[str, float]] = {}
    with FmuSystem(path, interface="me") as system:
        names, types = system.output_names, {n: system.variables[n].type for n in system.output_names}
        ref = fmpy_reference(path, times, inputs, names, case.start)
        traces = {}
        for solver in solvers:
            tr = system.simulate(inputs, times, case.start, solver=solver,
                                 substeps=case.substeps if solver == "rk4" else 1, **TIGHT)
            if len(tr.times) != len(ref) or not np.allclose(ref["time"], tr.times, rtol=0, atol=1e-12):
                raise AssertionError(f"{case.fmu} ({case.label}, {solver}): fmpy recorded {len(ref)} rows, "
                                     f"we {len(tr.times)}")
            traces[solver] = tr
            for n in names:
                dev.setdefault(n, {})[solver], ratio.setdefault(n, {})[solver] = _compare(tr, ref, n, RTOL)
    has_cs = read_model_description(str(path)).coSimulation is not None
    me = traces.get("cvode", traces.get("rk4"))
    if cs and has_cs and case.fmu not in CS_NOT_COMPARABLE and me is not None:
        with FmuSystem(path, interface="cs") as cs_system:
            tr = cs_system.simulate(inputs, times, case.start)
        for n in names:
            if len(tr.times) == len(me.times):
                dev[n]["cs"], ratio[n]["cs"] = _compare(tr, {n: me[n]}, n, CS_RTOL)
    return [Row(case.fmu, case.label, n, types[n], dev[n], ratio[n], len(times)) for n in names]


def _fmt(v: float | None) -> str:
    return "—" if v is None else ("0" if v == 0 else f"{v:.1e}")


def main(argv: list[str]) -> int:
    wanted = set(argv)
    covered = {c.fmu for c in CASES}
    missing = [n for n in shipped() if n not in covered and not n.endswith(("CS", "NoDD", "NoState"))]
    if missing:
        print(f"no parity case for: {', '.join(missing)}", file=sys.stderr)
    print(f"| FMU | case | signal | type | CVode vs fmpy | RK4 vs fmpy | ratio (≤ 1 passes, RTOL {RTOL:g}, "
          f"floor {FLOOR:g}) | ME vs CS |")
    print("|---|---|---|---|---|---|---|---|")
    worst = 0.0
    for case in CASES:
        if wanted and case.fmu not in wanted:
            continue
        for r in compare(case, solvers=case.solvers or ("cvode", "rk4")):
            rmax = max(r.ratio.get(k, 0.0) for k in ("cvode", "rk4"))
            worst = max(worst, rmax)
            print(f"| {r.fmu} | {r.case} | {r.signal} | {r.type} | {_fmt(r.deviation.get('cvode'))} | "
                  f"{_fmt(r.deviation.get('rk4'))} | {rmax:.2g} | {_fmt(r.deviation.get('cs'))} |")
    print(f"\nworst ratio {worst:.3g} ({'all within tolerance' if worst <= 1 else 'OUT OF TOLERANCE'})")
    return 0 if worst <= 1 else 1


if __name__ == "__main__":
    sys.path.insert(0, str(ROOT))
    raise SystemExit(main(sys.argv[1:]))
