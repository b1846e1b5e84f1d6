"""The ARCH-COMP NN (Maglev) campaign as a user runs it: the shipped specs, the product's methods.

    python benchmarks/maglev_arch.py --runs 50 --budget 100 --methods sa,ur --workers 2 \\
        --out out/maglev_arch --doc docs/results-maglev.md

Runs ``specs/maglev_arch1.toml`` and ``specs/maglev_arch2.toml`` (instances 1 and 2), each with
its requirements ``beta_003`` and ``beta_004``, ``--runs`` runs per method with a budget of
``--budget`` simulations, through :func:`fmu_falsifier.campaign.run_campaign` (resumable: run the
same command again after an interruption). A run stops at the first candidate whose negative
robustness holds under the spec's first ``[[confirmation]]`` setting, the benchmark's own
simulator; the table counts those (``falsified``) and, beside them, the counterexamples that hold
under every setting of the ensemble (``robust``), with the number of runs in which each setting
holds. ``--summarize DIR`` prints the table of a finished (or interrupted) campaign again.
"""

from __future__ import annotations

import argparse
import statistics
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _common import ROOT, fmu, write_block  # noqa: E402

SPECS = {1: ROOT / "specs" / "maglev_arch1.toml", 2: ROOT / "specs" / "maglev_arch2.toml"}
REQUIREMENTS = {"beta_003": 0.03, "beta_004": 0.04}


def spec_refs(instances: list[int], betas: list[str]) -> list[str]:
    return [f"{SPECS[i]}#{r}" for i in instances for r in betas]


def method_variants(text: str) -> list[tuple[str, str, dict]]:
    """``"ur,ur:corners=1,sa+gd"`` as ``(label, method, options)``; an option value is read as TOML."""
    import tomllib

    out = []
    for item in (m for m in text.split(",") if m):
        method, _, rest = item.partition(":")
        opts = tomllib.loads("\n".join(rest.split(";"))) if rest else {}
        out.append((item, method, opts))
    return out


def jobs_for(refs: list[str], variants: list[tuple[str, str, dict]], runs: int, budget: int, seed: int) -> list:
    """One job per spec, method variant and run; run i has the same seed for every variant."""
    from fmu_falsifier.budget import Budget
    from fmu_falsifier.campaign import Job, run_seed
    from fmu_falsifier.spec import load_spec

    def resolve(ref: str, method: str) -> str:  # "spec": the spec's own [search] method
        return load_spec(ref.partition("#")[0]).method if method == "spec" else method

    return [Job(ref, resolve(ref, method), i, run_seed(seed, i), Budget(max_simulations=budget), options=opts,
                label=label if method != "spec" else resolve(ref, method))
            for ref in refs for label, method, opts in variants for i in range(runs)]


def setting_label(entry: dict) -> str:
    if entry.get("solver") in ("rk4", "dopri5") and entry.get("rtol") is None:
        return f"{entry['solver']} {entry['step'] * 1e3:g} ms"
    if entry.get("solver") == "dopri5":
        return f"dopri5 {entry['step'] * 1e3:g} ms rtol {entry['rtol']:g}"
    return f"{entry.get('solver')} rtol {entry.get('rtol'):g}"


def rows_table(rows: list[dict]) -> str:
    """The campaign table: per instance, beta and method, by benchmark-setting and by robust verdict."""
    from fmu_falsifier.campaign.store import holds_everywhere

    budgets = sorted({(r.get("budget") or {}).get("max_simulations") for r in rows} - {None})
    budget = "/".join(str(b) for b in budgets) or "?"

    groups: dict[tuple[int, str, str], list[dict]] = {}
    for r in rows:
        spec, _, req = r["spec"].partition("#")
        inst = 1 if spec.endswith("maglev_arch1.toml") else 2
        groups.setdefault((inst, req, r["method"]), []).append(r)
    labels: list[str] = []
    for r in rows:
        for e in r.get("confirmations") or []:
            if setting_label(e) not in labels:
                labels.append(setting_label(e))
    head = ["instance", "beta", "method", f"falsified ({labels[0] if labels else 'primary'})",
            "median simulations", "mean simulations", "median simulations + confirmations",
            "robust (all settings)",
            *[f"holds under {lab}" for lab in labels[1:]],
            "confirmation simulations (all runs)", "median robustness of the counterexamples there",
            "median best search robustness (runs not falsified)", "s / run"]
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]

    def med(v: list[float]) -> str:
        return f"{statistics.median(v):g}" if v else "–"

    for (inst, req, method), rs in sorted(groups.items(), key=lambda kv: (kv[0][1], kv[0][0])):
        ok = [r for r in rs if r.get("status") == "ok"]
        hit = [r for r in ok if r.get("falsified")]
        sims = [r["simulations"] for r in hit]
        held = []
        for lab in labels[1:]:
            held.append(sum(1 for r in hit for e in r.get("confirmations") or []
                            if setting_label(e) == lab and e.get("holds") is True))
        there = [r["confirmed_robustness"] for r in hit if r.get("confirmed_robustness") is not None]
        best = [r["robustness"] for r in ok if not r.get("falsified") and r.get("robustness") is not None]
        cells = [str(inst), f"{REQUIREMENTS.get(req, req)}", method, f"{len(hit)}/{len(ok)}", med(sims),
                 f"{statistics.fmean(sims):.1f}" if sims else "–",
                 med([r["simulations"] + (r.get("confirmation_simulations") or 0) for r in hit]),
                 f"{sum(holds_everywhere(r) for r in hit)}/{len(hit)}", *[f"{h}/{len(hit)}" for h in held],
                 str(sum(r.get("confirmation_simulations") or 0 for r in ok)),
                 f"{statistics.median(there):+.4f}" if there else "–",
                 f"{statistics.median(best):+.4f}" if best else "–",
                 f"{statistics.fmean(r['wall_seconds'] for r in ok):.1f}" if ok else "–"]
        if len(ok) < len(rs):
            cells[3] += f" ({len(rs) - len(ok)} errors)"
        lines.append("| " + " | ".join(cells) + " |")
    lines.append(f"\nBudget {budget} search simulations (RK4 on the 0.01 s grid) per run; a run that does not "
                 "falsify spends all of it. `falsified` counts the runs whose counterexample is violated under "
                 "the spec's first confirmation setting (the benchmark's simulator); `robust` those violated "
                 "under every setting of the ensemble. The re-simulations under the confirmation settings (of "
                 "every negative and every near miss the search met, confirmed or not) are counted apart from "
                 "the search's simulations, and their sum is given too.")
    return "\n".join(lines)


