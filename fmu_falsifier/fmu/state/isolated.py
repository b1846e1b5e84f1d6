"""Run an FMU in a worker process, so that a crash or a hang costs one evaluation, not the search.

An FMU is native code: a segmentation fault or an endless loop inside it takes the Python
process with it. :class:`IsolatedSystem` has the interface of
:class:`~fmu_falsifier.fmu.FmuSystem` (names, ``variables``, ``capabilities``, ``simulate``,
``linearize``, ``close``, context manager) but runs the real ``FmuSystem`` in a worker process
(``multiprocessing``, "spawn" context by default, one pipe). Every call has a time budget
(``timeout``). A worker that dies (a signal, an exit) or overruns the budget is killed, its
temporary folder removed, and a fresh worker started; the call raises :class:`WorkerLost`, an
:class:`~fmu_falsifier.errors.FmuError` naming the FMU, the signal or the timeout and the budget,
so :meth:`Problem.evaluate <fmu_falsifier.problem.Problem.evaluate>` records a failed evaluation
and the search goes on. Errors the FMU reports normally (``fmi2Error``, NaN, a solver failure)
come back as the same exceptions ``FmuSystem`` raises.

The worker opens the FMU once (start-up: a fresh interpreter, the imports, extraction) and
serves every call after that with the same instance (``fmi2Reset`` between simulations), so
isolation costs one round trip through the pipe per call, not a start-up. Arrays and
:class:`~fmu_falsifier.trace.Trace` objects travel pickled.

>>> with IsolatedSystem("fmus/build/FaultySegfault.fmu", timeout=10) as sys_:   # doctest: +SKIP
...     problem = Problem(sys_, requirement, inputs)
...     result = falsify(problem, search=make_strategy("ur"), budget=Budget(20))

With the "spawn" context the worker imports the main module of the program like every
``multiprocessing`` child does: a script that builds an ``IsolatedSystem`` at import time must
guard its top level with ``if __name__ == "__main__":``. Calls are serialized (one at a time).
"""

from __future__ import annotations

import importlib
import importlib.machinery
import multiprocessing
import multiprocessing.connection
import os
import pickle
import shutil
import tempfile
import threading
import time
import traceback
import warnings
import weakref
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from ...errors import FmuError
from ...supervisor import ExitStatus, ProcessLost, Supervised, prepare_child
from ..protocol import VariableNames

#: Default time budget of one call (simulate, linearize, ...), in seconds.
DEFAULT_TIMEOUT = 60.0
#: Default time budget for a worker to start and open the FMU, in seconds.
DEFAULT_START_TIMEOUT = 120.0
#: The ``FmuSystem`` methods a worker serves (``simulate_sampled``: :mod:`fmu_falsifier.fmu.loops.sampled`).
METHODS = ("simulate", "linearize", "input_matrix", "simulate_sampled")
_STOP_GRACE = 5.0        # seconds a worker gets to close its FMU before it is killed


class WorkerLost(FmuError):
    """The worker process died or overran its time budget during a call (it has been replaced).

    ``reason`` is ``"signal"``, ``"exit"`` or ``"timeout"``; ``signal`` the signal name
    (``"SIGSEGV"``) when one killed it; ``budget`` the time budget of the call in seconds.
    """

    def __init__(self, message: str, *, fmu: str, reason: str, signal: str | None = None,
                 exitcode: int | None = None, budget: float | None = None) -> None:
        super().__init__(message, fmu=fmu)
        self.reason, self.signal, self.exitcode, self.budget = reason, signal, exitcode, budget

    def __reduce__(self):  # picklable (e.g. into a campaign's result rows)
        return (_rebuild, (type(self), self.args, self.__dict__))


def _rebuild(cls: type[BaseException], args: tuple, state: dict) -> BaseException:
    """An exception of class ``cls`` with ``args`` and attributes ``state``, without calling __init__."""
    exc = cls.__new__(cls, *args)
    exc.args = tuple(args)
    exc.__dict__.update(state)
    return exc


# -------------------------------------------------------------------------------------------------
# The worker process
# -------------------------------------------------------------------------------------------------

