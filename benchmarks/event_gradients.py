"""Does the event-aware gradient matter? Gradient descent on ``specs/bouncing_ball.toml`` with and
without the costate jumps at the bounces (issue 14, item 4).

Run: ``python benchmarks/event_gradients.py [--runs 20] [--budget 150] [--no-jumps | --jumps-only] [--spec PATH]``.
Each run starts the descent (``gd``, exact discrete mode, signed-robustness cost) from a random
candidate drawn with its own seed (a constant force and a start height in their boxes), and
counts simulations until a confirmed falsification or the budget. Prints one row per setting
(both by default; ``--no-jumps`` only the one without jumps, ``--jumps-only`` only the other):
falsified runs, median and mean simulations over the falsified runs, the median simulations
of every run (a run that does not falsify ends when the descent stalls, or at the budget), and
the median best robustness reached.

``--gradcheck`` instead prints the gradient check across events on every event FMU with inputs
(the cases of ``tests/test_event_gradients.py``): cosine and largest relative error against central
differences of the real simulation, with and without the jumps, in both modes.
"""

from __future__ import annotations

import argparse
import contextlib
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from _common import ROOT, fmu

from fmu_falsifier.budget import Budget
from fmu_falsifier.fmu import FmuSystem
from fmu_falsifier.gradients.check import check_gradient
from fmu_falsifier.gradients.events import without_jumps
from fmu_falsifier.problem import Candidate, Problem, Requirement
from fmu_falsifier.search.base import SearchContext, Strategy, falsify
from fmu_falsifier.search.gradient import GradientDescent
from fmu_falsifier.signals import InitialSpace, InputRange, InputSpace
from fmu_falsifier.spec import load_spec


@dataclass(frozen=True)
class RandomStartDescent(Strategy):
    """Gradient descent from one random constant-input candidate (drawn from the run's seed)."""

    gd: GradientDescent
    name: str = "random-start gd"

    def run(self, ctx: SearchContext) -> None:
        p = ctx.problem
        rng = ctx.rng
        lo, hi = p.inputs.lower, p.inputs.upper
        w = np.repeat(rng.uniform(lo, hi)[:, None], len(p.times), axis=1)
        x0 = rng.uniform(p.initial.lower, p.initial.upper)
        start = ctx.evaluate(Candidate(x0, w, origin=self.name), linearize=self.gd.linearize)
        self.gd.descend(ctx, start)


def campaign(spec_path: Path, runs: int, budget: int, jumps: bool) -> dict:
    spec = load_spec(spec_path)
    problem = spec.problem()
    search = RandomStartDescent(GradientDescent(mode="discrete", cost="robustness"))
    sims, used, best, hits = [], [], [], 0
    for seed in range(runs):
        with contextlib.nullcontext() if jumps else without_jumps():
            res = falsify(problem, search=search, budget=Budget(max_simulations=budget), seed=seed)
        best.append(float(res.robustness))
        used.append(int(res.simulations))
        if res.falsified:
            hits += 1
            sims.append(int(res.simulations))
    return {"jumps": jumps, "runs": runs, "falsified": hits, "sims": sims,
            "median_sims": float(np.median(sims)) if sims else float("nan"),
            "mean_sims": float(np.mean(sims)) if sims else float("nan"),
            "median_used": float(np.median(used)), "median_best": float(np.median(best))}


# FMU: (requirement, (input, lo, hi, mid, amplitude of a sine), (searched start value, lo, hi, nominal), horizon)
CASES = {
    "BouncingBall": ("always[2.5,3] (h <= 0.5)", ("F", -5, 5, 0.0, 2.0), ("h", 0.5, 1.5, 1.0), 3.0),
    "Thermostat": ("always[8,10] (T <= 20.5)", ("T_amb", 5, 15, 10.0, 3.0), ("T", 17.0, 18.5, 18.0), 10.0),
    "Quantizer": ("always[8,10] (y <= 0.5)", ("u", -2, 2, 0.0, 1.5), ("y", -0.5, 0.5, 0.0), 10.0),
    "StepEvents": ("always[8,10] (x <= 0.5)", ("u", -0.5, 0.5, 0.0, 0.3), ("x", -0.5, 0.5, 0.0), 10.0),
    "Terminator": ("always[0,3] (L <= 1.5)", ("q_in", 0, 2, 1.0, 0.2), ("L", 0.0, 0.5, 0.1), 20.0),
}


def gradcheck_table(samples: int = 30) -> None:
    """The gradient check across events, with and without the jumps (``--gradcheck``)."""
    print(f"gradient vs central differences ({samples} input samples + the start value), cost J")
    print(f"{'FMU':14s} {'events':>6s} {'mode':10s} {'cosine':>12s} {'max rel err':>12s} "
          f"{'cosine, no jumps':>17s}")
    for name, (req, (u, lo, hi, mid, amp), (x, xl, xh, xn), horizon) in CASES.items():
        t = np.round(np.arange(int(round(horizon / 0.01)) + 1) * 0.01, 10)
        p = Problem(FmuSystem(fmu(name)), Requirement.parse(req), InputSpace((InputRange(u, lo, hi, mid),), t),
                    initial=InitialSpace((InputRange(x, xl, xh, xn),)))
        cand = Candidate(p.initial.nominal(), mid + amp * np.sin(0.9 * t[None, :] + 1.0))
        n_events = len(p.simulate(cand).events)
        for mode in ("discrete", "continuous"):
            r = check_gradient(p, cand, mode=mode, cost="distance", samples=samples)
            with without_jumps():
                r0 = check_gradient(p, cand, mode=mode, cost="distance", samples=samples)
            print(f"{name:14s} {n_events:6d} {mode:10s} {r.cosine:12.9f} {r.max_relative_error:12.1e} "
                  f"{r0.cosine:17.4f}")


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--spec", type=Path, default=ROOT / "specs" / "bouncing_ball.toml")
    ap.add_argument("--runs", type=int, default=20)
    ap.add_argument("--budget", type=int, default=150, help="simulations per run")
    group = ap.add_mutually_exclusive_group()
    group.add_argument("--no-jumps", action="store_true", help="only the descent without the costate jumps")
    group.add_argument("--jumps-only", action="store_true", help="only the descent with the jumps")
    group.add_argument("--gradcheck", action="store_true", help="the gradient check table instead")
    args = ap.parse_args(argv)
    if args.gradcheck:
        gradcheck_table()
        return
    fmu("BouncingBall")
    settings = [False] if args.no_jumps else [True] if args.jumps_only else [True, False]
    print(f"{args.spec.name}: gd (discrete, robustness cost) from {args.runs} random starts, "
          f"{args.budget} simulations each")
    print(f"{'costate at events':28s} {'falsified':>9s} {'median sims':>12s} {'mean sims':>10s} "
          f"{'median sims, all runs':>22s} {'median best ρ':>14s}")
    for jumps in settings:
        r = campaign(args.spec, args.runs, args.budget, jumps)
        label = "jumps (saltation)" if jumps else "carried unchanged"
        print(f"{label:28s} {r['falsified']:>4d}/{r['runs']:<4d} {r['median_sims']:12.1f} "
              f"{r['mean_sims']:10.1f} {r['median_used']:22.1f} {r['median_best']:14.4f}")
        print(f"{'':28s} simulations of the falsified runs: {sorted(r['sims'])}")


if __name__ == "__main__":
    main()
