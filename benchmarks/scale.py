"""Scale benchmark (issue 15): what one simulation and one gradient cost on the heat rod, n = 10 ... 1000 cells.

Run: ``python benchmarks/scale.py [--json FILE] [--sizes 10,100,1000] [--modes discrete,continuous,continuous10]
[--jacobians coloured|dense|both] [--gradient-memory MB] [--budget-gb 4] [--force] [--repeat N]
[--fmi 2|3|both] [--dense-horizon 5] [--dense-grid 0.05]``

For each size n (the FMU ``HeatRod<n>`` of ``specs/heat_rod_<n>.toml``) and each gradient mode
(``discrete``: exact RK4 adjoint with the Jacobians at every stage; ``continuous``: the paper's costate
with Jacobians at every grid point; ``continuous10``: at every 10th) it measures, each in a child process of
its own that does only that (``resource.getrusage`` max RSS of the child):

* ``simulate_s``: one plain simulation of the 35 s horizon on the 0.01 s grid (best of ``--repeat``);
* ``gradient_s``: linearization + adjoint, i.e. the simulation with the Jacobians taken in the loop plus
  the backward pass, minus the plain simulation (what a gradient adds to the simulation a search
  has anyway); ``gradient_sims`` = ``gradient_s / simulate_s``;
* ``peak_mb``: the peak memory (MiB) of the child that computes one gradient (the child's baseline, the
  interpreter with numpy and the open FMU, is the ``simulate`` row's ``peak_mb``); ``estimate_mb`` and
  ``stored_mb`` are the estimate below and its stored-Jacobian part;
* ``jacobian_calls_per_point``: ``fmi2GetDirectionalDerivative`` calls per Jacobian: the number of
  column groups of the colouring (``FmuSystem.coloring``), or nx + nu without it (``--jacobians dense``);
* ``fd_gradient_sims``: what a one-sided finite-difference gradient would cost: one simulation per free
  input sample (and searchable start value), plus one.

Times are CPU seconds of the child (BLAS limited to one thread: the machine is shared; wall seconds are in
the JSON too). Each gradient runs with the harness's memory budget ``--gradient-memory`` (MB, default the
harness's 1000), which picks how the Jacobians are kept (``fmu.linear.jacobian_storage``: dense, sparse, or
recomputed segment by segment); the row's ``gradient_storage`` says which ran. Before a child runs, its
memory is estimated for that storage (``estimate_bytes``: stored Jacobians, backward-pass arrays, trace);
a mode whose estimate exceeds ``--budget-gb`` (GB of 10⁹ bytes) prints ``skipped: would need X GB``.
``--force`` runs it anyway; every child runs under an address-space limit of the budget plus
``AS_MARGIN_GB``, so an underestimate fails with a MemoryError instead of exhausting the machine.

The gradient is taken at a fixed candidate: the coolant at 20 degC, swinging between 10 and 30 degC with
the loop's ringing period (1.1 s) from 28 s on, so that the critical time t* lies near the end of the horizon
and the backward pass covers it all.

``--fmi 3`` (issue 24, "scale with adjoint derivatives") prints a second table instead, ``--fmi both`` (the
default) both tables, ``--fmi 2`` the first one only. Its rows come in pairs, per model: the discrete
gradient of the FMI 2.0 FMU (the first table's ``discrete`` row: stage Jacobians by directional derivatives,
the colouring where there is one, stored as the budget picks), then the one of its FMI 3.0 twin
(fmus/build/fmi3/) with the gradient storage ``adjoint`` (``fmu.adjoint_storage``: the run records each RK4
stage's point (t, x, u), the backward pass makes one ``fmi3GetAdjointDerivative`` call per stage). Models:
``HeatRod<n>`` for each ``--sizes`` n (35 s, 0.01 s, the candidate above) and ``Dense1000``
(fmus/Dense1000: 1000 states, every derivative depends on every state, so no colouring: the FMI 2.0 path
makes nx + nu = 1001 directional calls per stage, the adjoint one). Dense1000 runs on its default
experiment, 5 s on a 0.05 s grid (``--dense-horizon``, ``--dense-grid``; 0 s: no Dense1000 rows), not on
the heat rod's 35 s / 0.01 s: there the FMI 2.0 gradient would take 14,000 stage Jacobians of about 1 s each
(four hours; dense they would be 112 GB). Its requirement is ``DENSE_REQ`` and its candidate u ramps from
-1 to 1 (t* is the last grid point on the 5 s horizon). Columns besides the first table's:

* ``stored``: the stored part of the estimate (MiB): Jacobians, or the adjoint storage's stage points
  (``1 + nx + nu`` numbers per stage, no term in the nonzeros); ``est_mb``: ``adjoint_estimate_bytes``;
* ``calls/pt``: FMU calls per stage point of the gradient (FMI 2.0: directional calls per Jacobian;
  adjoint: 1); ``adj_calls``: ``fmi3GetAdjointDerivative`` calls in all, i.e. one per stage back from t*
  plus ``nx + ny`` for the dense Jacobian at t* when t* is not the last grid point (the run takes the
  last point's by directional derivatives);
* ``same/sim``: ``grad/sim`` against a plain simulation timed in the gradient's own child process, just
  before each repetition (the best of each): the same-process ratio, free of the variation between two
  processes (on this shared machine a child's plain simulation of HeatRod1000 took 0.23 to 0.47 s);
* ``us/call``: the adjoint pass's CPU time per adjoint call; ``us/eval``: the plain simulation's per
  derivative evaluation (4 per RK4 step), Python overhead included in both;
* ``rel_diff``: max |∂ρ/∂w (FMI 3.0 adjoint) − ∂ρ/∂w (FMI 2.0)| / max |∂ρ/∂w (FMI 2.0)|: the two exact
  gradients of the same RK4 simulation must agree to round-off;
* ``t*``: the critical time.
"""

