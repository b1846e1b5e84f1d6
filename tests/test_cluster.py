"""Campaigns on a real Dask cluster: a scheduler and workers started with the ``dask`` CLI.

The scheduler and the workers are separate processes whose working folder is an empty
temporary folder: the specs' relative paths (``specs/easy.toml``, and its ``fmu =
"../fmus/FaultyError.fmu"``) do not resolve there, so every run needs what the client ships —
the spec's text and the FMU's bytes. Addresses are loopback only; every process is killed in a
``finally``.
"""

from __future__ import annotations

import json
import os
import shutil
import signal
import subprocess
import sys
import time
from collections.abc import Iterator
from pathlib import Path

import pytest

from fmu_falsifier import __version__
from fmu_falsifier.budget import Budget
from fmu_falsifier.campaign import CampaignError, Job, make_jobs, read_results, run_campaign, summarize
from fmu_falsifier.campaign.shipping import CACHE_ENV, sha256

distributed = pytest.importorskip("distributed")

DASK = Path(sys.executable).with_name("dask")
START_TIMEOUT = 90.0
SPEC = """\
name = "{name}"
fmu = "../fmus/FaultyError.fmu"
horizon = 2.0
grid = 0.02

[inputs.w]
range = [-1.0, 1.0]
nominal = 0.0
parameterization = "hold"
control_points = 6

[parameters]
fault_mode = 0

[requirements.r]
formula = "{formula}"

[search]
method = "ur"
"""
SPECS = ["specs/easy.toml", "specs/hard.toml"]
#: the fields of the table that do not depend on timing
STABLE = ("spec", "method", "runs", "finished", "errors", "falsified", "avg_min_robustness",
          "avg_simulations", "median_simulations")


def stable(table: list[dict]) -> list[tuple]:
    return [tuple(t[k] for k in STABLE) for t in table]


def jobs(sims: int = 40) -> list[Job]:
    return make_jobs(SPECS, ["ur", "sa"], runs=3, budget=Budget(max_simulations=sims), base_seed=11)


class Cluster:
    """``dask scheduler`` and ``dask worker`` processes in ``folder`` (its own FMU cache inside)."""

    def __init__(self, folder: Path, workers: int = 2, env: dict[str, str] | None = None) -> None:
        folder.mkdir(parents=True)
        self.folder, self.procs, self.logs = folder, [], []
        self.file = folder / "scheduler.json"
        extra = env or {}
        env = {k: v for k, v in os.environ.items() if k not in ("PYTHONPATH", "PWD")}
        env.update({CACHE_ENV: str(folder / "fmu-cache"), "PYTHONUNBUFFERED": "1", **extra})
        try:
            self._start("scheduler", [str(DASK), "scheduler", "--host", "127.0.0.1", "--port", "0",
                                      "--scheduler-file", str(self.file), "--no-dashboard"], env)
            deadline = time.monotonic() + START_TIMEOUT
            while not (self.file.exists() and self.file.read_text().strip().endswith("}")):
                assert time.monotonic() < deadline, self.log_text()
                time.sleep(0.2)
            self.address = json.loads(self.file.read_text())["address"]
            assert self.address.startswith("tcp://127.0.0.1:")
            for i in range(workers):
                self._start(f"worker{i}", [str(DASK), "worker", "--scheduler-file", str(self.file),
                                           "--nworkers", "1", "--nthreads", "1", "--host", "127.0.0.1",
                                           "--no-dashboard"], env)
            with distributed.Client(self.address, set_as_default=False, timeout=START_TIMEOUT) as c:
                c.wait_for_workers(workers, timeout=START_TIMEOUT)
        except BaseException:
            self.stop()
            raise

    def _start(self, name: str, argv: list[str], env: dict[str, str]) -> None:
        log = (self.folder / f"{name}.log").open("w")
        self.logs.append(log)
        self.procs.append(subprocess.Popen(argv, cwd=self.folder, env=env, stdout=log, stderr=subprocess.STDOUT,
                                           start_new_session=True))

    def log_text(self) -> str:
        return "\n".join(p.read_text() for p in sorted(self.folder.glob("*.log")))

    def stop(self) -> None:
        for p in reversed(self.procs):           # workers first, each with its nanny's children
            if p.poll() is None:
                os.killpg(p.pid, signal.SIGKILL)
        for p in self.procs:
            p.wait(timeout=30)
        for log in self.logs:
            log.close()


