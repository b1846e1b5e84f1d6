"""Running jobs on a Dask cluster: the same jobs, submitted to ``distributed``.

A task whose worker dies is retried by Dask and, once Dask gives up (``KilledWorker``),
recorded as an error row. The spec and its FMU must be reachable from the workers (the same
paths), since every worker builds its own problem from the job.
"""

from __future__ import annotations

import os
import time
from collections.abc import Callable, Sequence
from typing import Any

from .jobs import Job, Row, error_row, run_job


def run_dask(todo: Sequence[Job], scheduler: Any, record: Callable[[Row], None],
             stopped: Callable[[], bool]) -> None:
    """Run ``todo`` on the cluster at ``scheduler`` (an address, a cluster or a ``distributed.Client``)."""
    from distributed import Client

    own = False
    if isinstance(scheduler, Client):
        client = scheduler
    else:
        address = getattr(scheduler, "scheduler_address", scheduler)
        client, own = Client(address, set_as_default=False), True
    try:
        futures = {}
        for j in todo:
            fut = client.submit(run_job, j, pure=False, key=f"fmu-falsify-{j.run}-{os.urandom(6).hex()}")
            futures[fut] = j
        pending = list(futures)
        while pending:
            if stopped():
                client.cancel(pending)
                return
            done = [f for f in pending if f.done()]
            if not done:
                time.sleep(0.1)
                continue
            finished = set(done)
            pending = [f for f in pending if f not in finished]
            for fut in done:
                job = futures[fut]
                try:
                    row = fut.result()
                except Exception as exc:  # KilledWorker (a crashed worker), CancelledError, ...
                    row = error_row(job, f"{type(exc).__name__}: {exc}")
                record(row)
    finally:
        if own:
            client.close()
