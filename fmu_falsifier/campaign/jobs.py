"""Campaign jobs: picklable descriptions of one run, and running one to its result row.

A :class:`Job` names a spec reference and the top-level *problem factory* that turns it into a
:class:`~fmu_falsifier.problem.Problem`, a method name and its options, a seed and a budget.
Workers build their own problems (FMUs are not picklable) and cache them per process and
thread, so a worker opens each FMU once. Run ``i``'s seed is :func:`run_seed` of the campaign's
base seed and ``i`` (the same for every method: common random numbers).
"""

from __future__ import annotations

import hashlib
import os
import socket
import threading
import time
import traceback
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from ..budget import Budget
from ..errors import FalsifierError
from ..jsonio import plain
from ..report import run_document

if TYPE_CHECKING:
    from ..problem import Problem
    from ..search.base import Result
    from ..spec import Spec

ProblemFactory = Callable[[str], "Problem | ProblemSetup"]
Row = dict[str, Any]

#: The fields of a result row taken from the run's ``run --json`` document (:func:`~fmu_falsifier.report.run_document`).
ROW_FIELDS = ("falsified", "robustness", "confirmed_robustness", "confirmations", "critical_time",
              "critical_predicate", "simulations", "failed_simulations", "linearizations",
              "confirmation_simulations", "wall_seconds", "stop_reason", "gradient_check")


class CampaignError(FalsifierError, ValueError):
    """A campaign that cannot start (unpicklable job, existing results without ``resume``...)."""


@dataclass(frozen=True)
class ProblemSetup:
    """What a problem factory may return instead of a bare Problem: the problem and strategy defaults.

    ``defaults`` are strategy options for every method (e.g. the spec's input parameterization);
    ``method_options`` apply only when the job's method is ``method`` (as a spec's ``[search]``
    options do). A job's own options override both.
    """

    problem: Problem
    defaults: Mapping[str, Any] = field(default_factory=dict)
    method: str | None = None
    method_options: Mapping[str, Any] = field(default_factory=dict)
    #: a spec's own options per method (its input class for the descents), used instead of the above
    options_of: Callable[[str], dict[str, Any]] | None = None
    #: candidates every run simulates first and starts from (a spec's ``[search] warm_start``)
    warm_start: tuple[Any, ...] = ()

    def options_for(self, method: str, options: Mapping[str, Any]) -> dict[str, Any]:
        if self.options_of is not None:
            opts = self.options_of(method)
        else:
            opts = dict(self.defaults)
            if method == self.method:
                opts.update(self.method_options)
        opts.update(options)
        return opts


def load_problem(spec_ref: str) -> ProblemSetup:
    """The default problem factory: a spec file, ``"path/to/spec.toml"`` or ``"path.toml#requirement"``.

    Returns the spec's problem with its input parameterization (when an input is not ``grid``)
    and its ``[search]`` options as strategy defaults.
    """
    from ..spec import load_spec

    path, _, requirement = str(spec_ref).partition("#")
    return spec_setup(load_spec(path), requirement or None)


def spec_setup(spec: Spec, requirement: str | None) -> ProblemSetup:
    """A loaded spec's problem for ``requirement`` (``None``: its only one) with its strategy defaults."""
    defaults: dict[str, Any] = {}
    if any(i.parameterization != "grid" for i in spec.inputs):
        defaults["parameterization"] = spec.parameterization()
    # the spec's strategy options, as `run` and `check` build them: a declared input class keeps every
    # method's descent in it (a campaign's counterexamples lie in the class, as the CLI's do)
    from ..report import read_warm_start

    problem = spec.problem(requirement)
    return ProblemSetup(problem, defaults, spec.method, dict(spec.method_options),
                        options_of=spec.strategy_options,
                        warm_start=tuple(read_warm_start(p, problem) for p in spec.warm_start))


def run_seed(base_seed: int, run: int) -> int:
    """The seed of run ``run`` of a campaign with ``base_seed`` (deterministic, well spread)."""
    return int(np.random.SeedSequence([int(base_seed), int(run)]).generate_state(1, dtype=np.uint32)[0])


@dataclass(frozen=True)
class Job:
    """One run of a campaign: picklable, so it can be sent to a worker process or a Dask worker.

    ``factory`` must be a top-level (importable) callable ``(spec) -> Problem``; ``method`` and
    ``options`` are given to :func:`~fmu_falsifier.search.registry.make_strategy`. ``label``
    names the method in the results (default: ``method``), so one method can appear with two
    option sets. ``timeout`` (seconds of wall clock) kills a run that does not end (local mode).
    """

    spec: str
    method: str
    run: int
    seed: int
    budget: Budget
    factory: ProblemFactory = load_problem
    options: Mapping[str, Any] = field(default_factory=dict)
    label: str | None = None
    timeout: float | None = None
    #: check the gradient against differences of the simulation before its first use (the default)
    check_gradient: bool = True

    @property
    def method_label(self) -> str:
        return self.label or self.method

    @property
    def key(self) -> tuple[str, str, int]:
        return (self.spec, self.method_label, self.run)