from __future__ import annotations

import argparse
import importlib.util
import json
import os
import resource
import subprocess
import sys
import tempfile
import time
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np
from _common import FMUS, fmu, grid

from fmu_falsifier import Candidate, FmuSystem, Problem, load_spec, robustness
from fmu_falsifier.fmu.linear import jacobian_storage as js
from fmu_falsifier.gradients import gradient
from fmu_falsifier.problem import Requirement, SimulationOptions
from fmu_falsifier.signals import InputRange, InputSpace

ROOT = Path(__file__).resolve().parent.parent
GB = 1e9
AS_MARGIN_GB = 3.0          # interpreter, numpy/BLAS and the FMU map this much address space besides the data
#: mode name -> (Problem.simulate's linearize, adjoint mode, Jacobian stride)
MODES = {"discrete": ("stages", "discrete", 1), "continuous": ("grid", "continuous", 1),
         "continuous10": ("grid", "continuous", 10)}
#: the adjoint table's mode: the discrete gradient from stage points and fmi3GetAdjointDerivative
ADJOINT = "adjoint"
ALL_MODES = {**MODES, ADJOINT: ("stages", "discrete", 1)}
#: Dense1000's default experiment (fmus/Dense1000/generate.py): 0 ... 5 s, step 0.05 s
DENSE_HORIZON, DENSE_GRID = 5.0, 0.05
#: its requirement: with the ramp candidate (:func:`dense_candidate`) x1 is least at the last grid point
DENSE_REQ = "always x1 >= -0.05"
THREAD_VARS = ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS")


@dataclass(frozen=True)
class Sizes:
    """What the memory estimate needs to know about one FMU and grid."""

    points: int   # grid points
    nx: int
    nu: int
    ny: int
    substeps: int
    nnz: int | None = None   # nonzeros of [[A, B], [C, D]] kept by the colouring (None: no colouring)


def jacobian_count(mode: str, s: Sizes) -> int:
    _, _, stride = MODES[mode]
    steps = s.points - 1
    return steps * s.substeps * 4 if mode == "discrete" else steps // stride + 2


