"""Running a campaign: check the jobs, skip what is recorded, run the rest locally or on Dask.

Interrupts: SIGINT and SIGTERM stop the campaign cleanly — the workers are terminated, the
JSONL already holds every finished run, and the table and best run are written from it.
:attr:`CampaignResult.interrupted <fmu_falsifier.campaign.CampaignResult.interrupted>` names the
signal; run again with ``resume=True`` to finish.
"""

from __future__ import annotations

import os
import pickle
import signal
import threading
from collections.abc import Callable, Sequence
from dataclasses import replace
from pathlib import Path
from typing import Any

from ..jsonio import write_json
from .dask_runner import run_dask
from .jobs import CampaignError, Job, Row, spec_fingerprint
from .local import run_local
from .store import CAMPAIGN_JSON, RESULTS, CampaignResult, finish, open_results, read_results, row_key

Progress = Callable[[Row, int, int], None]


class StopSignals:
    """SIGINT/SIGTERM set a flag the supervising loops poll (nothing is torn down mid-write).

    A second signal raises ``KeyboardInterrupt`` at once (the workers are still terminated).
    Signal handlers can only be set in the main thread; elsewhere this does nothing.
    """

    def __init__(self) -> None:
        self.signal: str | None = None
        self._old: dict[int, Any] = {}

    def __enter__(self) -> StopSignals:
        if threading.current_thread() is threading.main_thread():
            for s in (signal.SIGINT, signal.SIGTERM):
                self._old[s] = signal.signal(s, self._handle)
        return self

    def _handle(self, signum: int, frame: Any) -> None:
        if self.signal is not None:  # a second signal: stop waiting for anything
            raise KeyboardInterrupt
        self.signal = signal.Signals(signum).name

    def stopped(self) -> bool:
        return self.signal is not None

    def __exit__(self, *exc: Any) -> None:
        for s, old in self._old.items():
            signal.signal(s, old)


def _check_jobs(jobs: Sequence[Job]) -> None:
    """Keys unique, every job picklable (it travels to a worker)."""
    keys = [j.key for j in jobs]
    if len(set(keys)) != len(keys):
        dup = next(k for k in keys if keys.count(k) > 1)
        raise CampaignError(f"two jobs have the same (spec, method, run) key {dup}; give them labels")
    for j in jobs:
        try:
            pickle.dumps(j)
        except Exception as exc:
            raise CampaignError(f"job {j.key} cannot be sent to a worker ({exc}); the problem factory "
                                "must be a top-level function and the options plain values") from exc


def _to_do(jobs: Sequence[Job], out: Path, resume: bool, retry_errors: bool, overwrite: bool) -> list[Job]:
    """The jobs not yet recorded in ``out/results.jsonl`` (all of them without ``resume``)."""
    results = out / RESULTS
    if results.exists() and results.stat().st_size and not resume:
        if not overwrite:
            raise CampaignError(f"{results} already has results: resume the campaign (resume=True, "
                                "fmu-falsify experiment --resume) or start again (overwrite=True, or "
                                "remove the folder)")
        results.unlink()
    recorded = {row_key(r): r for r in read_results(results)} if resume else {}
    return [j for j in jobs if j.key not in recorded
            or (retry_errors and recorded[j.key].get("status") != "ok")
            or _stale(recorded[j.key], j)]


def _stale(row: Row, job: Job) -> bool:
    """A recorded row of a spec whose text has changed since (rows written before fingerprints count as current)."""
    old = row.get("spec_sha")
    return old is not None and old != spec_fingerprint(job.spec)


def run_campaign(jobs: Sequence[Job], out_dir: str | Path, *, workers: int | None = None,
                 dask_scheduler: Any = None, resume: bool = False, retry_errors: bool = False,
                 progress: Progress | None = None, timeout: float | None = None,
                 overwrite: bool = False) -> CampaignResult:
    """Run ``jobs``, streaming each finished run to ``out_dir/results.jsonl``.

    ``workers``: local worker processes (default: the CPU count). ``dask_scheduler``: a Dask
    scheduler address (or a ``distributed`` Client / cluster) to run on instead. ``resume``:
    skip the jobs whose key is already recorded (``retry_errors`` re-runs recorded error rows).
    Without ``resume``, existing results are an error unless ``overwrite``. ``progress(row,
    done, total)`` is called after each run. ``timeout``: per-job wall-clock limit (local mode;
    a job's own ``timeout`` wins). Returns the :class:`CampaignResult`; on SIGINT/SIGTERM it
    returns early with ``interrupted`` set after writing the table and best counterexample.
    """
    jobs = list(jobs)
    _check_jobs(jobs)
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    todo = _to_do(jobs, out, resume, retry_errors, overwrite)
    skipped = len(jobs) - len(todo)
    if timeout is not None:
        todo = [j if j.timeout is not None else replace(j, timeout=timeout) for j in todo]
    write_json(out / CAMPAIGN_JSON, {"jobs": len(jobs), "todo": len(todo), "skipped": skipped, "resume": resume,
                                     "specs": list(dict.fromkeys(j.spec for j in jobs)),
                                     "methods": list(dict.fromkeys(j.method_label for j in jobs))}, indent=1)
    writer = open_results(out)
    done = [0]

    def record(row: Row) -> None:
        writer.write(row)
        done[0] += 1
        if progress is not None:
            progress(row, done[0], len(todo))

    interrupted: str | None = None
    try:
        with StopSignals() as stop:
            try:
                if not todo:
                    pass
                elif dask_scheduler is not None:
                    run_dask(todo, dask_scheduler, record, stop.stopped)
                else:
                    run_local(todo, workers or os.cpu_count() or 1, record, stop.stopped)
            except KeyboardInterrupt:
                stop.signal = stop.signal or "SIGINT"
            interrupted = stop.signal
    finally:
        writer.close()
    return finish(out, jobs, interrupted, skipped)