# -- which inputs are violated at all: the class study ------------------------------------------------

#: instance 1: 13 pieces (12 steps at least 3 s apart, random times) with levels drawn by class;
#: instance 2: the 3 fixed pieces
CLASSES = {1: ("uniform", "vertex", "alt", "altlow", "lowbias", "edges", "vjit", "altjit", "spec"),
           2: ("corner", "uniform", "low", "hilo", "edges", "spec")}


def class_member(instance: int, kind: str, seed: int, n: int):
    """The input ``w`` (1 x n on the 0.01 s grid) of member ``seed`` of class ``kind``; ``spec``: what
    the spec's own sampler draws (its method's options: the corner samples of ``ur``)."""
    import itertools

    import numpy as np

    from fmu_falsifier.search.family import PiecewiseConstant

    if kind == "spec":
        from fmu_falsifier.campaign import load_problem
        from fmu_falsifier.parameterization import as_scheme, bind

        setup = load_problem(f"{SPECS[instance]}#beta_003")
        opts = setup.options_for(setup.method or "", {})
        par = bind(as_scheme(opts["parameterization"]), setup.problem)
        how = {k: opts[k] for k in ("corners", "spread", "alternate") if k in opts}
        return par.candidate(par.sample(np.random.default_rng(3000 + seed), **how)).w
    if instance == 1:
        rng = np.random.default_rng(1000 + seed)
        gaps = np.sort(rng.integers(0, 37 * 100 - 12 * 300 + 1, 12)) + 300 * np.arange(1, 13)
        fam, k = PiecewiseConstant(np.concatenate([[0], gaps]).astype(int), n), 13
        v = {"uniform": lambda: rng.uniform(1, 3, k),
             "vertex": lambda: rng.choice([1.0, 3.0], k),
             "alt": lambda: np.where(np.arange(k) % 2 == seed % 2, 3.0, 1.0),
             "altlow": lambda: np.where(np.arange(k) % 2 == seed % 2, rng.uniform(2, 3, k), rng.uniform(1, 1.05, k)),
             "lowbias": lambda: np.where(rng.random(k) < 0.5, 1.0, rng.uniform(1, 3, k)),
             "edges": lambda: np.where(rng.random(k) < 0.5, rng.choice([1.0, 3.0], k), rng.uniform(1, 3, k)),
             "vjit": lambda: np.where(rng.random(k) < 0.5, 3.0 - 0.1 * rng.random(k), 1.0 + 0.1 * rng.random(k)),
             "altjit": lambda: np.where(np.arange(k) % 2 == seed % 2, 3.0 - 0.1 * rng.random(k),
                                        1.0 + 0.1 * rng.random(k)),
             }[kind]()
    else:
        rng = np.random.default_rng(2000 + seed)
        fam = PiecewiseConstant(np.round(np.arange(3) * (40 / 3) / 0.01).astype(int), n)
        v = {"corner": lambda: np.array(list(itertools.product([1.0, 3.0], repeat=3))[seed % 8]),
             "uniform": lambda: rng.uniform(1, 3, 3),
             "low": lambda: rng.uniform(1, 1.1, 3),
             "hilo": lambda: np.where(rng.random(3) < 0.5, 3.0, rng.uniform(1, 1.1, 3)),
             "edges": lambda: np.where(rng.random(3) < 0.5, rng.choice([1.0, 3.0], 3), rng.uniform(1, 3, 3)),
             }[kind]()
    return fam.lift(v[None, :])


_PROBLEM = None


