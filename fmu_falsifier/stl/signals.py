"""Signal-name checks and the conversion of a trace (or a name -> array mapping) for the monitor."""

from __future__ import annotations

from collections.abc import Iterable, Mapping

import numpy as np

from ..errors import SignalError
from ..names import closest
from .ast import Formula, signal_names

__all__ = ["check_signals", "prepare"]


def check_signals(formula: Formula | str, available_names: Iterable[str]) -> None:
    """Raise :class:`SignalError` if ``formula`` uses a signal not in ``available_names``.

    The message names every unknown signal, with a "did you mean" suggestion where one is close.
    """
    if isinstance(formula, str):
        from .parser import parse

        formula = parse(formula)
    avail = list(available_names)
    have = set(avail)
    missing = [n for n in signal_names(formula) if n not in have]
    if not missing:
        return
    parts = []
    for n in missing:
        s = closest(n, avail)
        parts.append(f"{n!r}" + (f" (did you mean {s!r}?)" if s else ""))
    listing = ", ".join(avail[:20]) + (f", ... ({len(avail)} in all)" if len(avail) > 20 else "")
    word = "signal" if len(missing) == 1 else "signals"
    raise SignalError(f"unknown {word} {', '.join(parts)} in the formula {str(formula)!r}; "
                      f"available: {listing or 'none'}")


def prepare(formula: Formula, trace_or_mapping: object, times: object | None
            ) -> tuple[np.ndarray, dict[str, np.ndarray]]:
    """Times and the formula's signals as float arrays of equal length, checked finite."""
    names = signal_names(formula)
    if hasattr(trace_or_mapping, "times") and hasattr(trace_or_mapping, "names"):
        tr = trace_or_mapping
        if times is not None:
            raise TypeError("robustness(): times= is only for a mapping; a Trace has its own times")
        check_signals(formula, tr.names)  # type: ignore[attr-defined]
        t = tr.times  # type: ignore[attr-defined]
        raw = {n: tr[n] for n in names}  # type: ignore[index]
    elif isinstance(trace_or_mapping, Mapping):
        m = trace_or_mapping
        if times is None:
            if "time" not in m:
                raise SignalError("robustness(): a mapping of signals needs times= (or a 'time' entry)")
            times = m["time"]
        check_signals(formula, [k for k in m if k != "time" or "time" in names])
        t = times
        raw = {n: m[n] for n in names}
    else:
        raise TypeError(f"robustness() takes a Trace or a mapping name -> array, "
                        f"got {type(trace_or_mapping).__name__}")
    t = np.asarray(t, dtype=float)
    if t.ndim != 1 or len(t) == 0:
        raise SignalError(f"the times must be a non-empty 1-D array, got shape {t.shape}")
    if not np.all(np.isfinite(t)):
        raise SignalError(f"the times contain a non-finite value at index {int(np.argmin(np.isfinite(t)))}")
    if len(t) > 1:
        d = np.diff(t)
        if not np.all(d > 0):
            k = int(np.argmin(d > 0))
            raise SignalError(f"the times must be strictly increasing: t[{k}] = {t[k]:g} s, "
                              f"t[{k + 1}] = {t[k + 1]:g} s")
    sig: dict[str, np.ndarray] = {}
    for n, v in raw.items():
        a = np.asarray(v, dtype=float)
        if a.shape != t.shape:
            raise SignalError(f"signal {n!r} has shape {a.shape}, the times have {t.shape}")
        if not np.all(np.isfinite(a)):
            k = int(np.argmin(np.isfinite(a)))
            raise SignalError(f"signal {n!r} is {a[k]} at sample {k} (t = {t[k]:g} s); "
                              "the monitor needs finite values")
        sig[n] = a
    return t, sig
