"""Checking TOML data, collecting every problem: each names the table, the key, the value and the line.

A :class:`Checker` reads values with the expected type and range (``number``, ``string``,
``interval``, ``table``, ``keys``) and records a problem instead of raising, so a spec's loader
can report every problem of a file at once::

    [inputs.Fs] range = [4.01, 3.99]: lower bound must be below upper (line 9)
"""

from __future__ import annotations

import math
import re
from collections.abc import Iterable, Mapping
from typing import Any

from ..names import did_you_mean


def toml_text(value: Any) -> str:
    """A value as it would be written in TOML (for messages)."""
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, str):
        return '"' + value.replace('"', '\\"') + '"'
    if isinstance(value, float):
        if math.isnan(value):
            return "nan"
        if math.isinf(value):
            return "inf" if value > 0 else "-inf"
        return repr(value)
    if isinstance(value, list):
        return "[" + ", ".join(toml_text(v) for v in value) + "]"
    if isinstance(value, dict):
        return "{" + ", ".join(f"{k} = {toml_text(v)}" for k, v in value.items()) + "}"
    return str(value)


def type_name(value: Any) -> str:
    """What a TOML value is, for messages (``an integer``, ``a table``...)."""
    return {bool: "a boolean", int: "an integer", float: "a number", str: "a string", list: "an array",
            dict: "a table"}.get(type(value), type(value).__name__)


def is_number(v: Any) -> bool:
    """An int or a float, not a bool."""
    return isinstance(v, (int, float)) and not isinstance(v, bool)


class Locator:
    """Best-effort line numbers of tables and keys in the TOML text (for messages)."""

    _header = re.compile(r"^\s*\[\s*([^\]\[]+?)\s*\]\s*(#.*)?$")
    _key = re.compile(r"^\s*([A-Za-z0-9_\-\"'.]+)\s*=")

    def __init__(self, text: str) -> None:
        self.lines = text.splitlines()
        self.index: dict[tuple[str, str | None], int] = {}
        table = ""
        for no, line in enumerate(self.lines, start=1):
            m = self._header.match(line)
            if m:
                table = ".".join(p.strip().strip('"\'') for p in m.group(1).split("."))
                self.index.setdefault((table, None), no)
                continue
            k = self._key.match(line)
            if k:
                parts = [p.strip().strip('"\'') for p in k.group(1).split(".")]
                full = ".".join([table, *parts[:-1]]) if table or len(parts) > 1 else ""
                full = full.strip(".")
                self.index.setdefault((full, parts[-1]), no)
                # a dotted key also defines its sub-table
                if len(parts) > 1:
                    self.index.setdefault((".".join([table, *parts[:-1]]).strip("."), None), no)

    def line(self, table: str, key: str | None = None) -> int | None:
        return self.index.get((table, key)) or (self.index.get((table, None)) if key is not None else None)


class Checker:
    """Collects every problem of one spec file."""

    def __init__(self, text: str) -> None:
        self.problems: list[str] = []
        self.locator = Locator(text)

    def add(self, table: str, key: str | None, message: str, value: Any = ...,
            line: int | None = None) -> None:
        where = f"[{table}]" if table else ""
        if key is not None:
            where = f"{where} {key}".strip()
            if value is not ...:
                where += f" = {toml_text(value)}"
        ln = line if line is not None else self.locator.line(table, key)
        first, nl, rest = message.partition("\n")
        text = f"{first} (line {ln})" if ln else first
        text = f"{where}: {text}" if where else text
        self.problems.append(text + nl + rest)

    def keys(self, table: str, data: Mapping[str, Any], allowed: Iterable[str]) -> None:
        allowed = tuple(allowed)
        for k in data:
            if k not in allowed:
                hint = did_you_mean(k, allowed)
                self.add(table, k, f"unknown key{hint}; expected one of {', '.join(allowed)}")

    def table(self, table: str, data: Mapping[str, Any], key: str) -> dict[str, Any]:
        v = data.get(key, {})
        if not isinstance(v, dict):
            self.add(table, key, f"expected a table, found {type_name(v)}", v)
            return {}
        return v

    def number(self, table: str, data: Mapping[str, Any], key: str, default: float | None = None, *,
               required: bool = False, positive: bool = False, integer: bool = False) -> float | None:
        if key not in data:
            if required:
                self.add(table, key, "missing (required)")
            return default
        v = data[key]
        if integer:
            if not isinstance(v, int) or isinstance(v, bool):
                self.add(table, key, f"expected an integer, found {type_name(v)}", v)
                return default
        elif not is_number(v):
            self.add(table, key, f"expected a number, found {type_name(v)}", v)
            return default
        if not math.isfinite(v):
            self.add(table, key, "expected a finite number", v)
            return default
        if positive and not v > 0:
            self.add(table, key, "expected a positive number", v)
            return default
        return v

    def string(self, table: str, data: Mapping[str, Any], key: str, default: str | None = None, *,
               required: bool = False, choices: Iterable[str] | None = None) -> str | None:
        if key not in data:
            if required:
                self.add(table, key, "missing (required)")
            return default
        v = data[key]
        if not isinstance(v, str):
            self.add(table, key, f"expected a string, found {type_name(v)}", v)
            return default
        if choices is not None and v not in tuple(choices):
            choices = tuple(choices)
            self.add(table, key, f"expected one of {', '.join(choices)}{did_you_mean(v, choices)}", v)
            return default
        return v

    def interval(self, table: str, key: str, v: Any) -> tuple[float, float] | None:
        """``[lower, upper]``: two finite numbers, lower strictly below upper."""
        if not isinstance(v, list) or len(v) != 2:
            self.add(table, key, f"expected [lower, upper], found {type_name(v)}"
                     + (f" of {len(v)} item(s)" if isinstance(v, list) else ""), v)
            return None
        if not all(is_number(x) for x in v):
            self.add(table, key, "expected two numbers [lower, upper]", v)
            return None
        lo, hi = float(v[0]), float(v[1])
        if not (math.isfinite(lo) and math.isfinite(hi)):
            self.add(table, key, "bounds must be finite numbers (no nan or inf)", v)
            return None
        if not lo < hi:
            self.add(table, key, "lower bound must be below upper", v)
            return None
        return lo, hi
