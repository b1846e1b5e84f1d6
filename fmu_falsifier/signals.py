"""Input signals and the boxes the search moves in (the paper's ``U`` and ``X0``).

The local search's variable is the *whole* input signal sampled on the simulation grid,
held constant over each grid interval (zero-order hold: ``w(t) = w[k]`` for
``t_k <= t < t_{k+1}``). Samplers work on a lower-dimensional parameterization
(:mod:`fmu_falsifier.parameterization`) that is lifted onto this grid.

>>> space = InputSpace((InputRange("Fs", 3.99, 4.01, 4.0),), np.linspace(0, 35, 3501))
>>> space.project(np.full((1, 3501), 5.0)).max()
4.01
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Protocol

import numpy as np

from .errors import SignalError


def _check_range(what: str, name: str, lower: float, upper: float, nominal: float | None) -> None:
    for label, v in (("lower bound", lower), ("upper bound", upper), ("nominal", nominal)):
        if v is not None and not math.isfinite(v):
            raise SignalError(f"{what} {name!r}: {label} must be a finite number, got {v!r}")
    if not lower <= upper:
        raise SignalError(f"{what} {name!r}: range [{lower}, {upper}]: lower bound must not exceed upper")
    if nominal is not None and not lower <= nominal <= upper:
        raise SignalError(f"{what} {name!r}: nominal {nominal} lies outside [{lower}, {upper}]")


@dataclass(frozen=True)
class InputRange:
    """One FMU input: its name, its box and the nominal (constant) value a search starts from."""

    name: str
    lower: float
    upper: float
    nominal: float | None = None

    def __post_init__(self) -> None:
        _check_range("input", self.name, self.lower, self.upper, self.nominal)

    @property
    def start(self) -> float:
        return self.nominal if self.nominal is not None else 0.5 * (self.lower + self.upper)


@dataclass(frozen=True, eq=False)
class InputSpace:
    """Box constraints of every searchable input, on the simulation grid ``times``."""

    inputs: tuple[InputRange, ...]
    times: np.ndarray

    @property
    def names(self) -> tuple[str, ...]:
        return tuple(r.name for r in self.inputs)

    @property
    def lower(self) -> np.ndarray:
        return np.array([r.lower for r in self.inputs], dtype=float)

    @property
    def upper(self) -> np.ndarray:
        return np.array([r.upper for r in self.inputs], dtype=float)

    @property
    def shape(self) -> tuple[int, int]:
        return (len(self.inputs), len(self.times))

    def nominal(self) -> np.ndarray:
        """The constant nominal signal of every input, shape ``(nw, n)``."""
        starts = np.array([r.start for r in self.inputs], dtype=float).reshape(len(self.inputs), 1)
        return np.repeat(starts, len(self.times), axis=1)  # shape (0, n) when there is no input

    def constant(self, values: dict[str, float] | list[float]) -> np.ndarray:
        vals = [values[n] for n in self.names] if isinstance(values, dict) else list(values)
        return np.repeat(np.asarray(vals, dtype=float)[:, None], len(self.times), axis=1)

    def project(self, w: np.ndarray) -> np.ndarray:
        """The paper's InBox: saturate every sample into its input's range."""
        return np.clip(w, self.lower[:, None], self.upper[:, None])


@dataclass(frozen=True, eq=False)
class InitialSpace:
    """Searchable start values (FMU states or parameters) and their boxes; may be empty."""

    ranges: tuple[InputRange, ...] = ()

    @property
    def names(self) -> tuple[str, ...]:
        return tuple(r.name for r in self.ranges)

    @property
    def lower(self) -> np.ndarray:
        return np.array([r.lower for r in self.ranges], dtype=float)

    @property
    def upper(self) -> np.ndarray:
        return np.array([r.upper for r in self.ranges], dtype=float)

    def nominal(self) -> np.ndarray:
        return np.array([r.start for r in self.ranges], dtype=float)

    def project(self, x0: np.ndarray) -> np.ndarray:
        return np.clip(x0, self.lower, self.upper)

    def as_dict(self, x0: np.ndarray) -> dict[str, float]:
        return {n: float(v) for n, v in zip(self.names, x0, strict=True)}


@dataclass(frozen=True, eq=False)
class Candidate:
    """Searchable start values ``x0`` (ordered as the initial space) and inputs ``w[nw, n]``."""

    x0: np.ndarray
    w: np.ndarray
    params: np.ndarray | None = None  # the sampler's parameter vector, when it made this candidate
    origin: str = ""


class SearchSpace(Protocol):
    """What a search space offers (a :class:`~fmu_falsifier.problem.Problem` is one): its boxes."""

    inputs: InputSpace
    initial: InitialSpace
