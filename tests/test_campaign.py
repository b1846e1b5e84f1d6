"""Campaigns on real FMUs: JSONL streaming, seeds, resume, crashes, hangs, signals, Dask.

Specs are written as TOML files next to freshly built FMUs and loaded by the default problem
factory (the spec loader). The FMUs ``FaultySegfault`` and ``FaultyHang`` really crash / hang
their worker process whenever the input exceeds 0.9.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from fmu_falsifier.budget import Budget
from fmu_falsifier.campaign import (
    CampaignError,
    Job,
    make_jobs,
    read_results,
    run_campaign,
    run_job,
    run_seed,
    summarize,
    table_markdown,
)

SPEC = """\
name = "{name}"
fmu = "{fmu}"
horizon = 2.0
grid = 0.02

[inputs.w]
range = [-1.0, 1.0]
nominal = 0.0
parameterization = "hold"
control_points = 6

[parameters]
fault_mode = {fault_mode}

[requirements.r]
formula = "{formula}"

[search]
method = "ur"
"""

#: the fields of the table that do not depend on timing
STABLE = ("spec", "method", "runs", "finished", "errors", "falsified", "avg_min_robustness",
          "avg_simulations", "median_simulations")


def write_spec(folder: Path, name: str, fmu: Path, formula: str, fault_mode: int | None = 0) -> str:
    text = SPEC.format(name=name, fmu=fmu, formula=formula, fault_mode=fault_mode)
    if fault_mode is None:                     # keep the FMU's own (faulting) default
        text = text.replace("[parameters]\nfault_mode = None\n", "")
    path = folder / f"{name}.toml"
    path.write_text(text)
    return str(path)


@pytest.fixture(scope="module")
def specs(fmu_path, tmp_path_factory) -> dict[str, str]:
    d = tmp_path_factory.mktemp("specs")
    faulty = fmu_path("FaultyError")
    return {
        "easy": write_spec(d, "easy", faulty, "always[1.5,2] (y < 0.4)"),
        "hard": write_spec(d, "hard", faulty, "always[1.5,2] (y < 0.75)"),
        "never": write_spec(d, "never", faulty, "always (y < 5)"),
        "segfault": write_spec(d, "segfault", fmu_path("FaultySegfault"), "always (y < 5)", fault_mode=None),
        "hang": write_spec(d, "hang", fmu_path("FaultyHang"), "always (y < 5)", fault_mode=None),
    }


def stable(table: list[dict]) -> list[tuple]:
    return [tuple(t[k] for k in STABLE) for t in table]


def campaign_jobs(specs: dict[str, str], sims: int = 60) -> list[Job]:
    return make_jobs([specs["easy"], specs["hard"]], ["ur", "sa"], runs=3,
                     budget=Budget(max_simulations=sims), base_seed=11)


@pytest.fixture(scope="module")
def reference(specs, tmp_path_factory):
    """The uninterrupted campaign every other run must reproduce."""
    return run_campaign(campaign_jobs(specs), tmp_path_factory.mktemp("reference"), workers=2)


def test_rows_are_streamed_with_derived_seeds(reference, specs) -> None:
    rows = read_results(reference.results_path)
    assert len(rows) == 12 and reference.complete
    assert {(r["spec"], r["method"], r["run"]) for r in rows} == {
        (specs[s], m, i) for s in ("easy", "hard") for m in ("ur", "sa") for i in range(3)}
    for r in rows:
        assert r["status"] == "ok" and r["seed"] == run_seed(11, r["run"])   # the same for every method
        assert len(r["candidate"]["w"]["w"]) == 101 and r["simulations"] <= 60
        assert r["falsified"] == (r["robustness"] < 0)
        # every run's confirmation ensemble (here the default: CVode at rtol 1e-12) and its cost
        if r["falsified"]:
            assert [e["solver"] for e in r["confirmations"]] == ["cvode"] and r["confirmations"][0]["holds"]
            assert r["confirmation_simulations"] >= 1
    easy_ur = next(t for t in reference.table if t["spec"] == specs["easy"] and t["method"] == "ur")
    assert easy_ur["falsified"] == 3 and easy_ur["finished"] == 3
    assert easy_ur["robust"] == 3        # a one-setting ensemble: robust is confirmed
    assert easy_ur["confirmation_simulations"] == sum(
        r["confirmation_simulations"] for r in rows if r["spec"] == specs["easy"] and r["method"] == "ur")
    assert easy_ur["median_simulations"] <= easy_ur["avg_simulations"] * 3
    md = (reference.out_dir / "table.md").read_text()
    assert "| avg min robustness |" in md and "median simulations" in md and "| robust |" in md
    assert json.loads((reference.out_dir / "table.json").read_text())["table"] == reference.table
    best = json.loads((reference.out_dir / "best_counterexample.json").read_text())
    assert best["falsified"] and best["robustness"] == min(r["robustness"] for r in rows)


def test_one_worker_gives_the_same_table(reference, specs, tmp_path) -> None:
    one = run_campaign(campaign_jobs(specs), tmp_path, workers=1)
    assert stable(one.table) == stable(reference.table)


def test_resume_skips_what_is_recorded(reference, specs, tmp_path) -> None:
    jobs = campaign_jobs(specs)
    first = run_campaign(jobs[:5], tmp_path, workers=2)
    assert len(first.rows) == 5
    seen: list[int] = []
    with pytest.raises(CampaignError, match="resume=True"):
        run_campaign(jobs, tmp_path)
    again = run_campaign(jobs, tmp_path, workers=2, resume=True,
                         progress=lambda row, done, total: seen.append(done))
    assert again.skipped == 5 and seen == list(range(1, 8))
    assert stable(again.table) == stable(reference.table)
    assert len(read_results(tmp_path / "results.jsonl")) == 12


def test_resume_re_runs_the_rows_of_a_spec_that_changed(fmu_path, tmp_path) -> None:
    """A resumed campaign keys its rows by (spec, method, run); the spec's fingerprint in each row makes an
    edited spec's rows run again instead of reporting the old spec's results under the new text."""
    folder = tmp_path / "specs"
    folder.mkdir()
    spec = write_spec(folder, "edited", fmu_path("FaultyError"), "always[1.5,2] (y < 0.4)")
    jobs = make_jobs([spec], ["ur"], runs=2, budget=Budget(max_simulations=20), base_seed=11)
    first = run_campaign(jobs, tmp_path / "out", workers=1)
    assert all(r["spec_sha"] and r["falsified"] for r in first.rows)
    same = run_campaign(jobs, tmp_path / "out", workers=1, resume=True)
    assert same.skipped == 2                                     # unchanged: nothing re-runs
    write_spec(folder, "edited", fmu_path("FaultyError"), "always (y < 5)")   # now it holds
    again = run_campaign(jobs, tmp_path / "out", workers=1, resume=True)
    assert again.skipped == 0
    assert [r["falsified"] for r in again.rows] == [False, False]   # the table is the new spec's
    assert len({r["spec_sha"] for r in read_results(tmp_path / "out" / "results.jsonl")}) == 2


def test_a_crashing_and_a_hanging_fmu_are_error_rows(specs, tmp_path) -> None:
    budget = Budget(max_simulations=30)
    jobs = [Job(specs["segfault"], "ur", 0, 1, budget), Job(specs["hang"], "ur", 0, 1, budget, timeout=3.0),
            *make_jobs([specs["never"]], ["ur"], runs=2, budget=budget)]
    result = run_campaign(jobs, tmp_path, workers=2)
    by_spec = {(r["spec"], r["run"]): r for r in result.rows}
    crash, hang = by_spec[(specs["segfault"], 0)], by_spec[(specs["hang"], 0)]
    assert crash["status"] == "error" and crash["error"] == "worker died: signal SIGSEGV"
    assert hang["status"] == "error" and hang["error"].startswith("timed out after 3 s")
    assert all(by_spec[(specs["never"], i)]["status"] == "ok" for i in range(2))
    assert [t["errors"] for t in result.table] == [1, 1, 0]


def test_a_failing_run_is_an_error_row_not_a_crash(specs) -> None:
    row = run_job(Job(specs["never"], "sa", 0, 1, Budget(max_simulations=5), options={"temperature": 1}))
    assert row["status"] == "error" and "unknown option(s) temperature" in row["error"]
    row = run_job(Job(specs["never"] + ".missing", "sa", 0, 1, Budget(max_simulations=5)))
    assert row["status"] == "error" and "no such spec file" in row["error"]


def test_unpicklable_factory_is_refused(specs, tmp_path) -> None:
    job = Job(specs["never"], "ur", 0, 1, Budget(max_simulations=5), factory=lambda ref: None)  # type: ignore
    with pytest.raises(CampaignError, match="top-level function"):
        run_campaign([job], tmp_path)


KILLED = """\
import sys
from fmu_falsifier.budget import Budget
from fmu_falsifier.campaign import make_jobs, run_campaign

