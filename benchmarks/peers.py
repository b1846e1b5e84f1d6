"""Our strategies against PSY-TaLiRo's UniformRandom and DualAnnealing on the same FMU, in one run.

PSY-TaLiRo (``psy-taliro`` 3.x) drives the FMU through our ``Problem.simulate`` as a black box: a
custom ``staliro.models.Model`` lifts its sample (piecewise-constant control points, PSY-TaLiRo's
own signal parameterization with fixed, evenly spaced times — it has no searched times) onto
our simulation grid, and a custom ``staliro.Specification`` scores the trace with our
``fmu_falsifier.stl.robustness``. Both sides get the same simulation budget per run, the same
run seeds (``campaign.run_seed``) and are scored the same way: a run counts as falsified only
when its negative robustness is confirmed by a tight-tolerance re-simulation (the spec's
``[confirmation]``), as our driver does. Everything runs sequentially in this one process.

    python benchmarks/peers.py                                   # SteamCondenser, 5 runs, 300 sims
    python benchmarks/peers.py --runs 10 --sims 1000 --methods ur,sa,sa+gd --out out/peers

Prints the campaign table (falsified, avg min robustness, avg time, avg and median simulations)
and writes the rows to ``--out`` as JSONL with ``table.md`` and ``table.json``.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np

ROOT = Path(__file__).resolve().parent.parent


def _problem_setup(spec_path: str):
    from fmu_falsifier.campaign import load_problem
    return load_problem(spec_path)


def staliro_run(problem: Any, optimizer_name: str, budget: int, seed: int,
                control_points: int) -> dict[str, Any]:
    """One PSY-TaLiRo run on ``problem``; the summary fields of a campaign row."""
    import staliro
    from staliro import models, optimizers, signals

    from fmu_falsifier.errors import FmuError
    from fmu_falsifier.problem import Candidate
    from fmu_falsifier.stl import robustness

    times = problem.times
    rel = times - times[0]
    horizon = float(rel[-1])
    names = problem.inputs.names
    lo, hi = problem.inputs.lower, problem.inputs.upper
    state: dict[str, Any] = {"sims": 0, "best": math.inf, "best_cand": None, "failed": 0}

    class FmuModel(models.Model):
        """Our FMU through ``Problem.simulate``: PSY-TaLiRo's signals sampled on our grid."""

        def simulate(self, inputs):
            w = np.vstack([np.asarray(inputs.signals[n].at_times(rel.tolist()), dtype=float) for n in names])
            w = np.clip(w, lo[:, None], hi[:, None])
            x0 = np.array([inputs.static[n] for n in problem.initial.names], dtype=float)
            cand = Candidate(x0, w, origin=f"psy-taliro:{optimizer_name}")
            state["sims"] += 1
            state["last"] = cand
            try:
                tr = problem.simulate(cand)
            except FmuError:
                state["failed"] += 1
                return models.Result(times=[0.0], states=[None], extra=None)
            sig = tr.signals()
            keys = list(sig)
            matrix = np.vstack([sig[k] for k in keys]).T
            return models.Result(times=tr.times.tolist(), states=[(keys, row) for row in matrix], extra=None)

    class OurRobustness(staliro.Specification):
        """The requirement scored by our monitor."""

        def evaluate(self, trace):
            states = list(trace.states)
            if states[0] is None:                    # a failed simulation cannot falsify
                value = math.inf
            else:
                keys = states[0][0]
                matrix = np.vstack([row for _, row in states])
                value = float(robustness(problem.requirement.formula, dict(zip(keys, matrix.T, strict=True)),
                                         times=np.asarray(list(trace.times))).value)
                if math.isnan(value):
                    value = math.inf
            if value < state["best"]:
                state["best"], state["best_cand"] = value, state["last"]
            return staliro.Result(value, None)

    sig_inputs = {n: signals.SignalInput(control_points=[(float(a), float(b))] * control_points,
                                         factory=signals.piecewise_constant)
                  for n, a, b in zip(names, lo, hi, strict=True)}
    static = {r.name: (r.lower, r.upper) for r in problem.initial.ranges}
    options = staliro.TestOptions(tspan=(0.0, horizon), signals=sig_inputs, static_inputs=static, runs=1,
                                  iterations=budget, seed=max(1, int(seed)))
    opt = (optimizers.UniformRandom(min_cost=0.0) if optimizer_name == "ur"
           else optimizers.DualAnnealing(min_cost=0.0))
    t0 = time.perf_counter()
    staliro.staliro(FmuModel(), OurRobustness(), opt, options)
    wall = time.perf_counter() - t0
    best, cand = state["best"], state["best_cand"]
    confirmed = None
    if cand is not None and best < 0:
        tight = problem.evaluate(cand, options=problem.confirmation_settings()[0])
        confirmed = tight.value if not tight.failed else None
    falsified = confirmed is not None and confirmed < 0
    return {"status": "ok", "error": None, "falsified": bool(falsified),
            "robustness": None if not math.isfinite(best) else float(best), "confirmed_robustness": confirmed,
            "simulations": state["sims"], "failed_simulations": state["failed"], "linearizations": 0,
            "wall_seconds": wall, "stop_reason": "falsified" if best < 0 else f"{budget} iterations"}