@pytest.fixture(scope="module")
def client_dir(fmu_path, tmp_path_factory) -> Path:
    """The client's folder: specs/*.toml naming ../fmus/FaultyError.fmu (relative paths)."""
    d = tmp_path_factory.mktemp("client")
    (d / "specs").mkdir()
    (d / "fmus").mkdir()
    shutil.copy(fmu_path("FaultyError"), d / "fmus" / "FaultyError.fmu")
    (d / SPECS[0]).write_text(SPEC.format(name="easy", formula="always[1.5,2] (y < 0.4)"))
    (d / SPECS[1]).write_text(SPEC.format(name="hard", formula="always[1.5,2] (y < 0.75)"))
    return d


@pytest.fixture(scope="module")
def reference(client_dir, tmp_path_factory):
    """The same campaign on two local worker processes (``--workers 2``)."""
    old = os.getcwd()
    os.chdir(client_dir)
    try:
        return run_campaign(jobs(), tmp_path_factory.mktemp("reference"), workers=2)
    finally:
        os.chdir(old)


@pytest.fixture
def cluster(tmp_path) -> Iterator[Cluster]:
    c = Cluster(tmp_path / "cluster")
    try:
        yield c
    finally:
        c.stop()


def test_a_cluster_in_another_folder_gives_the_same_table(reference, client_dir, cluster, tmp_path,
                                                          monkeypatch) -> None:
    monkeypatch.chdir(client_dir)
    with distributed.Client(cluster.address, set_as_default=False) as c:
        seen = c.run(os.path.exists, SPECS[0])
        assert list(seen.values()) == [False, False]          # the workers do not see the specs
    missing = Job("specs/missing.toml", "ur", 0, 1, Budget(max_simulations=5))
    t0 = time.monotonic()
    result = run_campaign([*jobs(), missing], tmp_path / "out", dask_scheduler=cluster.address)
    assert time.monotonic() - t0 < 120
    lost = next(r for r in result.rows if r["spec"] == "specs/missing.toml")
    assert lost["status"] == "error" and "no such spec file" in lost["error"]
    others = [r for r in result.rows if r["spec"] != "specs/missing.toml"]
    assert all(r["status"] == "ok" for r in others), [r["error"] for r in others]
    assert stable(summarize(others)) == stable(reference.table)
    assert {r["pid"] for r in others} & {os.getpid()} == set()  # ran in the workers
    cached = cluster.folder / "fmu-cache" / sha256((client_dir / "fmus" / "FaultyError.fmu").read_bytes())
    assert [p.name for p in cached.iterdir()] == ["FaultyError.fmu"]   # one cached copy on this host


def test_the_cli_on_a_cluster_matches_workers_2(client_dir, cluster, tmp_path) -> None:
    def experiment(*where: str, out: str) -> dict:
        proc = subprocess.run([sys.executable, "-m", "fmu_falsifier.cli", "experiment", SPECS[0], "--methods",
                               "ur,sa", "--runs", "3", "--max-sims", "40", "--seed", "11", "--json",
                               "--out", str(tmp_path / out), *where],
                              cwd=client_dir, capture_output=True, text=True, timeout=300)
        assert proc.returncode == 0, proc.stderr
        return json.loads(proc.stdout)

    on_cluster = experiment("--dask-scheduler", cluster.address, out="dask")
    local = experiment("--workers", "2", out="local")
    assert on_cluster["runs"] == 6 and stable(on_cluster["table"]) == stable(local["table"])
    assert all(r["status"] == "ok" for r in read_results(on_cluster["results"]))