def main():
    jobs = make_jobs({specs!r}, ["ur", "sa"], runs=3, budget=Budget(max_simulations={sims}), base_seed=11)
    result = run_campaign(jobs, sys.argv[1], workers=2,
                          progress=lambda row, done, total: print("done", done, flush=True))
    print("interrupted" if result.interrupted else "complete", result.interrupted, flush=True)
    return 130 if result.interrupted else 0

if __name__ == "__main__":
    sys.exit(main())
"""


@pytest.mark.parametrize("signum", [signal.SIGINT, signal.SIGTERM])
def test_killed_half_way_then_resumed_gives_the_same_table(signum, reference, specs, tmp_path) -> None:
    out = tmp_path / "out"
    script = tmp_path / "campaign_script.py"
    script.write_text(KILLED.format(specs=[specs["easy"], specs["hard"]], sims=60))
    proc = subprocess.Popen([sys.executable, str(script), str(out)], stdout=subprocess.PIPE, text=True,
                            env={**os.environ, "PYTHONUNBUFFERED": "1"})
    assert proc.stdout is not None
    for line in proc.stdout:                   # wait for the third finished run, then interrupt
        if line.startswith("done 3"):
            break
    proc.send_signal(signum)
    rest, _ = proc.communicate(timeout=60)
    assert proc.returncode == 130, rest
    assert f"interrupted {signum.name}" in rest
    done = read_results(out / "results.jsonl")
    assert 3 <= len(done) < 12
    assert (out / "table.md").exists()
    assert json.loads((out / "table.json").read_text())["interrupted"] == signum.name
    if any(r["status"] == "ok" for r in done):
        assert (out / "best_counterexample.json").exists()

    resumed = run_campaign(campaign_jobs(specs), out, workers=2, resume=True)
    assert resumed.complete and resumed.skipped == len(done)
    assert stable(resumed.table) == stable(reference.table)


def test_dask_cluster_runs_the_same_campaign(reference, specs, tmp_path) -> None:
    import dask
    from distributed import LocalCluster

    jobs = campaign_jobs(specs) + [Job(specs["segfault"], "ur", 0, 1, Budget(max_simulations=30))]
    with dask.config.set({"distributed.scheduler.allowed-failures": 0}):
        with LocalCluster(n_workers=2, threads_per_worker=1, processes=True,
                          dashboard_address=None) as cluster:
            t0 = time.monotonic()
            result = run_campaign(jobs, tmp_path, dask_scheduler=cluster.scheduler_address)
            assert time.monotonic() - t0 < 90
    crash = next(r for r in result.rows if r["spec"] == specs["segfault"])
    assert crash["status"] == "error" and "KilledWorker" in crash["error"]
    others = summarize(r for r in result.rows if r["spec"] != specs["segfault"])
    assert stable(others) == stable(reference.table)
    assert {r["pid"] for r in result.rows if r["status"] == "ok"} - {os.getpid()}  # ran in the workers


def test_a_shipped_spec_runs_from_its_text_and_the_cached_fmu(fmu_path, tmp_path, monkeypatch) -> None:
    import shutil
    from dataclasses import replace

    from fmu_falsifier.campaign.shipping import CACHE_ENV, pack_spec, run_shipped, store_fmu

    monkeypatch.setenv(CACHE_ENV, str(tmp_path / "cache"))
    shutil.copy(fmu_path("FaultyError"), tmp_path / "model.fmu")
    spec = write_spec(tmp_path, "gone", Path("model.fmu"), "always (y < 5)")
    factory, data = pack_spec(spec)
    (tmp_path / "model.fmu").unlink()                 # the worker sees neither the spec nor the FMU
    Path(spec).unlink()
    with pytest.raises(CampaignError, match="another SHA-256"):
        store_fmu(factory, data[:-1] + bytes([data[-1] ^ 1]))
    row = run_shipped(replace(Job(spec, "ur", 0, 1, Budget(max_simulations=5)), factory=factory), data)
    assert row["status"] == "ok" and row["spec"] == spec and row["simulations"] == 5
    assert factory.fmu_file.read_bytes() == data and factory.fmu_file.parent.name == factory.fmu_sha256


def test_the_table_counts_robust_counterexamples_apart() -> None:
    """``robust`` counts the falsifying runs whose counterexample holds under every setting."""
    def row(run: int, holds: list[bool | None]) -> dict:
        return {"spec": "s", "method": "m", "run": run, "status": "ok", "falsified": bool(holds[0]),
                "robustness": -0.1 if holds[0] else 0.1, "simulations": 5, "wall_seconds": 1.0,
                "confirmation_simulations": len(holds),
                "confirmations": [{"solver": "cvode", "holds": h} for h in holds]}

    rows = [row(0, [True, True, True]), row(1, [True, False, True]), row(2, [True, None, True]),
            row(3, [False, True, True])]
    (t,) = summarize(rows)
    assert (t["falsified"], t["robust"], t["confirmation_simulations"]) == (3, 1, 12)
    assert "| 3/4 | 1/3 |" in table_markdown([t])