def _pack_exception(exc: BaseException) -> tuple:
    """What the parent needs to raise ``exc`` again: class path, args, attributes, traceback text."""
    cls = type(exc)
    state: dict[str, Any] = {}
    for k, v in vars(exc).items():
        try:
            pickle.dumps(v)
        except Exception:  # noqa: BLE001 - an attribute that does not pickle is dropped, not fatal
            continue
        state[k] = v
    try:
        pickle.dumps(exc.args)
        args = exc.args
    except Exception:  # noqa: BLE001
        args = (str(exc),)
    tb = "".join(traceback.format_exception(cls, exc, exc.__traceback__))
    return (cls.__module__, cls.__qualname__, args, state, str(exc), tb)


def _unpack_exception(packed: tuple, fmu: str) -> BaseException:
    module, qualname, args, state, text, tb = packed
    try:
        cls: Any = importlib.import_module(module)
        for part in qualname.split("."):
            cls = getattr(cls, part)
        if not (isinstance(cls, type) and issubclass(cls, BaseException)):
            raise TypeError(qualname)
        exc = _rebuild(cls, args, state)
    except Exception:  # noqa: BLE001 - a class the parent cannot import: keep the message
        exc = FmuError(f"{qualname}: {text}", fmu=fmu)
    exc.remote_traceback = tb  # type: ignore[attr-defined]
    return exc


def _snapshot(system: Any) -> dict[str, Any]:
    """What the parent serves locally: names, variables, structure, capabilities, ..."""
    info = {k: getattr(system, k) for k in ("name", "sha256", "interface", "variables", "structure",
                                            "capabilities", "state_scale", "input_scale", "fmi_version")}
    try:
        pickle.dumps(system.description)
        info["description"] = system.description
    except Exception:  # noqa: BLE001 - the model description is a convenience, not needed
        info["description"] = None
    info["pid"] = os.getpid()
    return info


def _serve(conn: multiprocessing.connection.Connection, path: str, options: dict[str, Any],
           tmpdir: str) -> None:
    """The worker's main loop: open the FMU, then answer ``(id, method, args, kwargs)`` messages."""
    prepare_child()                                # SIGINT is the parent's; exit when orphaned
    tempfile.tempdir = tmpdir                      # the FMU is extracted here; the parent removes it
    try:
        from ..system import FmuSystem
        system = FmuSystem(path, **options)
        system.traces_stay = False
        system.adjoint_failure = ("the run is isolated in a worker process, and its trace's stage points "
                                  "would need the worker's live instance")
    except BaseException as exc:  # noqa: BLE001 - reported to the parent, which raises it
        conn.send(("error", 0, _pack_exception(exc), []))
        return
    conn.send(("ready", 0, _snapshot(system), []))
    try:
        while True:
            try:
                msg = conn.recv()
            except (EOFError, OSError):
                return
            if msg is None:
                return
            call_id, method, args, kwargs = msg
            with warnings.catch_warnings(record=True) as caught:
                warnings.simplefilter("always")
                try:
                    if method not in METHODS:
                        raise AttributeError(f"IsolatedSystem workers do not serve {method!r}")
                    if method == "simulate_sampled":
                        from ..loops.sampled import simulate_sampled

                        result = simulate_sampled(system, *args, **kwargs)
                    else:
                        result = getattr(system, method)(*args, **kwargs)
                    reply: tuple = ("ok", call_id, (result, {"cross_check": system.cross_check}))
                except Exception as exc:  # noqa: BLE001 - every error goes back to the caller
                    reply = ("error", call_id, _pack_exception(exc))
            notes = [(w.category.__module__, w.category.__qualname__, str(w.message)) for w in caught]
            try:
                conn.send((*reply, notes))
            except (pickle.PicklingError, TypeError, AttributeError) as exc:
                conn.send(("error", call_id, _pack_exception(exc), notes))
    finally:
        system.close()


# -------------------------------------------------------------------------------------------------
# The parent's handle on one worker
# -------------------------------------------------------------------------------------------------

def _stop_worker(child: Supervised, tmpdir: str, graceful: bool) -> None:
    """End a worker (politely first when ``graceful``) and remove its temporary folder."""
    child.stop(graceful, grace=_STOP_GRACE)
    shutil.rmtree(tmpdir, ignore_errors=True)


