"""What the commands print: the real standard output, JSON, progress bars, notes and error lines.

While a command runs, file descriptor 1 points at standard error (:class:`GuardStdout`), so
whatever an FMU or a library prints (C ``printf``, FMI log messages, Python ``print``) cannot
corrupt the JSON or the tab-separated lines the command writes with :func:`stdout`.
"""

from __future__ import annotations

import argparse
import math
import os
import sys
from collections.abc import Callable
from contextlib import AbstractContextManager, nullcontext
from typing import TYPE_CHECKING, Any

from ..errors import FalsifierError, SpecError
from ..jsonio import dumps

if TYPE_CHECKING:
    from ..problem import Evaluation

PROG = "fmu-falsify"
EXIT_OK, EXIT_FALSIFIED, EXIT_ERROR = 0, 1, 2


class UsageError(FalsifierError, ValueError):
    """A bad command line (the CLI prints it as one line, exit 2)."""


class _Out:
    """Where the command's own output goes: the real standard output (see :class:`GuardStdout`)."""

    stream: Any = None

    @classmethod
    def get(cls) -> Any:
        return cls.stream if cls.stream is not None else sys.stdout

    @classmethod
    def set(cls, stream: Any) -> None:
        cls.stream = stream


def stdout() -> Any:
    """The stream of the command's own output (the real standard output)."""
    return _Out.get()


class GuardStdout:
    """Point fd 1 at stderr for the duration of a command; our output keeps the real stdout."""

    def __enter__(self) -> GuardStdout:
        self.saved: int | None = None
        try:
            stdout().flush()
            self.saved = os.dup(1)
            os.dup2(2, 1)
            _Out.set(os.fdopen(os.dup(self.saved), "w", encoding="utf-8", buffering=1))
        except (OSError, ValueError, AttributeError):
            self.saved = None
            _Out.set(None)
        return self

    def __exit__(self, *exc: Any) -> None:
        if self.saved is None:
            return
        try:
            stream = stdout()
            stream.flush()
            if stream is not sys.stdout:
                stream.close()
        finally:
            _Out.set(None)
            os.dup2(self.saved, 1)
            os.close(self.saved)


def interactive() -> bool:
    """Standard output and standard error are terminals (progress bars, colours)."""
    return stdout().isatty() and sys.stderr.isatty()


def print_json(data: Any) -> None:
    """A JSON document on standard output (non-finite numbers as ``"inf"``, ``"-inf"``, ``null``)."""
    stdout().write(dumps(data, indent=2) + "\n")


ProgressCallback = Callable[["Evaluation"], None]


def progress_bar(total: int | None, label: str) -> tuple[AbstractContextManager[Any], ProgressCallback | None]:
    """A rich progress bar on a terminal (and its callback); nothing otherwise."""
    if not interactive():
        return nullcontext(), None
    from rich.console import Console
    from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn

    progress = Progress(TextColumn("[bold]{task.description}"), BarColumn(), MofNCompleteColumn(),
                        TextColumn("best robustness {task.fields[best]}"), TimeElapsedColumn(),
                        console=Console(stderr=True), transient=True)
    task = progress.add_task(label, total=total, best="-")
    best = [math.inf]

    def callback(ev: Evaluation) -> None:
        if not ev.failed and ev.value < best[0]:
            best[0] = ev.value
        progress.update(task, advance=1, best=f"{best[0]:.4g}" if math.isfinite(best[0]) else "-")

    return progress, callback


def show_warning(message, category, filename, lineno, file=None, line=None) -> None:  # noqa: ANN001
    """``warnings.showwarning`` as one line on standard error."""
    sys.stderr.write(f"{PROG}: warning: {message}\n")


def note(text: str) -> None:
    sys.stderr.write(f"{PROG}: note: {text}\n")


def report_error(exc: BaseException, args: argparse.Namespace | None) -> None:
    """An error as ``fmu-falsify: error: ...`` on standard error (the traceback with ``--debug``)."""
    if args is not None and getattr(args, "debug", False):
        import traceback
        traceback.print_exception(exc)
        return
    if isinstance(exc, SpecError):
        sys.stderr.write(f"{PROG}: error: {exc}\n")
        return
    text = str(exc).strip() or type(exc).__name__
    lines = text.splitlines()
    rest = "".join(f"\n{ln}" for ln in lines[1:] if ln.strip())
    sys.stderr.write(f"{PROG}: error: {lines[0]}{rest}\n")