def storage_of(mode: str, s: Sizes, memory_mb: float) -> str:
    """The storage the harness picks for this gradient (``fmu.linear.jacobian_storage.choose_storage``)."""
    pattern = None if s.nnz is None else type("Pattern", (), {"nnz": s.nnz})()
    return js.choose_storage("auto", jacobian_count(mode, s), s.points - 1, s.nx, s.nx + s.ny, s.nx + s.nu,
                             pattern, memory_mb, can_recompute=mode == "discrete")


def stored_bytes(mode: str, s: Sizes, memory_mb: float = js.DEFAULT_MEMORY_MB) -> int:
    """The Jacobians the harness keeps along the trajectory for one gradient, in the storage it picks
    (recompute: one replayed segment, at most half the budget)."""
    storage = storage_of(mode, s, memory_mb)
    nnz = s.nnz if s.nnz is not None else (s.nx + s.ny) * (s.nx + s.nu)
    if storage == "recompute":
        return int(0.5 * memory_mb * js.MB)
    return js.stored_bytes(storage, jacobian_count(mode, s), s.nx + s.ny, s.nx + s.nu, nnz)


def estimate_bytes(mode: str, s: Sizes, memory_mb: float = js.DEFAULT_MEMORY_MB) -> int:
    """Memory of one gradient: the stored Jacobians, the backward pass's arrays, the trace."""
    storage = storage_of(mode, s, memory_mb)
    nnz = s.nnz if s.nnz is not None else (s.nx + s.ny) * (s.nx + s.nu)
    work = js.working_bytes(storage, s.points - 1, s.nx, nnz)
    if storage == "dense" and mode != "discrete":   # the interpolated Jacobian at every grid point
        work += s.points * (s.nx + s.ny) * (s.nx + s.nu) * 8
    trace = 8 * s.points * (s.nx + s.ny + 2 * s.nu)
    return stored_bytes(mode, s, memory_mb) + work + trace


def fmu_path(name: str, fmi: int = 2) -> Path:
    """The built FMU ``name``: FMI 2.0 in fmus/build/, its FMI 3.0 twin in fmus/build/fmi3/ (built if missing)."""
    path = fmu(name)   # builds the FMI 2.0 ones if this one is missing
    if fmi == 2:
        return path
    path = FMUS / "fmi3" / f"{name}.fmu"
    if not path.exists():
        spec = importlib.util.spec_from_file_location("fmus_build", ROOT / "fmus" / "build.py")
        mod = importlib.util.module_from_spec(spec)
        sys.modules["fmus_build"] = mod
        spec.loader.exec_module(mod)
        mod.build_all(FMUS, [name], versions=("3",))
    return path


def heat_rod_problem(n: int, dense: bool, memory_mb: float = js.DEFAULT_MEMORY_MB, fmi: int = 2,
                     storage: str = "auto") -> Problem:
    """The problem of ``specs/heat_rod_<n>.toml``, its FMU (FMI ``fmi``) opened with or without the
    column colouring, its gradients kept within ``memory_mb`` in ``storage``."""
    spec = load_spec(ROOT / "specs" / f"heat_rod_{n}.toml")
    path = fmu_path(f"HeatRod{n}", fmi)
    options = replace(spec.simulation, gradient_memory_mb=memory_mb, gradient_storage=storage)
    return Problem(FmuSystem(path, sparse_jacobians=not dense), spec.requirement().requirement(),
                   spec.input_space(), options=options, confirm_options=spec.confirmation,
                   name=spec.name)


def dense_problem(fmi: int, horizon: float = DENSE_HORIZON, dt: float = DENSE_GRID,
                  memory_mb: float = js.DEFAULT_MEMORY_MB, storage: str = "auto") -> Problem:
    """Dense1000 (FMI ``fmi``) on ``horizon`` seconds of the ``dt`` grid, RK4, ``DENSE_REQ``; its one
    input u in [-1, 1]."""
    inputs = InputSpace((InputRange("u", -1.0, 1.0, 0.5),), grid(horizon, dt))
    options = SimulationOptions(gradient_memory_mb=memory_mb, gradient_storage=storage)
    return Problem(FmuSystem(fmu_path("Dense1000", fmi)), Requirement.parse(DENSE_REQ), inputs,
                   options=options, name="dense1000")


