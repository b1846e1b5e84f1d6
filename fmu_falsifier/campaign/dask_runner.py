"""Running jobs on a Dask cluster: the same jobs, submitted to ``distributed``, specs shipped.

The workers need not see the client's files: a job of the default problem factory (a spec
file) travels with the spec's text, and its FMU's bytes go once to every worker (a worker
plugin, :mod:`.fmu_plugin`, so a worker that joins later gets them too) and are cached there by
SHA-256 (:mod:`.shipping`). Rows come back to the client, which alone writes the
results file. Before submitting, every worker must run the client's fmu-falsifier version
(:func:`check_workers`). A task whose worker dies is retried by Dask and, once Dask gives up
(``KilledWorker``), recorded as an error row. Jobs of another factory are sent as they are:
whatever that factory reads must be reachable from the workers.
"""

from __future__ import annotations

import os
import time
from collections.abc import Callable, Sequence
from dataclasses import replace
from typing import Any

from ..errors import FalsifierError
from .jobs import CampaignError, Job, Row, error_row, load_problem, run_job
from .shipping import pack_spec, run_shipped

#: Seconds to wait for the first worker to join the scheduler.
WORKER_WAIT = 60.0
PACKAGE = "fmu-falsifier"  # its distribution name, as importlib.metadata knows it


def check_workers(client: Any, wait: float = WORKER_WAIT) -> None:
    """At least one worker, and every worker running the client's fmu-falsifier version."""
    from .. import __version__

    try:
        client.wait_for_workers(1, timeout=wait)
    except TimeoutError:
        raise CampaignError(f"no Dask worker joined the scheduler at {client.scheduler.address} "
                            f"within {wait:g} s") from None
    versions = client.get_versions(check=False, packages=[PACKAGE])
    bad = {addr: info.get("packages", {}).get(PACKAGE) for addr, info in versions.get("workers", {}).items()}
    bad = {addr: v for addr, v in bad.items() if v != __version__}
    if bad:
        addr, v = next(iter(sorted(bad.items())))
        found = "no fmu-falsifier installed" if v is None else f"fmu-falsifier {v}"
        raise CampaignError(f"Dask worker {addr} has {found}, the client {__version__} ({len(bad)} worker(s) "
                            "differ): install the same fmu-falsifier version on every worker")


def ship(client: Any, todo: Sequence[Job], record: Callable[[Row], None],
         plugins: list[str]) -> list[tuple[Job, Callable, tuple]]:
    """``(job, function, arguments)`` to submit for every job; a spec that cannot be shipped is error rows.

    Each spec is read once and each FMU (by hash) is registered once as a worker plugin, which
    the scheduler runs on every worker, now and as workers join; ``plugins`` gets their names.
    """
    from .fmu_plugin import FmuCachePlugin

    packed: dict[str, Any] = {}
    calls = []
    for job in todo:
        if job.factory is not load_problem:
            calls.append((job, run_job, (job,)))
            continue
        path = job.spec.partition("#")[0]
        if path not in packed:
            try:
                factory, data = pack_spec(path)
            except (FalsifierError, OSError) as exc:
                packed[path] = f"{type(exc).__name__}: {exc}"
            else:
                packed[path] = factory
                plugin = FmuCachePlugin(factory, data)
                if plugin.name not in plugins:
                    client.register_plugin(plugin, name=plugin.name)
                    plugins.append(plugin.name)
        factory = packed[path]
        if isinstance(factory, str):
            record(error_row(job, factory))
            continue
        shipped = replace(job, factory=factory)
        calls.append((shipped, run_shipped, (shipped,)))
    return calls


def run_dask(todo: Sequence[Job], scheduler: Any, record: Callable[[Row], None],
             stopped: Callable[[], bool]) -> None:
    """Run ``todo`` on the cluster at ``scheduler``: an address, a scheduler file (``*.json``, as
    ``dask scheduler --scheduler-file`` writes it), a cluster or a ``distributed.Client``."""
    from distributed import Client

    own = False
    if isinstance(scheduler, Client):
        client = scheduler
    else:
        address = getattr(scheduler, "scheduler_address", scheduler)
        try:
            if isinstance(address, str) and address.endswith(".json") and os.path.isfile(address):
                client = Client(scheduler_file=address, set_as_default=False)   # dask scheduler --scheduler-file
            else:
                client = Client(address, set_as_default=False)
            own = True
        except (OSError, ValueError, TypeError) as exc:
            raise CampaignError(f"cannot reach the Dask scheduler at {address}: {exc}") from None
    plugins: list[str] = []
    try:
        check_workers(client)
        futures = {}
        for job, fn, args in ship(client, todo, record, plugins):
            fut = client.submit(fn, *args, pure=False, key=f"fmu-falsify-{job.run}-{os.urandom(6).hex()}")
            futures[fut] = job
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
        for name in plugins:               # the scheduler need not keep the FMUs after the campaign
            try:
                client.unregister_worker_plugin(name)
            except Exception:  # a worker or the scheduler already gone: nothing to keep
                pass
        if own:
            client.close()
