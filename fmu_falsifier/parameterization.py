"""Finite-dimensional input parameterizations for the global samplers (S-TaLiRo style).

A sampler moves in a box of parameter vectors ``θ``; a :class:`Parameterization` maps each ``θ``
onto a :class:`~fmu_falsifier.signals.Candidate`: the searched start values, and every input
signal on the full simulation grid (clipped into its input box), with ``params=θ``.

The layout of ``θ`` is ``[x0 | values of input 1 | ... | values of input m | times of input 1 |
... | times of input m]``:

* ``x0``: one entry per searched start value (the problem's :class:`InitialSpace`), in its box.
* values: ``count`` control-point values per input, each in its input's range.
* times (only with ``varying_times``): the control-point times are search variables, as with
  S-TaLiRo's ``varying_cp_times``. They are sorted before use (so the order of the entries does
  not matter) and lie in ``[0, T]`` (``T`` the horizon, relative to the first grid time):

  - ``hold`` (S-TaLiRo ``pconst``): the first control point is at ``t = 0``; ``count - 1`` times
    are searched, the value of control point ``j`` is held from ``t_j`` to ``t_{j+1}``;
  - ``linear`` / ``pchip``: the first point is at 0 and the last at ``T``; ``count - 2`` interior
    times are searched.

  ``min_step`` (seconds) keeps consecutive times at least that far apart: the searched entries live
  in ``[0, T - (count - 1) min_step]`` and the ``j``-th sorted one is shifted by ``j min_step``.

With fixed times, ``hold`` has ``count`` pieces of equal length ``T / count``; ``linear`` and
``pchip`` put ``count`` points evenly on ``[0, T]`` (both as S-TaLiRo). ``grid`` is the free-form
signal: one value per grid point (``count`` is the grid length; no times).

On the grid, signals are sampled at the grid times (the FMU input is then held over each grid
interval, as everywhere in the package).

>>> from fmu_falsifier.signals import InputRange, InputSpace
>>> space = InputSpace((InputRange("Fs", 3.99, 4.01, 4.0),), np.linspace(0.0, 35.0, 3501))
>>> par = Parameterization(space, shapes=(PAPER_STEAM_CONDENSER,))
>>> par.dimension                       # 12 values + 11 times
23
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from .errors import FalsifierError
from .signals import Candidate, InitialSpace, InputSpace, SearchSpace, within

KINDS = ("hold", "linear", "pchip", "grid")
_ALIASES = {"pconst": "hold", "zoh": "hold", "piecewise_constant": "hold", "piecewise_linear": "linear"}


class ParameterizationError(FalsifierError, ValueError):
    """A parameterization that cannot be built (bad kind, too few control points, ...)."""


#: At most this many constant corners (:meth:`Parameterization.constant_corners`) are tried.
CONSTANT_CORNERS_LIMIT = 64


@dataclass(frozen=True)
class ControlPoints:
    """How one input signal is parameterized: interpolation ``kind``, ``count``, times fixed or searched.

    ``count=None`` means: the grid length for ``grid``, otherwise :data:`DEFAULT_COUNT`.
    """

    kind: str = "hold"
    count: int | None = None
    varying_times: bool = False
    min_step: float | None = None

    def __post_init__(self) -> None:
        kind = _ALIASES.get(self.kind, self.kind)
        if kind not in KINDS:
            raise ParameterizationError(f"unknown interpolation {self.kind!r}; "
                                        f"expected one of {', '.join(KINDS)}")
        object.__setattr__(self, "kind", kind)
        if self.count is not None and (not isinstance(self.count, int | np.integer) or self.count < 1):
            raise ParameterizationError(f"control_points must be a positive integer, got {self.count!r}")
        if kind in ("linear", "pchip") and self.count is not None and self.count < 2:
            raise ParameterizationError(f"{kind} interpolation needs at least 2 control points, "
                                        f"got {self.count}")
        if kind == "grid" and self.varying_times:
            raise ParameterizationError("a grid input has one value per grid point; its times cannot vary")
        if self.min_step is not None and not (self.min_step >= 0 and np.isfinite(self.min_step)):
            raise ParameterizationError(f"min_step must be a non-negative number, got {self.min_step!r}")

    def resolved_count(self, n_grid: int) -> int:
        if self.kind == "grid":
            return n_grid
        count = DEFAULT_COUNT if self.count is None else int(self.count)
        if count > n_grid:
            raise ParameterizationError(f"{count} control points but the simulation grid has only "
                                        f"{n_grid} points")
        return count

    def n_times(self, n_grid: int) -> int:
        """How many searched time entries this input contributes to ``θ``."""
        if not self.varying_times:
            return 0
        count = self.resolved_count(n_grid)
        return count - 1 if self.kind == "hold" else max(count - 2, 0)


#: Control points per input when a count is not given.
DEFAULT_COUNT = 12
#: The paper's steam-condenser protocol (HSCC 2019, sec. 5.2): 12 control points, hold, varying times.
PAPER_STEAM_CONDENSER = ControlPoints("hold", 12, varying_times=True)
#: What a sampler uses when it is given no parameterization.
DEFAULT = PAPER_STEAM_CONDENSER


@dataclass(frozen=True)
class Scheme:
    """A parameterization not yet bound to a problem: a default shape and per-input overrides.

    :meth:`bind` makes the :class:`Parameterization` of one problem (its inputs, grid and initial
    space), which is what samplers use. Picklable; cheap to put into strategy configurations.
    """

    default: ControlPoints = DEFAULT
    inputs: Mapping[str, ControlPoints] = field(default_factory=dict)

    def shape_of(self, name: str) -> ControlPoints:
        return self.inputs.get(name, self.default)

    def bind(self, problem: SearchSpace) -> Parameterization:
        return Parameterization(problem.inputs, problem.initial,
                                tuple(self.shape_of(n) for n in problem.inputs.names))


@dataclass(frozen=True, eq=False)
class Parameterization:
    """The map ``θ ↦ Candidate`` of one problem; see the module docstring for the layout of ``θ``."""

    inputs: InputSpace
    initial: InitialSpace = field(default_factory=InitialSpace)
    shapes: tuple[ControlPoints, ...] = ()

    def __post_init__(self) -> None:
        if not self.shapes:
            object.__setattr__(self, "shapes", (DEFAULT,) * len(self.inputs.inputs))
        if len(self.shapes) != len(self.inputs.inputs):
            raise ParameterizationError(f"{len(self.shapes)} control-point shapes for "
                                        f"{len(self.inputs.inputs)} inputs ({', '.join(self.inputs.names)})")
        t = np.asarray(self.inputs.times, dtype=float)
        horizon = float(t[-1] - t[0]) if len(t) > 1 else 0.0
        n = len(t)
        counts = tuple(s.resolved_count(n) for s in self.shapes)
        ntimes = tuple(s.n_times(n) for s in self.shapes)
        for name, s, c in zip(self.inputs.names, self.shapes, counts, strict=True):
            if s.min_step and s.varying_times and (c - 1) * s.min_step > horizon + 1e-12:
                raise ParameterizationError(f"input {name!r}: {c} control points at least {s.min_step:g} s "
                                            f"apart do not fit in the horizon of {horizon:g} s")
        object.__setattr__(self, "_rel", t - t[0])
        object.__setattr__(self, "_horizon", horizon)
        object.__setattr__(self, "_counts", counts)
        object.__setattr__(self, "_ntimes", ntimes)

    # -- the box of θ -------------------------------------------------------------------------------------
    @property
    def counts(self) -> tuple[int, ...]:
        """Control points per input."""
        return self._counts  # type: ignore[attr-defined]

    @property
    def dimension(self) -> int:
        return len(self.initial.ranges) + sum(self.counts) + sum(self._ntimes)  # type: ignore[attr-defined]

    @property
    def lower(self) -> np.ndarray:
        return self._bounds()[0]

    @property
    def upper(self) -> np.ndarray:
        return self._bounds()[1]

    def _bounds(self) -> tuple[np.ndarray, np.ndarray]:
        lo = [self.initial.lower] if self.initial.ranges else []
        hi = [self.initial.upper] if self.initial.ranges else []
        for r, c in zip(self.inputs.inputs, self.counts, strict=True):
            lo.append(np.full(c, r.lower))
            hi.append(np.full(c, r.upper))
        for s, k in zip(self.shapes, self._ntimes, strict=True):  # type: ignore[attr-defined]
            lo.append(np.zeros(k))
            hi.append(np.full(k, self._time_span(s)))
        cat = np.concatenate
        return (cat(lo) if lo else np.zeros(0), cat(hi) if hi else np.zeros(0))

    def _time_span(self, s: ControlPoints) -> float:
        count = s.resolved_count(len(self._rel))  # type: ignore[attr-defined]
        return max(self._horizon - (count - 1) * (s.min_step or 0.0), 0.0)  # type: ignore[attr-defined]

    @property
    def names(self) -> tuple[str, ...]:
        """A label for each entry of ``θ`` (``x0:NAME``, ``NAME[j]``, ``NAME.t[j]``)."""
        out = [f"x0:{n}" for n in self.initial.names]
        for n, c in zip(self.inputs.names, self.counts, strict=True):
            out += [f"{n}[{j}]" for j in range(c)]
        for n, k in zip(self.inputs.names, self._ntimes, strict=True):  # type: ignore[attr-defined]
            out += [f"{n}.t[{1 + j}]" for j in range(k)]
        return tuple(out)

    # -- θ -> candidate -----------------------------------------------------------------------------------
    def split(self, theta: np.ndarray) -> tuple[np.ndarray, list[np.ndarray], list[np.ndarray]]:
        """``θ`` as (x0, per-input control-point values, per-input control-point times)."""
        theta = np.asarray(theta, dtype=float).reshape(-1)
        if theta.shape[0] != self.dimension:
            raise ParameterizationError(f"parameter vector has {theta.shape[0]} entries; "
                                        f"expected {self.dimension}")
        nx = len(self.initial.ranges)
        x0, pos = theta[:nx], nx
        values = []
        for c in self.counts:
            values.append(theta[pos:pos + c])
            pos += c
        times = []
        for s, k, c in zip(self.shapes, self._ntimes, self.counts, strict=True):  # type: ignore[attr-defined]
            times.append(self._cp_times(s, c, theta[pos:pos + k]))
            pos += k
        return x0, values, times

    def _cp_times(self, s: ControlPoints, count: int, searched: np.ndarray) -> np.ndarray:
        T = self._horizon  # type: ignore[attr-defined]
        if s.kind == "grid":
            return self._rel.copy()  # type: ignore[attr-defined]
        if not s.varying_times:
            if s.kind == "hold":
                return np.arange(count, dtype=float) * (T / count)
            return np.linspace(0.0, T, count)
        m = s.min_step or 0.0
        u = np.sort(np.clip(searched, 0.0, self._time_span(s)))
        if s.kind == "hold":
            return np.concatenate(([0.0], u + m * np.arange(1, count)))
        if count == 2:
            return np.array([0.0, T])
        return np.concatenate(([0.0], u + m * np.arange(1, count - 1), [T]))

    def signals(self, theta: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """``(x0, w)``: the start values (in their box) and the inputs on the grid, ``w[nw, n]``."""
        x0, values, times = self.split(theta)
        rel = self._rel  # type: ignore[attr-defined]
        w = np.empty((len(values), len(rel)))
        for i, (s, v, tc) in enumerate(zip(self.shapes, values, times, strict=True)):
            w[i] = _interpolate(s.kind, tc, v, rel, self._horizon)  # type: ignore[attr-defined]
        x0 = self.initial.project(x0) if len(x0) else x0
        return x0, self.inputs.project(w)

    def candidate(self, theta: np.ndarray, origin: str = "") -> Candidate:
        """The candidate of ``θ``: start values, inputs lifted to the full grid, ``params=θ``."""
        theta = np.array(theta, dtype=float).reshape(-1)
        x0, w = self.signals(theta)
        return Candidate(x0, w, params=theta, origin=origin)

    # -- points of the box --------------------------------------------------------------------------------
    def nominal(self) -> np.ndarray:
        """The ``θ`` of the nominal candidate: nominal values, evenly spread control-point times."""
        parts = [self.initial.nominal()] if self.initial.ranges else []
        for r, c in zip(self.inputs.inputs, self.counts, strict=True):
            parts.append(np.full(c, r.start))
        for s, k in zip(self.shapes, self._ntimes, strict=True):  # type: ignore[attr-defined]
            parts.append(np.linspace(0.0, self._time_span(s), k + 2)[1:-1] if s.kind != "hold"
                         else np.arange(1, k + 1) * (self._time_span(s) / (k + 1)))
        return np.concatenate(parts) if parts else np.zeros(0)

    def sample(self, rng: np.random.Generator, corners: float = 0.0, spread: float = 0.0,
               alternate: bool = False) -> np.ndarray:
        """A uniform random ``θ`` in the box, or one near its corners.

        With ``corners`` = q each *value* entry (a start value or a control-point value, not a
        control-point time) is instead near its lower or upper bound (even odds) with probability
        q: within ``spread`` (a fraction of its range) of that bound, uniformly, or exactly at it
        when ``spread`` is 0. q = 1 samples the vertices of the value box with random times
        (Breach's corner samples). ``alternate``: the control-point values of each input take the
        two ends in turn from a random first one, a random-phase square wave at the fastest
        switching the parameterization allows (the binary excitation signal of system
        identification); the spread makes each switch a fresh start for a sensitive loop.
        """
        theta = rng.uniform(self.lower, self.upper)
        if corners <= 0:
            return theta
        lo, hi = self.lower, self.upper
        at_bound = self.value_mask & (rng.random(self.dimension) < corners)
        upper = rng.random(self.dimension) < 0.5
        if alternate:
            pos = len(self.initial.ranges)
            for c in self.counts:
                upper[pos:pos + c] = (np.arange(c) + int(rng.integers(2))) % 2 == 1
                pos += c
        inward = spread * (hi - lo) * rng.random(self.dimension) if spread else 0.0
        return np.where(at_bound, np.where(upper, hi - inward, lo + inward), theta)

    def constant_corners(self, rng: np.random.Generator, limit: int = CONSTANT_CORNERS_LIMIT) -> list[np.ndarray]:
        """The ``θ`` of the constant corners, in random order: every start value and every input held
        at one bound of its range for the whole horizon (all its control points at that bound; times
        nominal), each combination once. With more than ``limit`` combinations, ``limit`` distinct ones
        drawn at random. The corners of a box are where a monotone loop is most extreme (full throttle,
        a vehicle parked), and a constant signal is a member of every input class."""
        blocks = [1] * len(self.initial.ranges) + list(self.counts)
        k = len(blocks)
        if k < 63 and 2 ** k <= limit:   # every combination, in a random order
            codes = rng.permutation(2 ** k)
            corners = [(int(c) >> np.arange(k)) & 1 == 1 for c in codes]
        else:                            # distinct random ones (k may be far beyond an integer's bits)
            corners, seen = [], set()
            while len(corners) < limit:
                bits = rng.random(k) < 0.5
                if bits.tobytes() not in seen:
                    seen.add(bits.tobytes())
                    corners.append(bits)
        base, lo, hi = self.nominal(), self.lower, self.upper
        out = []
        for bits in corners:
            theta, pos = base.copy(), 0
            for j, size in enumerate(blocks):
                theta[pos:pos + size] = (hi if bits[j] else lo)[pos:pos + size]
                pos += size
            out.append(theta)
        return out

    @property
    def value_mask(self) -> np.ndarray:
        """Which entries of ``θ`` are values (start values, control-point values), not times."""
        mask = np.zeros(self.dimension, dtype=bool)
        mask[: len(self.initial.ranges) + sum(self.counts)] = True
        return mask

    def clip(self, theta: np.ndarray) -> np.ndarray:
        return np.clip(theta, self.lower, self.upper)

    def to_unit(self, theta: np.ndarray) -> np.ndarray:
        """``θ`` scaled to the unit box (degenerate ranges map to 0.5)."""
        lo, hi = self._bounds()
        span = hi - lo
        safe = np.where(span > 0, span, 1.0)
        return np.where(span > 0, (np.asarray(theta, dtype=float) - lo) / safe, 0.5)

    def from_unit(self, u: np.ndarray) -> np.ndarray:
        lo, hi = self._bounds()
        return lo + np.clip(np.asarray(u, dtype=float), 0.0, 1.0) * (hi - lo)

    # -- membership -----------------------------------------------------------------------------------------
    def contains(self, candidate: Candidate) -> bool:
        """Whether ``candidate`` is a member of this family: its start values in their box and every
        input signal one that some ``θ`` makes (within ``MEMBER_TOL`` of the input's range).

        A candidate that carries its ``θ`` (``params``, from this family) is checked by re-making it.
        Otherwise each input is read off its grid signal: ``grid`` takes any signal in the box; ``hold``
        with fixed times one constant value per piece, with searched times at most ``count - 1``
        switches, the first at least ``min_step`` after the start and consecutive ones at least
        ``min_step`` apart (to one grid step, where the switch may lie); ``linear`` with fixed times the
        interpolant of its own values at the control times. A ``pchip`` or searched-times ``linear``
        signal cannot be read off the grid: without its ``θ`` it is not taken for a member.
        """
        x0 = np.asarray(candidate.x0, dtype=float)
        w = np.asarray(candidate.w, dtype=float)
        if w.shape != self.inputs.shape or x0.shape != (len(self.initial.ranges),):
            return False
        if not (within(x0, self.initial.lower, self.initial.upper)
                and within(w, self.inputs.lower[:, None], self.inputs.upper[:, None])):
            return False
        params = candidate.params
        if params is not None and np.shape(params) == (self.dimension,):
            x_p, w_p = self.signals(np.asarray(params, dtype=float))
            if _close(w_p, w) and _close(x_p, x0):
                return True
        return all(self._row_member(i, s, w[i]) for i, s in enumerate(self.shapes))

    def _row_member(self, i: int, s: ControlPoints, row: np.ndarray) -> bool:
        if s.kind == "grid":
            return True
        count, rel = self.counts[i], self._rel  # type: ignore[attr-defined]
        if s.kind == "hold":
            switches = np.flatnonzero(~_close_pairs(row[1:], row[:-1])) + 1   # first samples of new values
            if not s.varying_times:
                starts = self._cp_times(s, count, np.zeros(0))
                allowed = np.searchsorted(rel, starts - 1e-9 * max(self._horizon, 1.0))  # type: ignore[attr-defined]
                return bool(np.isin(switches, allowed).all())
            if len(switches) > count - 1:
                return False
            if not s.min_step:
                return True
            dt = float(rel[1] - rel[0]) if len(rel) > 1 else 0.0
            at = np.concatenate(([0.0], rel[switches]))
            return bool(np.all(np.diff(at) >= s.min_step - dt - 1e-12))
        if s.kind == "linear" and not s.varying_times:
            tc = self._cp_times(s, count, np.zeros(0))
            basis = np.stack([np.interp(rel, tc, np.eye(count)[j]) for j in range(count)], axis=1)
            v, *_ = np.linalg.lstsq(basis, row, rcond=None)
            return _close(basis @ v, row)
        return False

    def describe(self) -> dict[str, Any]:
        return {"dimension": self.dimension,
                "inputs": {n: {"kind": s.kind, "control_points": c, "varying_times": s.varying_times,
                               "min_step": s.min_step}
                           for n, s, c in zip(self.inputs.names, self.shapes, self.counts, strict=True)},
                "initial": list(self.initial.names)}


#: relative tolerance of :meth:`Parameterization.contains` (values re-made from θ, or read off the grid)
MEMBER_TOL = 1e-9


def _close(a: np.ndarray, b: np.ndarray) -> bool:
    return bool(np.all(_close_pairs(a, b)))


def _close_pairs(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    a, b = np.asarray(a, dtype=float), np.asarray(b, dtype=float)
    return np.abs(a - b) <= MEMBER_TOL * np.maximum(1.0, np.maximum(np.abs(a), np.abs(b)))


def _interpolate(kind: str, tc: np.ndarray, v: np.ndarray, t: np.ndarray, horizon: float) -> np.ndarray:
    """Control points ``(tc, v)`` evaluated at the grid times ``t`` (all relative to the start)."""
    if kind == "grid":
        return v.copy()
    if len(v) == 1:
        return np.full(len(t), v[0])
    eps = 1e-9 * max(horizon, 1.0)
    if kind == "hold":
        idx = np.searchsorted(tc, t + eps, side="right") - 1
        return v[np.clip(idx, 0, len(v) - 1)]
    # Equal times (searched times may coincide): only the later of the coinciding points is kept.
    keep = np.append(np.diff(tc) > eps, True)
    tc, v = tc[keep], v[keep]
    if len(tc) == 1:
        return np.full(len(t), v[0])
    if kind == "linear":
        return np.interp(t, tc, v)
    from scipy.interpolate import PchipInterpolator  # only a pchip family needs scipy

    return PchipInterpolator(tc, v, extrapolate=True)(t)


# -- builders ---------------------------------------------------------------------------------------------

def as_scheme(par: Scheme | ControlPoints | Parameterization | Mapping[str, Any] | None
              ) -> Scheme | Parameterization:
    """Normalize what a strategy's ``parameterization`` option may be into a Scheme or a bound map.

    Accepts a :class:`Scheme`, a :class:`ControlPoints` (used for every input), a bound
    :class:`Parameterization`, ``None`` (:data:`DEFAULT`), or a mapping such as
    ``{"kind": "hold", "control_points": 12, "varying_times": true}`` (from a spec's options).
    """
    if par is None:
        return Scheme()
    if isinstance(par, Scheme | Parameterization):
        return par
    if isinstance(par, ControlPoints):
        return Scheme(par)
    if isinstance(par, Mapping):
        return Scheme(_shape_from_mapping(par))
    raise ParameterizationError(f"cannot use {par!r} as an input parameterization")


def constrains(par: Scheme | ControlPoints | Parameterization | Mapping[str, Any] | None) -> bool:
    """True when ``par`` is an input *class*, not only a search basis: some input keeps its
    control-point times at least ``min_step`` apart (e.g. ARCH-COMP's "steps at least 3 s
    apart"). Then every search, the local one too, stays inside it."""
    if par is None:
        return False
    scheme = as_scheme(par)
    shapes = scheme.shapes if isinstance(scheme, Parameterization) else (scheme.default, *scheme.inputs.values())
    return any(s.min_step and s.varying_times for s in shapes)


def bind(par: Scheme | Parameterization, problem: SearchSpace) -> Parameterization:
    """The bound parameterization of ``problem``."""
    if isinstance(par, Parameterization):
        if par.inputs.shape != problem.inputs.shape or par.initial.names != problem.initial.names:
            raise ParameterizationError("the parameterization was built for another problem "
                                        f"(inputs {par.inputs.names} on {par.inputs.shape[1]} grid points)")
        return par
    return par.bind(problem)


def parameter_differences(par: Parameterization, theta: np.ndarray, rel: float = 1e-6
                          ) -> list[tuple[int, np.ndarray, np.ndarray, float]]:
    """Central differences of ``θ ↦ (x0, w)``, one parameter at a time: ``(m, Δx0, Δw, Δθ_m)``.

    The step is ``rel`` times the parameter's box width, cut at the box; a parameter whose two
    points coincide (a zero-width box) is left out. The one copy of ∂(x0, w)/∂θ that the margin's
    linearization and the gradient descent inside a family both use (no simulation).
    """
    width = np.maximum(par.upper - par.lower, 1e-12)
    out = []
    for m in range(len(theta)):
        h = rel * width[m]
        tp, tm = theta.copy(), theta.copy()
        tp[m] = min(tp[m] + h, par.upper[m])
        tm[m] = max(tm[m] - h, par.lower[m])
        if tp[m] == tm[m]:
            continue
        x_p, w_p = par.signals(tp)
        x_m, w_m = par.signals(tm)
        out.append((m, x_p - x_m, w_p - w_m, float(tp[m] - tm[m])))
    return out


def _shape_from_mapping(d: Mapping[str, Any]) -> ControlPoints:
    known = {"kind", "parameterization", "interpolation", "control_points", "count", "varying_times",
             "varying_cp_times", "min_step"}
    unknown = sorted(set(d) - known)
    if unknown:
        raise ParameterizationError(f"unknown parameterization key(s) {', '.join(unknown)}; "
                                    f"expected {', '.join(sorted(known))}")
    kind = d.get("kind", d.get("parameterization", d.get("interpolation", "hold")))
    count = d.get("control_points", d.get("count"))
    return ControlPoints(str(kind), None if count is None else int(count),
                         bool(d.get("varying_times", d.get("varying_cp_times", False))), d.get("min_step"))


def make_parameterization(per_input: Iterable[Mapping[str, Any]],
                          input_space: InputSpace | None = None) -> Scheme:
    """A :class:`Scheme` from one mapping per input (``name``, ``kind``, ``control_points``, ...).

    This is the builder the spec loader uses; ``input_space`` is accepted for validation only.
    """
    shapes: dict[str, ControlPoints] = {}
    for d in per_input:
        d = dict(d)
        name = d.pop("name")
        shapes[name] = _shape_from_mapping({k: v for k, v in d.items() if v is not None})
    if input_space is not None:
        missing = [n for n in input_space.names if n not in shapes]
        if missing:
            raise ParameterizationError(f"no parameterization for input(s) {', '.join(missing)}")
        for n in input_space.names:
            shapes[n].resolved_count(len(input_space.times))
    return Scheme(DEFAULT, shapes)


def from_spec(spec: Any) -> Scheme:
    """The :class:`Scheme` of a loaded spec's ``[inputs.*]`` tables."""
    return make_parameterization(
        [dict(name=i.name, kind=i.parameterization, control_points=i.control_points,
              varying_times=i.varying_times, min_step=i.min_step) for i in spec.inputs],
        spec.input_space())


def uniform_scheme(kind: str = "hold", count: int | None = None, varying_times: bool = False,
                   min_step: float | None = None) -> Scheme:
    """The same :class:`ControlPoints` for every input."""
    return Scheme(ControlPoints(kind, count, varying_times, min_step))


def paper_steam_condenser() -> Scheme:
    """12 control points, hold, varying times (the paper's protocol for the steam condenser)."""
    return Scheme(PAPER_STEAM_CONDENSER)


__all__: Sequence[str] = ("ControlPoints", "Scheme", "Parameterization", "ParameterizationError",
                          "PAPER_STEAM_CONDENSER", "DEFAULT", "DEFAULT_COUNT", "KINDS", "as_scheme", "bind",
                          "make_parameterization", "from_spec", "uniform_scheme", "paper_steam_condenser")


def parameter_jacobian(par: Parameterization, theta0: np.ndarray, rel: float = 1e-6
                       ) -> tuple[np.ndarray, np.ndarray]:
    """dw/dθ on the grid and dx0/dθ by central differences of the parameterization (no simulation):
    shapes (inputs, samples, parameters) and (start values, parameters)."""
    c0 = par.candidate(theta0)
    J = np.zeros(c0.w.shape + (len(theta0),))
    Jx = np.zeros((len(c0.x0), len(theta0)))
    for m, dx, dw, dtheta in parameter_differences(par, theta0, rel):
        J[:, :, m] = dw / dtheta
        Jx[:, m] = dx / dtheta
    return J, Jx