def problem_of(job: dict) -> Problem:
    """The problem a job measures (``model``: ``heat_rod``, the default, or ``dense``)."""
    memory_mb = job.get("memory_mb", js.DEFAULT_MEMORY_MB)
    storage = ADJOINT if job["mode"] == ADJOINT else "auto"
    if job.get("model", "heat_rod") == "dense":
        return dense_problem(job.get("fmi", 2), job["horizon"], job["grid"], memory_mb, storage)
    return heat_rod_problem(job["n"], job["dense"], memory_mb, job.get("fmi", 2), storage)


def benchmark_candidate(problem: Problem) -> Candidate:
    """20 degC, then a square wave 10/30 degC with the loop's 1.1 s ringing period from 28 s on."""
    t = problem.times
    swing = np.where(np.sin(2 * np.pi * (t - 28.0) / 1.1) >= 0, 30.0, 10.0)
    w = np.where(t < 28.0, 20.0, swing)[None, :]
    return Candidate(problem.initial.nominal(), w, origin="benchmark")


def dense_candidate(problem: Problem) -> Candidate:
    """u ramping from -1 to 1 over the horizon (on the 5 s horizon x1 is least, the critical sample,
    at the last grid point: the backward pass covers the whole run)."""
    t = problem.times
    w = (-1.0 + 2.0 * (t - t[0]) / (t[-1] - t[0]))[None, :]
    return Candidate(problem.initial.nominal(), w, origin="benchmark")


def peak_rss_mb() -> float:
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0  # KiB on Linux


def timed(f, *args, **kwargs):
    """``f(*args, **kwargs)``, its CPU seconds and its wall seconds."""
    c0, w0 = time.process_time(), time.perf_counter()
    out = f(*args, **kwargs)
    return out, time.process_time() - c0, time.perf_counter() - w0


def child(job: dict) -> dict:
    """One measurement, in this (child) process: a plain simulation, or one gradient in one mode
    (``save``: write the gradient's ∂cost/∂w there, for the parent's comparison of two gradients)."""
    problem = problem_of(job)
    cand = (dense_candidate if job.get("model") == "dense" else benchmark_candidate)(problem)
    repeat = max(1, int(job["repeat"]))
    if job["mode"] == "simulate":
        best = (np.inf, np.inf)
        for _ in range(repeat):
            _, cpu, wall = timed(problem.simulate, cand)
            best = min(best, (cpu, wall))
        return {"simulate_s": best[0], "simulate_wall_s": best[1], "peak_mb": peak_rss_mb()}
    linearize, mode, stride = ALL_MODES[job["mode"]]
    best, plain = None, np.inf
    for _ in range(repeat):
        # a plain simulation in this process too, right before: the same-process baseline of grad/sim
        plain_trace, plain_cpu, _ = timed(problem.simulate, cand)
        plain = min(plain, plain_cpu)
        del plain_trace
        trace, lin_cpu, lin_wall = timed(problem.simulate, cand, linearize=linearize, stride=stride)
        rob = robustness(problem.requirement.formula, trace)
        grad, adj_cpu, adj_wall = timed(gradient, trace, rob, mode=mode)
        run = {"linearized_simulation_s": lin_cpu, "adjoint_s": adj_cpu,
               "linearized_simulation_wall_s": lin_wall, "adjoint_wall_s": adj_wall,
               "critical_time": float(trace.times[grad.critical_index]), "robustness": float(rob.value),
               "gradient_storage": grad.storage}
        stages = trace.stages
        if stages is not None and getattr(stages, "adjoint", None) is not None:
            # fmi3GetAdjointDerivative calls: one per stage back from t*, and the terminal Jacobian's
            run["adjoint_calls"] = stages.adjoint.calls
            run["stage_evaluations"] = 4 * int(stages.substeps) * (len(trace.times) - 1)
            run["backward_stage_calls"] = 4 * int(stages.substeps) * int(grad.critical_index)
        if best is None or lin_cpu + adj_cpu < best["linearized_simulation_s"] + best["adjoint_s"]:
            best = run
            if job.get("save"):
                np.save(job["save"], grad.dw)
        del trace, rob, grad, stages  # the next repetition must not see this one's arrays in its peak
    best["peak_mb"] = peak_rss_mb()
    best["same_process_simulate_s"] = plain
    return best


