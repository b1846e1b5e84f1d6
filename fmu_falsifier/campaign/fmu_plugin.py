"""The Dask worker plugin that puts a shipped FMU into every worker's cache, once per worker.

The scheduler keeps a registered plugin and runs its ``setup`` on every worker, including a
worker that joins (or is restarted by its nanny) in the middle of a campaign, so an FMU's bytes
can never be lost with a dead worker, as data scattered only to workers could. Imported by
:mod:`.dask_runner` only when a campaign runs on Dask (``distributed`` loads lazily).
"""

from __future__ import annotations

from typing import Any

from distributed.diagnostics.plugin import WorkerPlugin

from .shipping import ShippedSpec, store_fmu


class FmuCachePlugin(WorkerPlugin):
    """Writes one FMU (``data``, the bytes of ``factory``'s FMU) into the worker's cache folder."""

    def __init__(self, factory: ShippedSpec, data: bytes) -> None:
        self.factory, self.data = factory, data
        self.name = f"fmu-falsifier-fmu-{factory.fmu_sha256[:20]}-{factory.fmu_name}"  # the file it writes

    def setup(self, worker: Any) -> None:
        store_fmu(self.factory, self.data)
