"""Supervised child processes: start one, talk to it over a pipe, notice when it dies or hangs, end it.

Native code (an FMU) can kill or hang the process it runs in. The tool therefore runs it in
child processes that a supervisor watches: a campaign's local workers (one job at a time) and the
isolated FMU worker (one FMI call at a time). Both need the same mechanics, kept here:

* :class:`Supervised` starts ``target(conn, *args)`` in a daemonic child (``multiprocessing``,
  "spawn" by default: a forked copy of a process with threads or a loaded FMU is not safe) with
  one duplex pipe, also from a daemonic parent (a campaign worker that isolates its FMU);
* :meth:`Supervised.receive` waits for the next message with a time budget and raises
  :class:`ProcessLost` (``reason`` ``"timeout"``, ``"signal"`` or ``"exit"``) instead of blocking
  forever on a child that hangs or died;
* :meth:`Supervised.stop` ends the child politely (``None`` down the pipe, a grace period), then
  kills it, and closes the pipe;
* :class:`ExitStatus` says how a child ended (``signal SIGSEGV (Segmentation fault)``);
* :func:`prepare_child`, called first in the child, leaves SIGINT to the supervisor and makes the
  child exit when its parent is gone (even while native code hangs: ctypes releases the GIL).

>>> def echo(conn):                                                     # doctest: +SKIP
...     prepare_child()
...     while (msg := conn.recv()) is not None:
...         conn.send(msg)
>>> child = Supervised(echo)                                            # doctest: +SKIP
>>> child.send("hi"); child.receive(timeout=10)                         # doctest: +SKIP
'hi'
>>> child.stop()                                                        # doctest: +SKIP
"""

from __future__ import annotations

import contextlib
import importlib.machinery
import multiprocessing
import multiprocessing.connection
import os
import signal
import sys
import threading
import time
from collections.abc import Callable, Iterable, Iterator
from dataclasses import dataclass
from typing import Any

__all__ = ["Supervised", "ProcessLost", "ExitStatus", "prepare_child", "wait_any", "DEFAULT_GRACE"]

#: Seconds a child gets to end by itself (after ``None`` is sent, or after a kill) before we go on.
DEFAULT_GRACE = 5.0
#: How often a child checks that its parent is still alive (seconds).
WATCH_INTERVAL = 1.0


@dataclass(frozen=True)
class ExitStatus:
    """How a child process ended: its exit code (negative: the signal that killed it; None: running)."""

    code: int | None

    @property
    def signal(self) -> str | None:
        """The name of the signal that killed the child (``"SIGSEGV"``), or ``None``."""
        if self.code is None or self.code >= 0:
            return None
        try:
            return signal.Signals(-self.code).name
        except ValueError:
            return f"signal {-self.code}"

    @property
    def reason(self) -> str:
        """``"signal"`` when a signal killed the child, else ``"exit"``."""
        return "signal" if self.code is not None and self.code < 0 else "exit"

    def short(self) -> str:
        """``signal SIGSEGV``, ``exit status 3`` or ``no exit status``."""
        if self.code is None:
            return "no exit status"
        if self.code >= 0:
            return f"exit status {self.code}"
        name = self.signal
        return name if name and name.startswith("signal ") else f"signal {name}"

    def long(self) -> str:
        """:meth:`short` with the system's description of the signal (``signal SIGSEGV (Segmentation fault)``)."""
        text = self.short()
        if self.code is not None and self.code < 0 and hasattr(signal, "strsignal"):
            try:
                desc = signal.strsignal(-self.code)
            except ValueError:
                desc = None
            if desc:
                text += f" ({desc})"
        return text


class ProcessLost(Exception):
    """The child did not answer in time (``reason`` ``"timeout"``) or is gone (``"signal"``, ``"exit"``)."""

    def __init__(self, reason: str, status: ExitStatus | None = None) -> None:
        super().__init__(reason if status is None else f"{reason}: {status.short()}")
        self.reason, self.status = reason, status


# -- in the child -------------------------------------------------------------------------------