def _limit_address_space(limit: int):
    def apply() -> None:
        resource.setrlimit(resource.RLIMIT_AS, (limit, limit))
    return apply


def run_child(job: dict, limit_bytes: int, timeout: float) -> dict:
    """Run :func:`child` in a fresh interpreter under an address-space limit; its JSON, or an ``error``."""
    env = dict(os.environ, **{v: "1" for v in THREAD_VARS})
    try:
        proc = subprocess.run([sys.executable, str(Path(__file__).resolve()), "--child", json.dumps(job)],
                              capture_output=True, text=True, env=env, timeout=timeout,
                              preexec_fn=_limit_address_space(limit_bytes))
    except subprocess.TimeoutExpired:
        return {"error": f"timed out after {timeout:g} s"}
    if proc.returncode != 0:
        lines = proc.stderr.strip().splitlines()
        return {"error": lines[-1] if lines else f"exit status {proc.returncode}"}
    return json.loads(proc.stdout.strip().splitlines()[-1])


def sizes_of(problem: Problem) -> Sizes:
    s = problem.system
    pattern = s.sparse_pattern
    return Sizes(len(problem.times), len(s.state_names), len(s.input_names), len(s.output_names),
                 int(problem.options.substeps), None if pattern is None else pattern.nnz)


def measure(n: int, modes: list[str], dense_options: list[bool], budget: int, force: bool, repeat: int,
            timeout: float, memory_mb: float = js.DEFAULT_MEMORY_MB) -> list[dict]:
    """The rows of one size n."""
    limit = int(budget + AS_MARGIN_GB * GB)
    rows = []
    for dense in dense_options:
        problem = heat_rod_problem(n, dense)
        sz = sizes_of(problem)
        coloring = problem.system.coloring
        calls = sz.nx + sz.nu if coloring is None else len(coloring.groups)
        free = int(np.prod(problem.inputs.shape)) + len(problem.initial.names)
        problem.system.close()
        base = {"n": n, "jacobians": "dense" if dense else "coloured", "jacobian_calls_per_point": calls,
                "fd_gradient_sims": free + 1}
        sim = run_child({"n": n, "dense": dense, "mode": "simulate", "repeat": max(repeat, 3)}, limit, timeout)
        if "error" in sim:
            raise SystemExit(f"n = {n}: the plain simulation failed: {sim['error']}")
        rows.append({**base, "mode": "simulate", "simulate_s": sim["simulate_s"], "gradient_s": None,
                     "gradient_sims": None, "peak_mb": sim["peak_mb"], "estimate_mb": None,
                     "simulate_wall_s": sim["simulate_wall_s"]})
        print(format_row(rows[-1]), flush=True)
        for mode in modes:
            est = estimate_bytes(mode, sz, memory_mb)
            stored = stored_bytes(mode, sz, memory_mb)
            row = {**base, "mode": mode, "simulate_s": sim["simulate_s"], "gradient_s": None,
                   "gradient_sims": None, "peak_mb": None, "estimate_mb": est / 2 ** 20,
                   "stored_mb": stored / 2 ** 20, "gradient_storage": storage_of(mode, sz, memory_mb)}
            if est > budget and not force:
                row["skipped"] = f"would need {est / GB:.1f} GB (stored Jacobians {stored / GB:.1f} GB)"
            else:
                res = run_child({"n": n, "dense": dense, "mode": mode, "repeat": repeat, "memory_mb": memory_mb},
                                limit, timeout)
                if "error" in res:
                    row["failed"] = res["error"]
                else:
                    extra = res["linearized_simulation_s"] - sim["simulate_s"] + res["adjoint_s"]
                    row.update(res, gradient_s=extra, gradient_sims=extra / sim["simulate_s"])
            rows.append(row)
            print(format_row(row), flush=True)
    return rows


