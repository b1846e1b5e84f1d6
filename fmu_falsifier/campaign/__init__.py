"""Experiment campaigns: N runs × methods × specs, streamed to JSONL, resumable, local or on Dask.

A campaign is a list of :class:`Job` values — picklable descriptions of one run (a spec reference
and the top-level *problem factory* that turns it into a :class:`~fmu_falsifier.problem.Problem`,
a method name and its options, a seed and a budget). Workers build their own problems (FMUs are
not picklable) and cache them per process and thread, so a worker opens each FMU once.

Every finished run is appended to ``out_dir/results.jsonl`` as one JSON line (flushed and
fsync'ed) the moment it ends, so nothing done is lost; ``resume=True`` skips every
``(spec, method, run)`` key already in the file. Run ``i``'s seed is :func:`run_seed` of the
campaign's base seed and ``i`` (the same for every method: common random numbers).

Execution
---------
*Local* (default): ``workers`` supervised worker processes (``multiprocessing`` "spawn"), each
fed one job at a time through a pipe. This is deliberately not a ``ProcessPoolExecutor``: when
an FMU kills its process (segfault, abort) an executor breaks *every* pending future and cannot
say which job did it. Here the supervisor knows which job each worker holds, so the dead
worker's run is recorded as an error row (``worker died: signal SIGSEGV``), a fresh worker
takes its place and the campaign goes on. The same mechanism enforces a per-job wall-clock
``timeout`` (a hung FMU is killed and recorded), and shuts the workers down on an interrupt.

*Dask*: ``dask_scheduler=ADDRESS`` (a scheduler file, or a ``distributed`` cluster / client)
submits the same jobs to a Dask cluster whose workers need not see the client's files: a spec
job travels with the spec's text, its FMU's bytes are sent once per worker and cached there by
SHA-256 (:mod:`.shipping`), and every worker must run the client's fmu-falsifier version. A task
whose worker dies is retried by Dask and, once Dask gives up (``KilledWorker``), recorded as an
error row. See ``docs/cluster.md``.

Rooms: :mod:`.jobs` (jobs and one run to its row), :mod:`.store` (the JSONL file, the table),
:mod:`.local` (supervised worker processes), :mod:`.shipping` (a spec and its FMU to a worker
that does not see them), :mod:`.dask_runner`, :mod:`.runner` (:func:`run_campaign`).

Interrupts: SIGINT and SIGTERM stop the campaign cleanly — the workers are terminated, the
JSONL already holds every finished run, and ``table.md``, ``table.json`` and
``best_counterexample.json`` are written from it. ``CampaignResult.interrupted`` names the
signal; run again with ``resume=True`` to finish.

>>> jobs = make_jobs(["specs/steam_condenser.toml"], ["ur", "sa+gd"], runs=10,
...                  budget=Budget(max_simulations=500), base_seed=1)        # doctest: +SKIP
>>> result = run_campaign(jobs, "out/sc", workers=2)                        # doctest: +SKIP
>>> print(result.markdown())                                               # doctest: +SKIP
"""

from .jobs import (
    CampaignError,
    Job,
    ProblemSetup,
    candidate_dict,
    error_row,
    load_problem,
    make_jobs,
    result_row,
    run_job,
    run_seed,
)
from .local import STARTUP_FAILURES
from .runner import run_campaign
from .store import (
    BEST,
    RESULTS,
    TABLE_JSON,
    TABLE_MD,
    CampaignResult,
    best_row,
    read_results,
    summarize,
    table_markdown,
)

__all__ = ["Job", "ProblemSetup", "make_jobs", "run_seed", "load_problem", "run_job", "run_campaign",
           "CampaignResult", "CampaignError", "summarize", "table_markdown", "read_results", "best_row",
           "candidate_dict", "result_row", "error_row", "RESULTS", "TABLE_MD", "TABLE_JSON", "BEST",
           "STARTUP_FAILURES"]
