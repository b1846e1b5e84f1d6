"""Every error the tool raises on purpose, in one place.

Bad input raises a subclass of :class:`FalsifierError` (the CLI turns it into a one-line
message and exit status 2); numerical failure during a search is a result, not an exception.
Each class also subclasses the builtin a Python user would expect (``ValueError``, ...).
"""

from __future__ import annotations


class FalsifierError(Exception):
    """Base class of every deliberate error: the CLI prints it without a traceback."""


class FmuError(FalsifierError, RuntimeError):
    """An FMI call failed, or an FMU cannot be used.

    Names the FMU, the FMI function, the status and the simulation time.
    """

    def __init__(self, message: str, *, fmu: str | None = None, function: str | None = None,
                 status: str | None = None, time: float | None = None) -> None:
        self.fmu, self.function, self.status, self.time = fmu, function, status, time
        parts = []
        if fmu is not None:
            parts.append(fmu)
        if function is not None:
            parts.append(f"{function}" + (f" returned {status}" if status else ""))
        if time is not None:
            parts.append(f"at t={time:.6g}")
        prefix = ": ".join([", ".join(parts)]) if parts else ""
        super().__init__(f"{prefix}: {message}" if prefix else message)


class FmuFileError(FalsifierError, ValueError):
    """An FMU file that cannot be opened: not a zip, no model description, wrong FMI version..."""


class SpecError(FalsifierError, ValueError):
    """A spec file with one or more problems; ``problems`` lists every one of them."""

    def __init__(self, path: str, problems: list[str]) -> None:
        self.path, self.problems = path, list(problems)
        lines = [f"{path}: {p}" for p in self.problems]
        head = f"{len(problems)} problem(s) in {path}:" if len(problems) > 1 else ""
        super().__init__("\n".join([head, *lines]) if head else lines[0])

    def __reduce__(self):  # picklable across worker processes
        return (SpecError, (self.path, self.problems))


class StlSyntaxError(FalsifierError, ValueError):
    """An STL formula that does not parse: names line, column and what was expected."""

    def __init__(self, message: str, text: str, line: int, column: int) -> None:
        self.text, self.line, self.column = text, line, column
        lines = text.split("\n")
        src_line = lines[line - 1] if 0 < line <= len(lines) else ""
        caret = " " * (column - 1) + "^"
        self.message = message
        super().__init__(f"line {line}, column {column}: {message}\n  {src_line}\n  {caret}")

    def __reduce__(self):  # picklable across worker processes
        return (StlSyntaxError, (self.message, self.text, self.line, self.column))


class SignalError(FalsifierError, ValueError):
    """A signal name that is not known, a trace too short for a formula, a bad signal file..."""


class BudgetExhausted(Exception):
    """Raised inside a search when the budget is spent (the driver catches it)."""


class Falsified(Exception):
    """Raised inside a search when a confirmed falsification ends it (the driver catches it)."""