HEADER = (f"{'n':>5} {'mode':<13} {'jacobians':<9} {'simulate_s':>10} {'gradient_s':>10} {'grad/sim':>8} "
          f"{'peak_mb':>8} {'est_mb':>8} {'calls/pt':>8} {'fd_sims':>8} storage")


def format_row(r: dict) -> str:
    def num(v, fmt):
        width = int(fmt.split(".")[0])
        return format(v, fmt) if v is not None else "-".rjust(width)

    text = (f"{r['n']:>5} {r['mode']:<13} {r['jacobians']:<9} {num(r['simulate_s'], '10.3f')} "
            f"{num(r['gradient_s'], '10.2f')} {num(r['gradient_sims'], '8.2f')} {num(r['peak_mb'], '8.0f')} "
            f"{num(r['estimate_mb'], '8.0f')} {r['jacobian_calls_per_point']:>8} {r['fd_gradient_sims']:>8} "
            f"{r.get('gradient_storage') or '-'}")
    for key in ("skipped", "failed"):
        if key in r:
            text += f"   {key}: {r[key]}"
    return text


def adjoint_stored_bytes(s: Sizes) -> int:
    """The ``adjoint`` storage's stage points: ``(t, x, u)`` per RK4 stage (no Jacobian)."""
    return 8 * 4 * s.substeps * (s.points - 1) * (1 + s.nx + s.nu)


def adjoint_estimate_bytes(s: Sizes) -> int:
    """Memory of one gradient from stage points: the points, the two dense terminal Jacobians
    ``[[A, B], [C, D]]`` (the run's at the last grid point, the adjoint's at t*), the trace."""
    terminal = 2 * 8 * (s.nx + s.ny) * (s.nx + s.nu)
    trace = 8 * s.points * (s.nx + s.ny + 2 * s.nu)
    return adjoint_stored_bytes(s) + terminal + trace + 8 * 16 * (s.nx + s.nu)