class _Worker:
    """One supervised worker process (:class:`~fmu_falsifier.supervisor.Supervised`) and its temporary folder."""

    def __init__(self, ctx: Any, path: Path, options: dict[str, Any]) -> None:
        self.tmpdir = tempfile.mkdtemp(prefix="fmu-falsifier-worker-")
        try:
            # the worker's target and messages never refer to the parent's __main__: a user's
            # unguarded script is not re-run in it
            self.child = Supervised(_serve, (str(path), options, self.tmpdir), context=ctx,
                                    name="fmu-falsifier-isolated", rerun_main=False)
        except BaseException:
            shutil.rmtree(self.tmpdir, ignore_errors=True)
            raise
        self.info: dict[str, Any] | None = None
        self.calls = 0
        self._finalizer = weakref.finalize(self, _stop_worker, self.child, self.tmpdir, False)

    @property
    def pid(self) -> int | None:
        return self.child.pid

    def receive(self, call_id: int, timeout: float | None) -> tuple:
        """The reply to call ``call_id``; raises :class:`ProcessLost` when the worker dies or times out."""
        deadline = None if timeout is None else time.monotonic() + timeout
        while True:
            remaining = None if deadline is None else max(0.0, deadline - time.monotonic())
            msg = self.child.receive(remaining)
            if msg[1] == call_id:
                return msg
            # else: a stale reply of an abandoned call, not ours

    def request(self, call_id: int, method: str, args: tuple, kwargs: dict[str, Any],
                timeout: float | None) -> tuple:
        self.child.send((call_id, method, args, kwargs))
        self.calls += 1
        return self.receive(call_id, timeout)

    def stop(self, graceful: bool = True) -> None:
        self._finalizer.detach()
        _stop_worker(self.child, self.tmpdir, graceful)


def _exit_status(lost: ProcessLost) -> ExitStatus:
    return lost.status if lost.status is not None else ExitStatus(None)


# -------------------------------------------------------------------------------------------------
# The public class
# -------------------------------------------------------------------------------------------------