#: The optional dependencies this benchmark needs: (module, what to install).
OPTIONAL = (("staliro", "psy-taliro"),)


def missing_dependencies() -> list[str]:
    """The optional packages that are not importable (checked before any simulation runs)."""
    import importlib.util

    return [pkg for mod, pkg in OPTIONAL if importlib.util.find_spec(mod) is None]


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--spec", default=str(ROOT / "specs" / "steam_condenser.toml"))
    ap.add_argument("--runs", type=int, default=5)
    ap.add_argument("--sims", type=int, default=300, help="simulation budget per run")
    ap.add_argument("--seed", type=int, default=0, help="base seed (run i gets run_seed(seed, i))")
    ap.add_argument("--methods", default="ur,sa,sa+gd", help="our methods (registry names)")
    ap.add_argument("--peers", default="ur,da",
                    help="PSY-TaLiRo optimizers: ur (UniformRandom), da (DualAnnealing)")
    ap.add_argument("--control-points", type=int, default=12, help="PSY-TaLiRo control points per input")
    ap.add_argument("--out", default=str(ROOT / "out" / "peers"))
    args = ap.parse_args(argv)
    missing = missing_dependencies() if [p for p in args.peers.split(",") if p] else []
    if missing:
        sys.stderr.write(f"peers.py: error: the peer tools need {', '.join(missing)}, which is not installed: "
                         'pip install -e ".[peers]"\n')
        return 2

    from fmu_falsifier.budget import Budget
    from fmu_falsifier.campaign import Job, run_job, run_seed, summarize, table_markdown

    setup = _problem_setup(args.spec)
    problem = setup.problem
    spec_label = Path(args.spec).stem
    rows: list[dict[str, Any]] = []
    budget = Budget(max_simulations=args.sims)
    for method in [m for m in args.methods.split(",") if m]:
        for i in range(args.runs):
            job = Job(args.spec, method, i, run_seed(args.seed, i), budget)
            row = run_job(job)
            row["spec"] = spec_label
            row.pop("candidate", None)
            rows.append(row)
            print(f"ours {method:9s} run {i}: falsified={row['falsified']} rob={row['robustness']} "
                  f"sims={row['simulations']} {row['wall_seconds']:.1f}s", flush=True)
    labels = {"ur": "psy-taliro UniformRandom", "da": "psy-taliro DualAnnealing"}
    for peer in [p for p in args.peers.split(",") if p]:
        for i in range(args.runs):
            seed = run_seed(args.seed, i)
            row = {"spec": spec_label, "method": labels[peer], "run": i, "seed": seed}
            row.update(staliro_run(problem, peer, args.sims, seed, args.control_points))
            rows.append(row)
            print(f"peer {labels[peer]} run {i}: falsified={row['falsified']} rob={row['robustness']} "
                  f"sims={row['simulations']} {row['wall_seconds']:.1f}s", flush=True)
    table = summarize(rows)
    md = table_markdown(table)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    (out / "results.jsonl").write_text("".join(json.dumps(r) + "\n" for r in rows))
    (out / "table.md").write_text(md)
    (out / "table.json").write_text(json.dumps({"table": table, "runs": args.runs, "sims": args.sims,
                                                "spec": args.spec}, indent=1))
    print()
    print(f"{spec_label}: {args.runs} runs per method, budget {args.sims} simulations per run")
    print(md)
    return 0


if __name__ == "__main__":
    sys.exit(main())
