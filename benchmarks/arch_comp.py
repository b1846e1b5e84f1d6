"""The ARCH-COMP falsification protocol as one command: every row, 10 seeded runs, a simulation budget.

    python benchmarks/arch_comp.py                               # every row, 10 runs, budget 1500
    python benchmarks/arch_comp.py --budget 300                  # the 2020 rule
    python benchmarks/arch_comp.py --rows 'SC/*,NN*/i1' --runs 2 --budget 50 --out out/try
    python benchmarks/arch_comp.py --suite ainncs                # the AINNCS suite (benchmarks/ainncs.py)
    python benchmarks/arch_comp.py --list                        # the rows, and which can run

A row is a requirement of a spec under ``specs/arch`` on one instance (``AT1/i1``; see
``benchmarks/arch_suite.py``). Each row runs once per seed (``--seeds``, default 0..9), with the
spec's method and a budget of ``--budget`` simulations a run, on every core through the package's
campaign runner (``--workers``; ``--scheduler ADDRESS`` runs on a Dask cluster instead). Every
finished run is in ``OUT/results.jsonl`` the moment it ends: an interrupted run of this command
(Ctrl-C, SIGTERM, a reboot) continues where it stopped when started again with the same options;
``--fresh`` starts over. The command prints the category's table and writes, under ``--out``,
``suite_table.md``, ``suite_rows.json`` (also ``--json FILE``), ``counterexamples/*.csv`` (each
replayable with ``fmu-falsify replay``) and ``validation.csv`` (the competition validator's form).
See ``docs/arch-comp.md``.
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path
from typing import Any

sys.path.insert(0, str(Path(__file__).resolve().parent))
import arch_suite  # noqa: E402
import arch_tables  # noqa: E402
from arch_suite import ROOT, SuiteError  # noqa: E402

from fmu_falsifier.search.registry import available  # noqa: E402

PROG = "arch_comp.py"
EXIT_USAGE = 2
EXIT_INTERRUPTED = 130


class Parser(argparse.ArgumentParser):
    """argparse whose usage errors are one line on stderr (and exit status 2)."""

    def error(self, message: str) -> None:  # type: ignore[override]
        self.exit(EXIT_USAGE, f"{self.prog}: error: {message} (see {self.prog} --help)\n")


def seeds_list(text: str) -> list[int]:
    """``0,1,2`` or ``0-9`` or both (``0-4,10``) as a list of distinct non-negative seeds."""
    out: list[int] = []
    for part in (p.strip() for p in text.split(",")):
        lo, dash, hi = part.partition("-")
        try:
            vals = range(int(lo), int(hi) + 1) if dash else [int(part)]
        except ValueError:
            raise argparse.ArgumentTypeError(f"expected seeds such as 0,1,2 or 0-9, got {text!r}") from None
        if (dash and int(hi) < int(lo)) or any(v < 0 for v in vals):
            raise argparse.ArgumentTypeError(f"expected non-negative seeds in increasing ranges, got {part!r}")
        out += [v for v in vals if v not in out]
    if not out:
        raise argparse.ArgumentTypeError("expected at least one seed")
    return out


def build_parser(prog: str = PROG, suite: str = "arch") -> Parser:
    from fmu_falsifier.argtypes import positive_float, positive_int

    p = Parser(prog=prog, description=__doc__.splitlines()[0])
    p.add_argument("--suite", choices=arch_suite.SUITES, default=suite,
                   help="arch: the ARCH-COMP falsification rows (specs/arch); ainncs: the AINNCS rows "
                        "(specs/ainncs, requirement x year)")
    p.add_argument("--rows", metavar="PATTERNS", help="comma-separated row names or globs, e.g. AT1/i1,CC*/i2 "
                                                      "(NN* means NN*/*); default: every row")
    p.add_argument("--runs", type=positive_int, metavar="N", help="runs a row: the seeds 0..N-1 (default 10)")
    p.add_argument("--seeds", type=seeds_list, metavar="LIST", help="the seeds of the runs, e.g. 0-9 or 3,7,11 "
                                                                    "(default 0-9); run i of every row uses seed i")
    p.add_argument("--budget", type=positive_int, default=arch_suite.DEFAULT_BUDGET, metavar="SIMS",
                   help="simulations a run may spend (default 1500; 300 is the 2020 rule)")
    p.add_argument("--time-limit", type=positive_float, metavar="SECONDS",
                   help="wall-clock seconds a run's search may take besides the budget (default: none); "
                        "a run stopped by it counts as not falsified, with its best robustness")
    p.add_argument("--method", choices=available(), metavar="METHOD",
                   help="search every row by METHOD instead of its spec's method (e.g. the default sa+gd); "
                        "give it its own --out")
    p.add_argument("--workers", type=positive_int, metavar="N", help="local worker processes (default: one per core)")
    p.add_argument("--scheduler", metavar="ADDRESS",
                   help="run on a Dask cluster: tcp://HOST:PORT or a scheduler file (docs/cluster.md)")
    p.add_argument("--out", type=Path, metavar="DIR",
                   help="where the runs and the tables go (default: out/arch_comp/SUITE-bBUDGET)")
    p.add_argument("--json", type=Path, metavar="FILE", help="also write the rows as JSON to FILE")
    p.add_argument("--doc", type=Path, metavar="FILE",
                   help="also put the table into this Markdown file, between <!-- SUITE-table:start/end --> markers")
    p.add_argument("--specs", type=Path, metavar="DIR", help="the spec folder (default: specs/arch or specs/ainncs)")
    p.add_argument("--fresh", action="store_true", help="discard the runs recorded in --out and start again")
    p.add_argument("--summarize", action="store_true", help="print and write the tables of --out; run nothing")
    p.add_argument("--list", action="store_true", help="list the rows and whether each can run; run nothing")
    p.add_argument("--no-build", action="store_true", help="do not build a missing FMU of ours (the row is missing)")
    return p


def protocol_seeds(args: argparse.Namespace) -> list[int]:
    if args.seeds is None:
        return list(range(args.runs)) if args.runs else list(arch_suite.DEFAULT_SEEDS)
    if args.runs is not None and args.runs != len(args.seeds):
        raise SuiteError(f"--runs {args.runs} but --seeds lists {len(args.seeds)} seeds; give one of them")
    return list(args.seeds)


def check_recorded_budget(out: Path, jobs: list[Any], budget: int) -> None:
    """Resuming into a folder whose runs had another budget would mix two protocols."""
    from fmu_falsifier.campaign import RESULTS, read_results
    from fmu_falsifier.campaign.store import row_key

    keys = {j.key for j in jobs}
    for r in read_results(out / RESULTS):
        other = (r.get("budget") or {}).get("max_simulations")
        if row_key(r) in keys and other != budget:
            raise SuiteError(f"{out} holds runs with a budget of {other} simulations, not {budget}: give another "
                             "--out, or --fresh to discard them")


def recorded(out: Path, jobs: list[Any]) -> list[dict[str, Any]]:
    """The latest recorded row of each job (a retried error row is superseded), leaving out a row whose
    spec has changed since it ran (its fingerprint says so): it measured another spec, and a resumed
    run re-runs it. A note on standard error counts what was left out."""
    from fmu_falsifier.campaign import RESULTS, read_results
    from fmu_falsifier.campaign.jobs import spec_fingerprint
    from fmu_falsifier.campaign.store import row_key

    keys = {j.key for j in jobs}
    latest: dict[Any, dict[str, Any]] = {}
    for r in read_results(out / RESULTS):
        if row_key(r) in keys:
            latest[row_key(r)] = r
    current: dict[str, str | None] = {}
    kept, stale = [], 0
    for r in latest.values():
        spec = str(r.get("spec"))
        if spec not in current:
            current[spec] = spec_fingerprint(spec)
        if r.get("spec_sha") is not None and r.get("spec_sha") != current[spec]:
            stale += 1
        else:
            kept.append(r)
    if stale:
        sys.stderr.write(f"{stale} recorded run(s) of a spec that has changed since are left out of the table "
                         "(resume the campaign to run them again)\n")
    return kept


def progress_printer(rows: list[arch_suite.SuiteRow]) -> Any:
    names = {r.ref: r.name for r in rows}

    def show(res: dict[str, Any], done: int, total: int) -> None:
        name = names.get(str(res.get("spec")), res.get("spec"))
        if res.get("status") != "ok":
            what = f"error: {res.get('error')}"
        elif res.get("falsified"):
            what = f"falsified after {res.get('simulations')} simulations"
        else:
            rob = res.get("robustness")
            what = (f"not falsified in {res.get('simulations')} simulations"
                    + ("" if rob is None else f", robustness {float(rob):+.4g}"))
        sys.stderr.write(f"[{done}/{total}] {name} seed {res.get('seed')}: {what} "
                         f"({float(res.get('wall_seconds') or 0):.1f} s)\n")
        sys.stderr.flush()

    return show


def list_rows(rows: list[arch_suite.SuiteRow]) -> str:
    lines = []
    for r in rows:
        state = f"missing: {r.missing}" if r.missing else f"{arch_suite.relative(r.spec)} ({r.method})"
        expected = f"\texpected: {r.expected}" if r.expected else ""
        lines.append(f"{r.name}\t{state}{expected}")
    return "\n".join(lines) + "\n"


def write_outputs(args: argparse.Namespace, rows: list[arch_suite.SuiteRow], results: list[dict[str, Any]],
                  seeds: list[int], out: Path, interrupted: str | None) -> str:
    """The table (returned), suite_table.md, suite_rows.json, --json, counterexamples and validation.csv."""
    from fmu_falsifier.jsonio import write_json

    summary = arch_tables.summarize(rows, results, len(seeds))
    arch = args.suite == "arch"
    table = arch_tables.arch_markdown(summary) if arch else arch_tables.ainncs_markdown(summary)
    grids: dict[str, Any] = {}

    def times_of(row: arch_suite.SuiteRow) -> Any:
        if row.name not in grids:
            grids[row.name] = arch_suite.spec_of(row).problem(row.requirement).times
        return grids[row.name]

    cexs = arch_tables.write_counterexamples(out, rows, results, times_of)
    for s in summary:
        s["counterexamples"] = [str(p) for (name, _), p in sorted(cexs.items()) if name == s["row"]]
    doc = {"suite": args.suite, "budget": args.budget, "seeds": seeds, "runs_per_row": len(seeds),
           "time_limit": args.time_limit, "out": str(out), "interrupted": interrupted, "rows": summary}
    if arch:
        validation = arch_tables.write_validator_csv(out / "validation.csv", rows, results, cexs,
                                                     lambda row: arch_suite.spec_of(row).horizon)
        doc["validation_csv"] = str(validation)
    (out / "suite_table.md").write_text(table, encoding="utf-8")
    write_json(out / "suite_rows.json", doc, indent=1, nonfinite="null")
    if args.json:
        write_json(args.json, doc, indent=1, nonfinite="null")
    return table


def run(args: argparse.Namespace) -> int:
    from fmu_falsifier.campaign import run_campaign

    seeds = protocol_seeds(args)
    rows = arch_suite.select(arch_suite.suite_rows(args.suite, args.specs), args.rows)
    if not rows:
        where = arch_suite.relative(Path(args.specs or arch_suite.SPEC_DIRS[args.suite]))
        sys.stderr.write(f"{args.prog}: no rows: {where} has no spec of the {args.suite} suite\n")
        return 0
    arch_suite.prepare(rows, build=not (args.no_build or args.list))
    if args.method:   # every row by one method (with its spec's options for it: the input class)
        for r in rows:
            if not r.missing:
                r.method = args.method
    if args.list:
        sys.stdout.write(list_rows(rows))
        return 0
    out = (args.out or ROOT / "out" / "arch_comp" / f"{args.suite}-b{args.budget}").resolve()
    jobs = arch_suite.jobs_for(rows, seeds, args.budget, args.time_limit)
    interrupted = None
    t0 = time.perf_counter()
    if not args.summarize:
        if not args.fresh:
            check_recorded_budget(out, jobs, args.budget)
        runnable = sum(1 for r in rows if not r.missing)
        sys.stderr.write(f"{runnable} of {len(rows)} rows can run, {len(seeds)} runs each, budget {args.budget}: "
                         f"{len(jobs)} runs; results in {out}\n")
        result = run_campaign(jobs, out, workers=args.workers or os.cpu_count(), dask_scheduler=args.scheduler,
                              resume=not args.fresh, overwrite=args.fresh, progress=progress_printer(rows))
        interrupted = result.interrupted
        if result.skipped:
            sys.stderr.write(f"{result.skipped} runs were already recorded in {out} (resumed)\n")
    elif not (out / "results.jsonl").is_file():
        raise SuiteError(f"--summarize: {out} has no results.jsonl (run the suite first, or give --out)")
    table = write_outputs(args, rows, recorded(out, jobs), seeds, out, interrupted)
    protocol = (f"{len(seeds)} runs a row (seeds {','.join(map(str, seeds))}), budget {args.budget} simulations "
                f"a run{'' if args.time_limit is None else f', at most {args.time_limit:g} s a run'}")
    sys.stdout.write(table)
    sys.stdout.write(f"\n{protocol}; {time.perf_counter() - t0:.0f} s; {out}\n")
    if args.doc:
        from _common import write_block

        write_block(args.doc, f"{args.suite}-table", f"{table}\n{protocol}.",
                    f"python benchmarks/{args.prog} " + " ".join(sys.argv[1:]), 0.0)
    if interrupted:
        sys.stderr.write(f"{args.prog}: interrupted by {interrupted}; run the same command again to continue\n")
        return EXIT_INTERRUPTED
    return 0


def main(argv: list[str] | None = None, prog: str = PROG, suite: str = "arch") -> int:
    args = build_parser(prog, suite).parse_args(argv)
    args.prog = prog
    try:
        return run(args)
    except SuiteError as exc:
        sys.stderr.write(f"{prog}: error: {exc}\n")
        return EXIT_USAGE
    except Exception as exc:   # a campaign that cannot start, a spec the loader refuses: one line
        from fmu_falsifier.errors import FalsifierError
        if not isinstance(exc, (FalsifierError, OSError)):
            raise
        sys.stderr.write(f"{prog}: error: {str(exc).splitlines()[0] if str(exc) else type(exc).__name__}\n")
        return 1


if __name__ == "__main__":
    raise SystemExit(main())