def make_jobs(specs: Sequence[str], methods: Sequence[str], runs: int, *, budget: Budget, base_seed: int = 0,
              factory: ProblemFactory = load_problem, options: Mapping[str, Mapping[str, Any]] | None = None,
              timeout: float | None = None, check_gradient: bool = True) -> list[Job]:
    """Every ``(spec, method, run)`` job, run ``i`` seeded with :func:`run_seed` ``(base_seed, i)``.

    ``options`` maps a method name to its strategy options; ``check_gradient=False`` trusts the
    gradients unchecked (``experiment --no-gradient-check``).
    """
    if runs < 1:
        raise CampaignError(f"runs must be at least 1, got {runs}")
    options = options or {}
    return [Job(str(spec), method, i, run_seed(base_seed, i), budget, factory, dict(options.get(method, {})),
                timeout=timeout, check_gradient=check_gradient)
            for spec in specs for method in methods for i in range(runs)]


# -- one run (in a worker) ----------------------------------------------------------------------------

_cache = threading.local()


def _setup(job: Job) -> ProblemSetup:
    """The job's problem (and strategy defaults), built once per (process, thread) and factory/spec."""
    store = getattr(_cache, "problems", None)
    if store is None:
        store = _cache.problems = {}
    fkey = (getattr(job.factory, "__module__", ""),
            getattr(job.factory, "cache_key", None) or getattr(job.factory, "__qualname__", repr(job.factory)),
            job.spec)
    if fkey not in store:
        made = job.factory(job.spec)
        store[fkey] = made if isinstance(made, ProblemSetup) else ProblemSetup(made)
    return store[fkey]


def run_job(job: Job) -> Row:
    """Run one job to its result row (never raises for a failing run: that is an error row)."""
    from ..search.base import falsify
    from ..search.registry import make_strategy

    t0 = time.perf_counter()
    try:
        setup = _setup(job)
        strategy = make_strategy(job.method, **setup.options_for(job.method, job.options))
        result = falsify(setup.problem, search=strategy, budget=job.budget, seed=job.seed,
                         check_gradient=job.check_gradient, warm_start=setup.warm_start)
    except Exception as exc:  # a bad spec, option or FMU: recorded, the campaign goes on
        return error_row(job, f"{type(exc).__name__}: {exc}", detail=traceback.format_exc(limit=8),
                         wall_seconds=time.perf_counter() - t0)
    return result_row(job, result, setup.problem)


def spec_fingerprint(spec: str) -> str | None:
    """The first 16 hex digits of the SHA-256 of the spec file's text (``spec`` may end in ``#REQUIREMENT``),
    ``None`` when it is not a readable file: a resumed campaign re-runs a row whose spec changed since."""
    try:
        return hashlib.sha256(Path(spec.partition("#")[0]).read_bytes()).hexdigest()[:16]
    except OSError:
        return None


def _base_row(job: Job) -> Row:
    return {"spec": job.spec, "spec_sha": spec_fingerprint(job.spec), "method": job.method_label,
            "run": job.run, "seed": job.seed,
            "strategy": job.method, "options": plain(dict(job.options), nonfinite="null", unknown=repr),
            "budget": {"max_simulations": job.budget.max_simulations, "max_seconds": job.budget.max_seconds,
                       "max_linearizations": job.budget.max_linearizations},
            "host": socket.gethostname(), "pid": os.getpid()}


def result_row(job: Job, result: Result, problem: Problem) -> Row:
    """The JSON row of a finished run: the :data:`ROW_FIELDS` of its run document, its best candidate."""
    row = _base_row(job)
    row.update({"status": "ok", "error": None})
    requirement = job.spec.partition("#")[2] or problem.requirement.name
    doc = run_document(result, spec=job.spec, requirement=requirement, seed=job.seed)
    row.update(plain({k: doc[k] for k in ROW_FIELDS}, nonfinite="null"))
    row["name"] = problem.name   # the spec's own name and the requirement, as the verdict lines say it
    best = result.best
    row["candidate"] = None if best is None else candidate_dict(problem, best.candidate)
    return row


def error_row(job: Job, message: str, *, detail: str | None = None, wall_seconds: float | None = None) -> Row:
    """The JSON row of a run that could not finish (its worker died, timed out, or it raised)."""
    row = _base_row(job)
    row.update({"status": "error", "error": message, "detail": detail, "falsified": False, "robustness": None,
                "confirmed_robustness": None, "simulations": None, "failed_simulations": None,
                "linearizations": None, "confirmations": [], "confirmation_simulations": None,
                "wall_seconds": wall_seconds, "stop_reason": "error",
                "candidate": None})
    return row


def candidate_dict(problem: Problem, cand: Any) -> dict[str, Any]:
    """A candidate as JSON: start values and inputs by name, on the problem's grid."""
    return {"origin": cand.origin,
            "x0": {n: float(v) for n, v in zip(problem.initial.names, cand.x0, strict=True)},
            "fixed_start": {k: float(v) for k, v in problem.fixed_start.items()},
            "times": {"start": float(problem.times[0]), "step": float(problem.times[1] - problem.times[0])
                      if len(problem.times) > 1 else 0.0, "n": int(len(problem.times))},
            "w": {n: [float(x) for x in row] for n, row in zip(problem.inputs.names, cand.w, strict=True)},
            "params": None if cand.params is None else [float(x) for x in cand.params]}