def measure_adjoint(model: str, n: int, budget: int, force: bool, repeat: int, timeout: float,
                    memory_mb: float, horizon: float, dt: float, scratch: Path) -> list[dict]:
    """The adjoint table's rows of one model: the FMI 2.0 discrete gradient (stored Jacobians, the
    colouring where there is one) and the FMI 3.0 twin's from stage points and
    fmi3GetAdjointDerivative, with the relative difference of the two gradients."""
    limit = int(budget + AS_MARGIN_GB * GB)
    label = "Dense1000" if model == "dense" else f"HeatRod{n}"
    rows, ref = [], None
    for fmi, mode in ((2, "discrete"), (3, ADJOINT)):
        job = {"model": model, "n": n, "dense": False, "fmi": fmi, "horizon": horizon, "grid": dt,
               "memory_mb": memory_mb}
        problem = problem_of({**job, "mode": mode})
        sz = sizes_of(problem)
        coloring = problem.system.coloring
        calls = 1 if mode == ADJOINT else sz.nx + sz.nu if coloring is None else len(coloring.groups)
        free = int(np.prod(problem.inputs.shape)) + len(problem.initial.names)
        span = float(problem.times[-1] - problem.times[0])
        problem.system.close()
        if mode == ADJOINT:
            est, stored, storage = adjoint_estimate_bytes(sz), adjoint_stored_bytes(sz), ADJOINT
        else:
            est, stored = estimate_bytes("discrete", sz, memory_mb), stored_bytes("discrete", sz, memory_mb)
            storage = storage_of("discrete", sz, memory_mb)
        row = {"model": label, "states": sz.nx, "fmi": f"{fmi}.0", "mode": mode, "horizon_s": span, "grid_s": dt,
               "jacobian_calls_per_point": calls, "fd_gradient_sims": free + 1, "simulate_s": None,
               "gradient_s": None, "gradient_sims": None, "peak_mb": None, "estimate_mb": est / 2 ** 20,
               "stored_mb": stored / 2 ** 20, "gradient_storage": storage}
        sim = run_child({**job, "mode": "simulate", "repeat": max(repeat, 3)}, limit, timeout)
        if "error" in sim:
            row["failed"] = f"the plain simulation: {sim['error']}"
        elif est > budget and not force:
            row.update(simulate_s=sim["simulate_s"], simulate_peak_mb=sim["peak_mb"],
                       skipped=f"would need {est / GB:.1f} GB (stored {stored / GB:.1f} GB)")
        else:
            row.update(simulate_s=sim["simulate_s"], simulate_wall_s=sim["simulate_wall_s"],
                       simulate_peak_mb=sim["peak_mb"])
            save = scratch / f"{label}-fmi{fmi}.npy"
            res = run_child({**job, "mode": mode, "repeat": repeat, "save": str(save)}, limit, timeout)
            if "error" in res:
                row["failed"] = res["error"]
            else:
                extra = res["linearized_simulation_s"] - sim["simulate_s"] + res["adjoint_s"]
                row.update(res, gradient_s=extra, gradient_sims=extra / sim["simulate_s"])
                plain = res["same_process_simulate_s"]
                row["same_process_gradient_sims"] = \
                    (res["linearized_simulation_s"] - plain + res["adjoint_s"]) / plain
                if res.get("adjoint_calls"):
                    row["us_per_adjoint_call"] = 1e6 * res["adjoint_s"] / res["adjoint_calls"]
                    row["us_per_stage_evaluation"] = 1e6 * sim["simulate_s"] / res["stage_evaluations"]
                g = np.load(save)
                if fmi == 2:
                    ref = g
                elif ref is not None:
                    row["relative_difference"] = float(np.abs(g - ref).max() / max(np.abs(ref).max(), 1e-300))
        rows.append(row)
        print(format_adjoint_row(row), flush=True)
    return rows


ADJOINT_HEADER = (f"{'model':<11} {'fmi':<3} {'mode':<8} {'storage':<9} {'simulate_s':>10} {'gradient_s':>10} "
                  f"{'grad/sim':>8} {'same/sim':>8} {'peak_mb':>7} {'est_mb':>7} {'stored':>7} {'calls/pt':>8} "
                  f"{'adj_calls':>9} "
                  f"{'us/call':>7} {'us/eval':>7} {'rel_diff':>8} {'t*':>6}")