def prepare_child(*, watch_parent: bool = True) -> None:
    """First thing in a supervised child: SIGINT is the supervisor's to handle; exit when orphaned."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    if not watch_parent:
        return
    parent = os.getppid()

    def watch() -> None:
        while True:
            time.sleep(WATCH_INTERVAL)
            if os.getppid() != parent:
                os._exit(3)

    threading.Thread(target=watch, name="fmu-falsifier-parent-watch", daemon=True).start()


# -- starting ------------------------------------------------------------------------------------

_START_LOCK = threading.Lock()


@contextlib.contextmanager
def _main_not_rerun() -> Iterator[None]:
    """Keep a "spawn"/"forkserver" child from re-running the parent's main module.

    ``multiprocessing`` re-imports the parent's ``__main__`` in every child so that functions
    defined there unpickle; a child told that the main module is named ``"__main__"`` leaves it
    alone (``multiprocessing.spawn._fixup_main_from_name``).
    """
    main = sys.modules.get("__main__")
    if main is None:
        yield
        return
    missing = object()
    saved = main.__dict__.get("__spec__", missing)
    main.__spec__ = importlib.machinery.ModuleSpec("__main__", None)
    try:
        yield
    finally:
        if saved is missing:
            del main.__spec__
        else:
            main.__spec__ = saved


def _start(ctx: Any, target: Callable[..., Any], args: tuple, name: str, rerun_main: bool) -> Any:
    """Start a daemonic child, also from a daemonic process.

    ``multiprocessing`` refuses children of daemonic processes so that they cannot outlive them;
    supervised children cannot: they exit when their pipe closes or their parent changes
    (:func:`prepare_child`).
    """
    process = ctx.Process(target=target, args=args, daemon=True, name=name)
    # where multiprocessing keeps a process's daemon flag (no public setter for a running process)
    config = getattr(multiprocessing.current_process(), "_config", {})
    with _START_LOCK, (contextlib.nullcontext() if rerun_main else _main_not_rerun()):
        daemonic = config.get("daemon", False)
        if daemonic:
            config["daemon"] = False
        try:
            process.start()
        finally:
            if daemonic:
                config["daemon"] = True
    return process


# -- the supervisor's handle ------------------------------------------------------------------------

class Supervised:
    """One supervised child process and the supervisor's end of its pipe.

    ``target(conn, *args)`` runs in the child with the child's end of a duplex pipe. ``context``
    is a start method (``"spawn"``, ``"forkserver"``) or a ``multiprocessing`` context.
    ``rerun_main=False`` keeps the child from importing the parent's main module (safe when
    neither ``target`` nor any message refers to it; a script need not guard its top level then).
    """

    def __init__(self, target: Callable[..., Any], args: tuple = (), *, context: Any = "spawn",
                 name: str = "fmu-falsifier-worker", rerun_main: bool = True) -> None:
        ctx = multiprocessing.get_context(context) if isinstance(context, str) else context
        self.conn, child = ctx.Pipe(duplex=True)
        try:
            self.process = _start(ctx, target, (child, *args), name, rerun_main)
        except BaseException:
            self.conn.close()
            raise
        finally:
            child.close()
        self.closed = False

    @property
    def pid(self) -> int | None:
        return self.process.pid

    @property
    def sentinel(self) -> int:
        return self.process.sentinel

    @property
    def alive(self) -> bool:
        return self.process.is_alive()

    def exit_status(self, wait: float | None = 0.0) -> ExitStatus:
        """How the child ended (``code`` None while it runs), after waiting up to ``wait`` seconds."""
        if wait is None or wait > 0:
            self.process.join(wait)
        return ExitStatus(self.process.exitcode)

    def lost(self, grace: float = DEFAULT_GRACE) -> ProcessLost:
        """The :class:`ProcessLost` of a child that is gone (waits up to ``grace`` for its exit code)."""
        status = self.exit_status(grace)
        return ProcessLost(status.reason, status)

    def send(self, message: Any) -> None:
        """Send ``message``; :class:`ProcessLost` when the child is gone (or was stopped)."""
        if self.closed:
            raise self.lost(0.0)
        try:
            self.conn.send(message)
        except (BrokenPipeError, ConnectionResetError, EOFError):
            raise self.lost() from None

    def poll(self) -> bool:
        """A message is waiting (``False`` also when the pipe is broken)."""
        try:
            return self.conn.poll()
        except (EOFError, OSError):
            return False

    def receive(self, timeout: float | None = None) -> Any:
        """The next message, within ``timeout`` seconds (``None``: no limit).

        Raises :class:`ProcessLost` with reason ``"timeout"`` when none came in time (the child
        still runs: stop it or wait again), or ``"signal"``/``"exit"`` when the child is gone.
        """
        ready = multiprocessing.connection.wait([self.conn, self.process.sentinel], timeout)
        if not ready:
            raise ProcessLost("timeout")
        if self.conn in ready or self.poll():
            try:
                return self.conn.recv()
            except (EOFError, OSError):
                raise self.lost() from None
        raise self.lost()

    def stop(self, graceful: bool = True, grace: float = DEFAULT_GRACE) -> None:
        """End the child: ``None`` down the pipe and ``grace`` seconds when ``graceful``, else (or then)
        a kill; the pipe is closed. Idempotent."""
        if self.closed:
            return
        self.closed = True
        try:
            if self.process.is_alive() and graceful:
                try:
                    self.conn.send(None)
                except (OSError, ValueError):
                    pass
                self.process.join(grace)
            if self.process.is_alive():
                self.process.kill()
            self.process.join(grace)
        except (OSError, ValueError, AssertionError):
            pass
        try:
            self.conn.close()
        except OSError:
            pass


def wait_any(children: Iterable[Supervised], timeout: float | None) -> None:
    """Wait until one of ``children`` has a message or ends, or ``timeout`` seconds pass."""
    objs: list[Any] = []
    for c in children:
        objs += [c.conn, c.sentinel]
    if objs:
        multiprocessing.connection.wait(objs, timeout)
    elif timeout:
        time.sleep(timeout)