def test_a_worker_killed_mid_run_is_survived(reference, client_dir, cluster, tmp_path, monkeypatch) -> None:
    monkeypatch.chdir(client_dir)
    killed: list[str] = []
    with distributed.Client(cluster.address, set_as_default=False) as c:
        def kill_a_busy_worker(row: dict, done: int, total: int) -> None:
            if killed:
                return
            deadline = time.monotonic() + 30
            while time.monotonic() < deadline:
                busy = [addr for addr, keys in c.processing().items() if keys]
                if busy:
                    pid = c.run(os.getpid, workers=[busy[0]])[busy[0]]
                    os.kill(pid, signal.SIGKILL)       # the worker process; its nanny starts a new one
                    killed.append(busy[0])
                    return
                time.sleep(0.05)

        result = run_campaign(jobs(), tmp_path / "out", dask_scheduler=cluster.address,
                              progress=kill_a_busy_worker)
    assert killed, "no worker was busy to be killed"
    assert len(result.rows) == 12 and all(r["status"] == "ok" for r in result.rows), \
        [r["error"] for r in result.rows]
    assert stable(result.table) == stable(reference.table)


def test_resume_on_a_new_cluster(reference, client_dir, tmp_path, monkeypatch) -> None:
    monkeypatch.chdir(client_dir)
    out = tmp_path / "out"
    first = Cluster(tmp_path / "first")
    try:
        def interrupt(row: dict, done: int, total: int) -> None:
            if done == 3:
                os.kill(os.getpid(), signal.SIGINT)   # as Ctrl-C would: the campaign stops cleanly
        stopped = run_campaign(jobs(), out, dask_scheduler=first.address, progress=interrupt)
    finally:
        first.stop()
    assert stopped.interrupted == "SIGINT"
    done = read_results(out / "results.jsonl")
    assert 3 <= len(done) < 12
    second = Cluster(tmp_path / "second")            # a new scheduler, new workers, an empty FMU cache
    try:
        resumed = run_campaign(jobs(), out, dask_scheduler=second.address, resume=True)
    finally:
        second.stop()
    assert resumed.complete and resumed.skipped == len(done)
    assert stable(resumed.table) == stable(reference.table)


def test_a_worker_with_another_version_is_refused(client_dir, tmp_path, monkeypatch) -> None:
    monkeypatch.chdir(client_dir)
    other = tmp_path / "site" / "fmu_falsifier-9.9.0.dist-info"       # another install, first on sys.path
    other.mkdir(parents=True)
    (other / "METADATA").write_text("Metadata-Version: 2.1\nName: fmu-falsifier\nVersion: 9.9.0\n")
    cluster = Cluster(tmp_path / "cluster", workers=1, env={"PYTHONPATH": str(other.parent)})
    try:
        with pytest.raises(CampaignError, match=f"has fmu-falsifier 9.9.0, the client {__version__}"):
            run_campaign(jobs()[:1], tmp_path / "out", dask_scheduler=cluster.address)
    finally:
        cluster.stop()
    assert read_results(tmp_path / "out" / "results.jsonl") == []


def test_warm_starts_travel_with_the_spec(client_dir, cluster, tmp_path, monkeypatch) -> None:
    """A spec's ``[search] warm_start`` CSV is shipped with its text: workers in another folder read the
    client's file (not theirs, which they do not have), simulate it first and stop there."""
    monkeypatch.chdir(client_dir)
    (client_dir / "specs" / "warm").mkdir(exist_ok=True)
    (client_dir / "specs" / "warm" / "w1.csv").write_text("time,w\n0,1\n2,1\n")   # y(1.5) = 0.78 > 0.75
    spec = SPEC.format(name="warm", formula="always[1.5,2] (y < 0.75)") + 'warm_start = "warm/w1.csv"\n'
    (client_dir / "specs" / "warm.toml").write_text(spec)
    warm_jobs = make_jobs(["specs/warm.toml"], ["ur"], runs=2, budget=Budget(max_simulations=40), base_seed=3)
    result = run_campaign(warm_jobs, tmp_path / "out", dask_scheduler=cluster.address)
    assert all(r["status"] == "ok" for r in result.rows), [r["error"] for r in result.rows]
    assert [(r["falsified"], r["simulations"]) for r in result.rows] == [(True, 1), (True, 1)]
    (cached,) = (cluster.folder / "fmu-cache" / "warm").glob("*/w1.csv")
    assert cached.read_text() == "time,w\n0,1\n2,1\n"