def format_adjoint_row(r: dict) -> str:
    def num(key, fmt):
        width = int(fmt.split(".")[0].rstrip("d"))
        v = r.get(key)
        return format(v, fmt) if v is not None else "-".rjust(width)

    text = (f"{r['model']:<11} {r['fmi']:<3} {r['mode']:<8} {r.get('gradient_storage') or '-':<9} "
            f"{num('simulate_s', '10.3f')} {num('gradient_s', '10.2f')} {num('gradient_sims', '8.2f')} "
            f"{num('same_process_gradient_sims', '8.2f')} "
            f"{num('peak_mb', '7.0f')} {num('estimate_mb', '7.0f')} {num('stored_mb', '7.0f')} "
            f"{r['jacobian_calls_per_point']:>8} {num('adjoint_calls', '9d')} {num('us_per_adjoint_call', '7.1f')} "
            f"{num('us_per_stage_evaluation', '7.1f')} {num('relative_difference', '8.1e')} "
            f"{num('critical_time', '6.2f')}")
    for key in ("skipped", "failed"):
        if key in r:
            text += f"   {key}: {r[key]}"
    return text


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--json", type=Path, help="write the rows to this file")
    ap.add_argument("--sizes", default="10,100,1000", help="cells n, comma-separated (FMUs HeatRod<n>)")
    ap.add_argument("--modes", default=",".join(MODES), help=f"gradient modes among {', '.join(MODES)}")
    ap.add_argument("--jacobians", choices=("coloured", "dense", "both"), default="coloured",
                    help="Jacobians by the column colouring (default), one column per call, or both")
    ap.add_argument("--budget-gb", type=float, default=4.0, help="memory budget of one gradient (GB)")
    ap.add_argument("--gradient-memory", type=float, default=js.DEFAULT_MEMORY_MB, metavar="MB",
                    help="the harness's gradient memory budget (MB): picks dense, sparse or recompute storage")
    ap.add_argument("--force", action="store_true", help="run modes whose estimate exceeds the budget")
    ap.add_argument("--repeat", type=int, default=1, help="gradients per mode, the best counts (simulations: 3+)")
    ap.add_argument("--timeout", type=float, default=3600.0, help="seconds per child process")
    ap.add_argument("--fmi", choices=("2", "3", "both"), default="both",
                    help="2: the FMI 2.0 heat-rod table; 3: the adjoint table (FMI 3.0 twins and their FMI 2.0 "
                         "references, the --sizes heat rods and Dense1000); both (default)")
    ap.add_argument("--dense-horizon", type=float, default=DENSE_HORIZON, metavar="S",
                    help="Dense1000's horizon in the adjoint table (default: its default experiment's 5 s; 0: no rows)")
    ap.add_argument("--dense-grid", type=float, default=DENSE_GRID, metavar="S", help="Dense1000's grid step")
    ap.add_argument("--child", help=argparse.SUPPRESS)
    args = ap.parse_args(argv)
    if args.child:
        print(json.dumps(child(json.loads(args.child))))
        return 0
    try:
        sizes = [int(s) for s in args.sizes.split(",") if s.strip()]
    except ValueError:
        ap.error(f"--sizes {args.sizes!r}: expected comma-separated integers such as 10,100,1000")
    for n in sizes:
        if not (ROOT / "specs" / f"heat_rod_{n}.toml").exists():
            ap.error(f"--sizes: no specs/heat_rod_{n}.toml (the heat rod FMUs are built for n = 10, 100, 1000)")
    modes = [m.strip() for m in args.modes.split(",") if m.strip()]
    bad = [m for m in modes if m not in MODES]
    if bad:
        ap.error(f"--modes: unknown mode(s) {', '.join(bad)}; expected some of {', '.join(MODES)}")
    dense = {"coloured": [False], "dense": [True], "both": [False, True]}[args.jacobians]
    rows = []
    if args.fmi in ("2", "both"):
        print("HeatRod<n>, 35 s on a 0.01 s grid (3501 input samples), RK4; CPU seconds, one BLAS thread")
        print(HEADER, flush=True)
        for n in sizes:
            rows += measure(n, modes, dense, int(args.budget_gb * GB), args.force, args.repeat, args.timeout,
                            args.gradient_memory)
    if args.fmi in ("3", "both"):
        models = [("heat_rod", n, 35.0, 0.01) for n in sizes]
        if args.dense_horizon > 0:
            models.append(("dense", 1000, args.dense_horizon, args.dense_grid))
        dense_grid = f", Dense1000 {args.dense_horizon:g} s / {args.dense_grid:g} s" if args.dense_horizon > 0 else ""
        print(f"\nFMI 3.0: adjoint derivatives. The discrete gradient of the FMI 2.0 FMU (stored Jacobians) "
              f"and of its FMI 3.0 twin (stage points, fmi3GetAdjointDerivative); HeatRod<n> 35 s / 0.01 s"
              f"{dense_grid}; RK4; CPU seconds, one BLAS thread")
        print(ADJOINT_HEADER, flush=True)
        with tempfile.TemporaryDirectory(prefix="scale-") as scratch:
            for model, n, horizon, dt in models:
                rows += measure_adjoint(model, n, int(args.budget_gb * GB), args.force, args.repeat, args.timeout,
                                        args.gradient_memory, horizon, dt, Path(scratch))
    if args.json:
        args.json.parent.mkdir(parents=True, exist_ok=True)
        args.json.write_text(json.dumps(rows, indent=1) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