class IsolatedSystem(VariableNames):
    """An :class:`~fmu_falsifier.fmu.FmuSystem` in a worker process, with a per-call time budget.

    ``IsolatedSystem(path, timeout=60.0, start_timeout=120.0, context="spawn", **options)``:
    ``options`` go to ``FmuSystem`` (``interface``, ``instance_name``, ``sparse_jacobians``);
    ``timeout`` is the budget of each call in seconds (``None``: unlimited, crashes are still
    survived); ``start_timeout`` the budget for a worker to open the FMU; ``context`` the
    ``multiprocessing`` start method ("spawn" or "forkserver"; "fork" is refused: a forked copy of
    a process with threads or a loaded FMU is not safe).

    Opening errors are those of ``FmuSystem`` (:class:`~fmu_falsifier.errors.FmuFileError`, ...).
    A call whose worker dies or overruns raises :class:`WorkerLost` and the worker is replaced
    (the replacement starts at once, in the background). ``restarts``, ``crashes`` and
    ``timeouts`` count what happened; ``pid`` is the current worker's process id.

    Satisfies :class:`~fmu_falsifier.fmu.protocol.System` (``in_process`` is false: the
    instance lives in the worker; names are served here).
    """

    in_process = False

    def __init__(self, path: str | Path, *, timeout: float | None = DEFAULT_TIMEOUT,
                 start_timeout: float | None = DEFAULT_START_TIMEOUT, context: str = "spawn",
                 **options: Any) -> None:
        for label, v in (("timeout", timeout), ("start_timeout", start_timeout)):
            if v is not None and not (isinstance(v, (int, float)) and np.isfinite(v) and v > 0):
                raise ValueError(f"IsolatedSystem {label}={v!r}: expected a positive number of seconds "
                                 f"or None")
        if context not in ("spawn", "forkserver"):
            raise ValueError(f"IsolatedSystem context={context!r}: expected 'spawn' or 'forkserver'")
        self.path = Path(path)
        self.timeout = None if timeout is None else float(timeout)
        self.start_timeout = None if start_timeout is None else float(start_timeout)
        self.context = context
        self.options = dict(options)
        self.name = self.path.stem
        self.restarts = self.crashes = self.timeouts = 0
        self.cross_check: dict | None = None
        self._ctx = multiprocessing.get_context(context)
        self._lock = threading.RLock()
        self._ids = 0
        self._closed = False
        self._worker: _Worker | None = _Worker(self._ctx, self.path, self.options)
        info = self._wait_ready(self._worker)
        self._info = info
        self.name = info["name"]
        self.sha256: str = info["sha256"]
        self.interface: str = info["interface"]
        self.variables = info["variables"]
        self.structure = info["structure"]
        self.capabilities = info["capabilities"]
        self.fmi_version: str = info["fmi_version"]
        self.description = info["description"]
        self.state_scale = info["state_scale"]
        self.input_scale = info["input_scale"]

    # names: VariableNames (served locally from the worker's snapshot: structure, variables)
    @property
    def pid(self) -> int | None:
        """The current worker's process id (``None`` after :meth:`close`)."""
        return None if self._worker is None else self._worker.pid

    # -- calls (served by the worker) ---------------------------------------------------------------
    def simulate(self, inputs: Mapping[str, object] | None, times: Sequence[float] | np.ndarray,
                 start: Mapping[str, float] | None = None, **kwargs: Any) -> Any:
        """:meth:`FmuSystem.simulate <fmu_falsifier.fmu.FmuSystem.simulate>` in the worker.

        Callable inputs are sampled on ``times`` here (functions do not travel to the worker).
        """
        times = np.asarray(times, dtype=float)
        kwargs["start"] = None if start is None else dict(start)
        return self._call("simulate", (_sampled(inputs, times), times), kwargs)

    def linearize(self, trace: Any, times: Sequence[float] | None = None, method: str = "auto") -> Any:
        """:meth:`FmuSystem.linearize <fmu_falsifier.fmu.FmuSystem.linearize>` in the worker."""
        return self._call("linearize", (trace,), {"times": None if times is None else list(times),
                                                  "method": method})

    def simulate_sampled(self, inputs: Mapping[str, object] | None, times: Sequence[float] | np.ndarray,
                         start: Mapping[str, float] | None = None, **kwargs: Any) -> Any:
        """:func:`fmu_falsifier.fmu.loops.sampled.simulate_sampled` on the worker's FmuSystem."""
        times = np.asarray(times, dtype=float)
        kwargs["start"] = None if start is None else dict(start)
        return self._call("simulate_sampled", (_sampled(inputs, times), times), kwargs)

    def input_matrix(self, inputs: Mapping[str, object] | None, times: np.ndarray) -> np.ndarray:
        times = np.asarray(times, dtype=float)
        return self._call("input_matrix", (_sampled(inputs, times), times), {})

    def _call(self, method: str, args: tuple, kwargs: dict[str, Any]) -> Any:
        with self._lock:
            if self._closed:
                raise FmuError(f"{method}() after close(): the isolated FMU is closed", fmu=self.name)
            worker = self._ready_worker()
            self._ids += 1
            try:
                kind, _, payload, notes = worker.request(self._ids, method, args, kwargs, self.timeout)
            except ProcessLost as lost:
                raise self._lost(worker, lost, f"{method}()") from None
            except BaseException:
                # interrupted while the worker is busy (Ctrl-C, ...): its state is unknown, replace it
                self._replace(worker)
                raise
            self._rewarn(notes)
            if kind == "ok":
                result, state = payload
                if state.get("cross_check") is not None:
                    self.cross_check = state["cross_check"]
                return result
            raise _unpack_exception(payload, self.name)

    # -- worker management ---------------------------------------------------------------------------
    def _wait_ready(self, worker: _Worker) -> dict[str, Any]:
        """Wait for a worker to open the FMU; its opening error is raised here."""
        try:
            kind, _, payload, _ = worker.receive(0, self.start_timeout)
        except ProcessLost as lost:
            worker.stop(graceful=False)
            if lost.reason == "timeout":
                self.timeouts += 1
                what = f"did not open the FMU within the start-up budget of {self.start_timeout:g} s"
            else:
                self.crashes += 1
                what = f"died with {_exit_status(lost).long()} while opening the FMU"
            raise WorkerLost(f"{self.path}: the isolated worker process {what}", fmu=self.name,
                             reason=lost.reason, signal=_exit_status(lost).signal,
                             exitcode=_exit_status(lost).code, budget=self.start_timeout) from None
        except BaseException:
            worker.stop(graceful=False)
            raise
        if kind != "ready":
            worker.stop(graceful=False)
            raise _unpack_exception(payload, self.name)
        worker.info = payload
        return payload

    def _ready_worker(self) -> _Worker:
        if self._worker is None:
            self._worker = _Worker(self._ctx, self.path, self.options)
        if self._worker.info is None:
            worker = self._worker
            try:
                self._wait_ready(worker)
            except BaseException:
                self._worker = None   # stopped by _wait_ready; the next call tries a fresh one
                raise
        return self._worker

    def _replace(self, worker: _Worker) -> None:
        """Kill ``worker``, clean up after it and start its replacement (without waiting for it)."""
        worker.stop(graceful=False)
        self.restarts += 1
        self._worker = None if self._closed else _Worker(self._ctx, self.path, self.options)

    def _lost(self, worker: _Worker, lost: ProcessLost, call: str) -> WorkerLost:
        budget = "no time budget" if self.timeout is None else f"time budget {self.timeout:g} s per call"
        if lost.reason == "timeout":
            self.timeouts += 1
            sig = None
            message = (f"{call} did not return within the time budget of {self.timeout:g} s "
                       f"(timeout: the FMU hangs or is too slow); the isolated worker process was killed "
                       f"and restarted")
        else:
            self.crashes += 1
            sig, text = _exit_status(lost).signal, _exit_status(lost).long()
            message = (f"the FMU crashed the isolated worker process with {text} during {call}; "
                       f"the worker was restarted ({budget})")
        self._replace(worker)
        return WorkerLost(message, fmu=self.name, reason=lost.reason, signal=sig, exitcode=_exit_status(lost).code,
                          budget=self.timeout)

    @staticmethod
    def _rewarn(notes: list[tuple[str, str, str]]) -> None:
        for module, qualname, text in notes:
            try:
                category: Any = getattr(importlib.import_module(module), qualname)
                if not (isinstance(category, type) and issubclass(category, Warning)):
                    category = RuntimeWarning
            except Exception:  # noqa: BLE001
                category = RuntimeWarning
            warnings.warn(text, category, stacklevel=4)

    # -- lifecycle -----------------------------------------------------------------------------------
    def with_interface(self, interface: str) -> IsolatedSystem:
        """The same FMU through ``interface`` in a worker of its own, with this one's limits and options."""
        return IsolatedSystem(self.path, timeout=self.timeout, start_timeout=self.start_timeout,
                              context=self.context, **{**self.options, "interface": interface})

    def close(self) -> None:
        """Stop the worker (it frees the instance and removes its extracted FMU); idempotent."""
        with self._lock:
            self._closed = True
            worker, self._worker = self._worker, None
            if worker is not None:
                worker.stop(graceful=worker.info is not None)

    def __enter__(self) -> IsolatedSystem:
        return self

    def __exit__(self, *exc: Any) -> None:
        self.close()

    def __reduce__(self):
        # a copy in another process opens its own worker
        return (_reopen, (str(self.path), self.timeout, self.start_timeout, self.context, self.options))

    def __repr__(self) -> str:
        state = "closed" if self._closed else f"pid {self.pid}"
        return (f"IsolatedSystem({str(self.path)!r}, timeout={self.timeout!r}, {state}, "
                f"restarts={self.restarts}, inputs={list(self.input_names)}, "
                f"outputs={list(self.output_names)})")


def _sampled(inputs: Mapping[str, object] | None, times: np.ndarray) -> dict[str, object] | None:
    """``inputs`` with every callable replaced by its samples on ``times`` (as FmuSystem samples it)."""
    if inputs is None:
        return None
    return {k: (np.array([v(t) for t in times], dtype=float) if callable(v) else v)
            for k, v in dict(inputs).items()}


def _reopen(path: str, timeout: float | None, start_timeout: float | None, context: str,
            options: dict[str, Any]) -> IsolatedSystem:
    return IsolatedSystem(path, timeout=timeout, start_timeout=start_timeout, context=context, **options)


__all__ = ["IsolatedSystem", "WorkerLost", "DEFAULT_TIMEOUT", "DEFAULT_START_TIMEOUT"]
