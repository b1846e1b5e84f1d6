"""Running jobs on this machine: supervised worker processes, one job at a time each.

This is deliberately not a ``ProcessPoolExecutor``: when an FMU kills its process (segfault,
abort) an executor breaks *every* pending future and cannot say which job did it. Here the
supervisor knows which job each worker holds, so the dead worker's run is recorded as an error
row (``worker died: signal SIGSEGV``), a fresh worker takes its place and the campaign goes on.
The same mechanism enforces a per-job wall-clock ``timeout`` (a hung FMU is killed and
recorded). The process mechanics are :mod:`fmu_falsifier.supervisor`'s.
"""

from __future__ import annotations

import time
from collections import deque
from collections.abc import Callable, Sequence
from typing import Any

from ..supervisor import ExitStatus, ProcessLost, Supervised, prepare_child, wait_any
from .jobs import CampaignError, Job, Row, error_row, run_job

#: Workers that die before they are ready, in a row, before the campaign gives up.
STARTUP_FAILURES = 3
#: Seconds a worker gets to stop by itself before it is killed.
STOP_GRACE = 2.0
#: How often the supervising loop looks at the stop flag and the timeouts (seconds).
POLL = 0.2


def worker_main(conn: Any) -> None:
    """A worker process: say it is ready, then run the jobs it is sent one at a time until told to stop."""
    prepare_child()                   # the supervisor decides when we stop; it terminates us
    from ..search import registry  # noqa: F401  (import the search code before the first job)

    conn.send(("ready", None))
    while True:
        try:
            job = conn.recv()
        except (EOFError, OSError):
            return
        if job is None:
            return
        conn.send(("row", run_job(job)))


class _Worker:
    """One supervised worker process and the job it holds."""

    def __init__(self) -> None:
        self.child = Supervised(worker_main, name="fmu-falsify-worker")
        self.ready = False
        self.job: Job | None = None
        self.since = 0.0

    def give(self, job: Job) -> None:
        self.job, self.since = job, time.monotonic()
        try:
            self.child.send(job)
        except ProcessLost:
            pass                      # noticed as a dead worker on the next look

    def overdue(self) -> bool:
        return (self.ready and self.job is not None and self.job.timeout is not None
                and time.monotonic() - self.since > self.job.timeout)

    def receive(self) -> Row | None:
        """The row of the finished job, if one arrived (handles the ready message)."""
        while self.child.poll():
            try:
                kind, payload = self.child.receive(0)
            except ProcessLost:
                return None
            if kind == "ready":
                self.ready = True
                self.since = time.monotonic()     # a job's timeout starts when its worker is ready
            else:
                return payload
        return None

    def lost_row(self) -> Row:
        """The error row of the job of a worker that died or overran its job's timeout."""
        assert self.job is not None
        seconds = time.monotonic() - self.since
        if not self.child.alive:
            return error_row(self.job, _death(self.child.exit_status(None)), wall_seconds=seconds)
        assert self.job.timeout is not None
        return error_row(self.job, f"timed out after {self.job.timeout:g} s (worker killed)", wall_seconds=seconds)

    def stop(self, kill: bool = False) -> None:
        self.child.stop(graceful=not kill, grace=STOP_GRACE)


def run_local(todo: Sequence[Job], n_workers: int, record: Callable[[Row], None],
              stopped: Callable[[], bool]) -> None:
    """Feed ``todo`` to supervised workers; a dead or overdue worker's job becomes an error row.

    ``record(row)`` is called for every finished job; the loop returns early once ``stopped()``.
    """
    queue = deque(todo)
    pool = [_Worker() for _ in range(max(1, min(n_workers, len(queue))))]
    startup_failures = 0
    try:
        while queue or any(w.job is not None for w in pool):
            if stopped():
                return
            for w in pool:
                if w.job is None and queue:
                    w.give(queue.popleft())
            wait_any([w.child for w in pool if w.job is not None], POLL)
            for i, w in enumerate(pool):
                if w.job is None:
                    continue
                row = w.receive()
                if row is not None:
                    w.job, startup_failures = None, 0
                    record(row)
                    continue
                if w.child.alive and not w.overdue():
                    continue
                if not w.child.alive and not w.ready:  # died while starting: not the job's fault; retry it
                    startup_failures += 1
                    if startup_failures >= STARTUP_FAILURES:
                        raise CampaignError(
                            f"{startup_failures} worker processes died while starting "
                            f"({_death(w.child.exit_status(None))}); if the campaign is started from a "
                            "script, guard it with if __name__ == '__main__':")
                    queue.appendleft(w.job)
                else:
                    record(w.lost_row())
                w.job = None
                w.stop(kill=True)
                pool[i] = _Worker()
    finally:
        for w in pool:
            w.stop(kill=w.job is not None)


def _death(status: ExitStatus) -> str:
    """``worker died: signal SIGSEGV`` (or ``exit status N``)."""
    return "worker died" if status.code is None else f"worker died: {status.short()}"
