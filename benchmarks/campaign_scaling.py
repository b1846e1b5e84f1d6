"""Campaign throughput with 1 and 2 local workers (the target: 2 workers ≥ 1.7× on a 2-core machine).

With ``--dask`` it also measures the same campaign on a Dask cluster started with the ``dask``
CLI (``dask scheduler`` and 1 or 2 ``dask worker --nworkers 1 --nthreads 1`` processes, in an
empty temporary folder, so the spec and its FMU are shipped): one table, local processes
against CLI-started workers. The cluster is started before the clock runs (a cluster lives
longer than one campaign); shipping the spec and the FMU and loading it on the workers count.

Runs the same campaign (``--jobs`` uniform-random runs of ``--sims`` simulations each on the
steam condenser, seeds from ``run_seed``) with ``workers=1`` and with ``workers=2``, each from a
fresh output folder, ``--repeat`` times in alternating order, and measures wall-clock time from
``run_campaign`` call to return — worker start-up and FMU loading included. Throughput is
simulations per second; the best of the repeats counts for each worker count (the usual way to
keep other processes' bursts out of a benchmark).

    python benchmarks/campaign_scaling.py                 # 8 jobs x 60 simulations, 3 repeats
    python benchmarks/campaign_scaling.py --jobs 12 --sims 60 --target 1.7
    python benchmarks/campaign_scaling.py --dask --repeat 2  # also 1 and 2 CLI-started Dask workers

Prints both throughputs, the ratio, the CPU time the workers used (how many cores they really
had on average) and the load average — other processes on the machine take cores away from the
workers and lower the ratio; exits with status 1 if the ratio is below ``--target``.
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import signal
import subprocess
import sys
import tempfile
import time
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent


DASK = Path(sys.executable).with_name("dask")


@contextmanager
def dask_cluster(folder: Path, workers: int) -> Iterator[str]:
    """A scheduler and ``workers`` single-threaded workers started with the dask CLI; yields its address."""
    from distributed import Client

    folder.mkdir(parents=True)
    sched_file = folder / "scheduler.json"
    env = {k: v for k, v in os.environ.items() if k != "PYTHONPATH"}
    env["FMU_FALSIFIER_CACHE"] = str(folder / "fmu-cache")
    argvs = [[str(DASK), "scheduler", "--host", "127.0.0.1", "--port", "0", "--scheduler-file", str(sched_file),
              "--no-dashboard"]]
    argvs += [[str(DASK), "worker", "--scheduler-file", str(sched_file), "--nworkers", "1", "--nthreads", "1",
               "--host", "127.0.0.1", "--no-dashboard"]] * workers
    procs = []
    try:
        for argv in argvs:
            procs.append(subprocess.Popen(argv, cwd=folder, env=env, stdout=subprocess.DEVNULL,
                                          stderr=subprocess.DEVNULL, start_new_session=True))
            deadline = time.monotonic() + 60
            while not sched_file.exists() or not sched_file.read_text().strip().endswith("}"):
                if time.monotonic() > deadline:
                    raise SystemExit("dask scheduler did not start within 60 s")
                time.sleep(0.1)
        address = json.loads(sched_file.read_text())["address"]
        with Client(address, set_as_default=False) as client:
            client.wait_for_workers(workers, timeout=90)
        yield address
    finally:
        for p in procs:
            if p.poll() is None:
                os.killpg(p.pid, signal.SIGKILL)
            p.wait(timeout=30)


def measure(jobs: list, workers: int, out: Path, scheduler: str | None = None) -> tuple[float, int, float]:
    """(wall seconds, simulations, CPU seconds used by the local worker processes) of one campaign."""
    from fmu_falsifier.campaign import run_campaign

    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    t0 = time.perf_counter()
    result = run_campaign(jobs, out, workers=workers, dask_scheduler=scheduler)
    wall = time.perf_counter() - t0
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    cpu = (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)
    bad = [r for r in result.rows if r["status"] != "ok"]
    if bad:
        raise SystemExit(f"{len(bad)} run(s) failed, e.g. {bad[0]['error']}")
    sims = sum(r["simulations"] for r in result.rows)
    return wall, sims, cpu


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--spec", default=str(ROOT / "specs" / "steam_condenser.toml"))
    ap.add_argument("--method", default="ur")
    ap.add_argument("--jobs", type=int, default=8)
    ap.add_argument("--sims", type=int, default=60)
    ap.add_argument("--target", type=float, default=1.7)
    ap.add_argument("--repeat", type=int, default=3,
                    help="measure each worker count this many times (alternating) and keep the best")
    ap.add_argument("--dask", action="store_true",
                    help="also 1 and 2 workers of a Dask cluster started with the dask CLI (a table of four)")
    args = ap.parse_args(argv)

    from fmu_falsifier.budget import Budget
    from fmu_falsifier.campaign import make_jobs

    jobs = make_jobs([args.spec], [args.method], runs=args.jobs, budget=Budget(max_simulations=args.sims),
                     base_seed=1)
    print(f"{args.jobs} x {args.method} on {Path(args.spec).name}, {args.sims} simulations each; "
          f"{os.cpu_count()} CPUs; load average before: {os.getloadavg()[0]:.2f}", flush=True)
    results: dict[int, float] = {1: 0.0, 2: 0.0}
    with tempfile.TemporaryDirectory() as tmp:
        for k in range(args.repeat):
            for workers in ((1, 2) if k % 2 == 0 else (2, 1)):
                wall, sims, cpu = measure(jobs, workers, Path(tmp) / f"w{workers}-{k}")
                results[workers] = max(results[workers], sims / wall)
                print(f"workers={workers}: {wall:6.2f} s wall, {sims} simulations, {sims / wall:6.2f} sim/s; "
                      f"workers used {cpu:.2f} CPU s ({cpu / wall:.2f} cores on average); "
                      f"load average {os.getloadavg()[0]:.2f}", flush=True)
        if args.dask:
            dask_results = measure_dask(jobs, args.repeat, Path(tmp))
    print(f"best throughput: 1 worker {results[1]:.2f} sim/s, 2 workers {results[2]:.2f} sim/s")
    if args.dask:
        print("\n| workers | local processes (sim/s) | CLI-started Dask workers (sim/s) |\n|---:|---:|---:|")
        for n in (1, 2):
            print(f"| {n} | {results[n]:.2f} | {dask_results[n]:.2f} |")
        print()
    ratio = results[2] / results[1]
    print(f"throughput ratio 2 workers / 1 worker: {ratio:.2f} (target >= {args.target}); "
          f"load average after: {os.getloadavg()[0]:.2f}")
    return 0 if ratio >= args.target else 1


def measure_dask(jobs: list, repeat: int, tmp: Path) -> dict[int, float]:
    """Best throughput of the campaign on a CLI-started cluster of 1 and of 2 workers."""
    best = {1: 0.0, 2: 0.0}
    for workers in (1, 2):
        with dask_cluster(tmp / f"cluster{workers}", workers) as address:
            for k in range(repeat):
                wall, sims, _ = measure(jobs, workers, tmp / f"dask{workers}-{k}", scheduler=address)
                best[workers] = max(best[workers], sims / wall)
                print(f"dask workers={workers}: {wall:6.2f} s wall, {sims} simulations, {sims / wall:6.2f} sim/s; "
                      f"load average {os.getloadavg()[0]:.2f}", flush=True)
    return best


if __name__ == "__main__":
    sys.exit(main())