def class_job(job: tuple[int, str, int]) -> dict:
    """Member ``seed`` of class ``kind`` under the search's RK4 and the benchmark's dopri5 at 1 ms."""
    global _PROBLEM
    from fmu_falsifier.problem import Candidate, SimulationOptions
    from fmu_falsifier.spec import load_spec

    instance, kind, seed = job
    if _PROBLEM is None:
        _PROBLEM = load_spec(SPECS[1]).problem("beta_003")
    p = _PROBLEM
    w = class_member(instance, kind, seed, len(p.times))
    settings = {"rk4": SimulationOptions(),
                "dp5": SimulationOptions(solver="dopri5", rtol=1e-3, atol=1e-6, substeps=10)}
    return {"instance": instance, "kind": kind, "seed": seed,
            **{k: p.evaluate(Candidate(p.initial.nominal(), w), options=o).value for k, o in settings.items()}}


def class_study(count: int, workers: int) -> str:
    """How often a member of each input class is violated (beta = 0.03), and through the search's
    pipeline: RK4 on the grid below the near-miss margin 0.005, then violated under dopri5 at 1 ms."""
    from concurrent.futures import ProcessPoolExecutor

    import numpy as np

    jobs = [(i, k, s) for i in (1, 2) for k in CLASSES[i] for s in range(8 if k == "corner" else count)]
    with ProcessPoolExecutor(max_workers=workers) as pool:
        res = list(pool.map(class_job, jobs, chunksize=1))
    lines = ["| instance | class | members | RK4 < 0 | RK4 < 0.005 | dopri5 1 ms < 0 | RK4 < 0.005 and dopri5 < 0 "
             "| median RK4 | median dopri5 | correlation RK4 / dopri5 |", "|" + "---|" * 10]
    for i in (1, 2):
        for k in CLASSES[i]:
            rr = [r for r in res if r["instance"] == i and r["kind"] == k]
            a, b = np.array([r["rk4"] for r in rr]), np.array([r["dp5"] for r in rr])
            lines.append(f"| {i} | {k} | {len(rr)} | {np.mean(a < 0):.2f} | {np.mean(a < 0.005):.2f} | "
                         f"{np.mean(b < 0):.2f} | {np.mean((a < 0.005) & (b < 0)):.2f} | {np.median(a):+.4f} | "
                         f"{np.median(b):+.4f} | {np.corrcoef(a, b)[0, 1]:+.2f} |")
    a = np.array([r["rk4"] for r in res])
    b = np.array([r["dp5"] for r in res])
    lines.append(f"\nOver all {len(res)} members: correlation of RK4 and dopri5 {np.corrcoef(a, b)[0, 1]:.2f}; "
                 f"standard deviation of RK4 minus dopri5 {np.std(a - b):.4f}.")
    return "\n".join(lines)


def write_doc(path: Path, text: str, command: str, seconds: float) -> None:
    """Replace the arch-campaign block of ``path`` (or append it)."""
    write_block(path, "arch-campaign", text, command, seconds)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", type=int, default=50)
    ap.add_argument("--budget", type=int, default=100, help="search simulations per run")
    ap.add_argument("--methods", default="spec",
                    help="comma list of registered methods, each optionally with options: ur:corners=1 "
                         "(several options separated by ';'); 'spec' is each spec's own [search] method, "
                         "whose [search] options apply to it")
    ap.add_argument("--instances", default="1,2")
    ap.add_argument("--requirements", default="beta_003,beta_004")
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--seed", type=int, default=0, help="the campaign's base seed")
    ap.add_argument("--out", type=Path, default=ROOT / "out" / "maglev_arch")
    ap.add_argument("--doc", type=Path, help="write the table into this markdown file (between markers)")
    ap.add_argument("--summarize", action="store_true", help="print (and --doc) the table of --out; no runs")
    ap.add_argument("--classes", type=int, metavar="N",
                    help="print how often N members of each input class are violated, and exit")
    args = ap.parse_args(argv)
    if args.classes:
        fmu("Maglev")
        t0 = time.perf_counter()
        text = class_study(args.classes, args.workers)
        print(text)
        if args.doc:
            write_block(args.doc, "classes", text, f"python benchmarks/maglev_arch.py --classes {args.classes}",
                        time.perf_counter() - t0)
        return 0
    from fmu_falsifier.campaign import read_results, run_campaign

    cmd = "python benchmarks/maglev_arch.py " + " ".join(argv if argv is not None else sys.argv[1:])
    t0 = time.perf_counter()
    if not args.summarize:
        fmu("Maglev")
        jobs = jobs_for(spec_refs([int(i) for i in args.instances.split(",")], args.requirements.split(",")),
                        method_variants(args.methods), args.runs, args.budget, args.seed)
        result = run_campaign(jobs, args.out, workers=args.workers, resume=True)
        if result.interrupted:
            print(f"interrupted ({result.interrupted}); run the same command again to finish", file=sys.stderr)
    rows = read_results(args.out / "results.jsonl")
    seconds = sum(r.get("wall_seconds") or 0.0 for r in rows) / max(1, args.workers)
    text = rows_table(rows)
    print(text)
    if args.doc:
        write_doc(args.doc, text, cmd, seconds if args.summarize else time.perf_counter() - t0)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
