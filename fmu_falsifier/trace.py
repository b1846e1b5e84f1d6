"""The one time-series convention of the package.

A :class:`Trace` holds a simulated trajectory on a strictly increasing time grid:
``times[n]``, ``states[nx, n]``, ``outputs[ny, n]``, ``inputs[nw, n]``, each row named.
FMPy's record arrays are converted into this once, at the adapter's boundary.

>>> tr = Trace(times=np.array([0.0, 1.0]), states=np.zeros((0, 2)), outputs=np.array([[1.0, 2.0]]),
...            inputs=np.zeros((0, 2)), output_names=("y",))
>>> tr["y"]
array([1., 2.])
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field

import numpy as np

from .errors import SignalError


@dataclass(frozen=True)
class Trace:
    """A simulated trajectory: every state, output and input sampled on ``times``.

    ``stages`` holds what a fixed-step integrator needs for its exact (discrete) adjoint; it is
    ``None`` for adaptive solvers and co-simulation. ``events`` are the times of the events the
    simulation handled (state events between grid points included; the samples at an event
    instant are the values after it). ``termination`` says why the trace ends before the
    requested stop time (the model asked to terminate), else ``None``.
    """

    times: np.ndarray
    states: np.ndarray
    outputs: np.ndarray
    inputs: np.ndarray
    state_names: tuple[str, ...] = ()
    output_names: tuple[str, ...] = ()
    input_names: tuple[str, ...] = ()
    stages: object | None = field(default=None, compare=False, repr=False)
    info: Mapping[str, object] = field(default_factory=dict, compare=False, repr=False)
    events: tuple[float, ...] = field(default=(), compare=False, repr=False)
    termination: str | None = field(default=None, compare=False)

    def __post_init__(self) -> None:
        n = len(self.times)
        for what, arr, names in (("states", self.states, self.state_names),
                                 ("outputs", self.outputs, self.output_names),
                                 ("inputs", self.inputs, self.input_names)):
            if arr.ndim != 2 or arr.shape[1] != n:
                raise ValueError(f"Trace.{what} has shape {arr.shape}; expected (k, {n})")
            if names and len(names) != arr.shape[0]:
                raise ValueError(f"Trace.{what} has {arr.shape[0]} rows but {len(names)} names")
        if n > 1 and not np.all(np.diff(self.times) > 0):
            raise ValueError("Trace.times must be strictly increasing")

    @property
    def names(self) -> tuple[str, ...]:
        """Every signal name, outputs first (outputs win over states and inputs of the same name)."""
        return self.output_names + self.state_names + self.input_names

    def __contains__(self, name: object) -> bool:
        return name in self.names

    def __getitem__(self, name: str) -> np.ndarray:
        for names, arr in ((self.output_names, self.outputs), (self.state_names, self.states),
                           (self.input_names, self.inputs)):
            if name in names:
                return arr[names.index(name)]
        raise SignalError(f"no signal named {name!r} in the trace; it has {', '.join(self.names)}")

    def signals(self) -> dict[str, np.ndarray]:
        """A name → values mapping of every signal (what the STL monitor consumes)."""
        return {name: self[name] for name in reversed(self.names)}

    def index_of(self, t: float) -> int:
        """Index of the grid point at (or nearest to) time ``t``."""
        return int(np.argmin(np.abs(self.times - t)))
