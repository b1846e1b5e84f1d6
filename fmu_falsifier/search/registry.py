"""Search strategies by name: ``make_strategy("sa+gd", patience=30)``.

======== =====================================================================================
name     strategy
======== =====================================================================================
ur       uniform random sampling of the parameterized inputs (``corners = q``: each value at a
         random bound of its range with probability q, Breach's corner samples at q = 1; every
         sampler takes ``constant_corners = true``: the constant signals at the box's corners first,
         and ``nominal_first = true``: the nominal input before them)
sa       simulated annealing (S-TaLiRo's SA_Taliro: hit-and-run proposals, adaptive beta/step)
cmaes    CMA-ES (``cma``) on the unit box of the parameters, with IPOP restarts
nm       Nelder–Mead (``scipy.optimize.minimize``) with random restarts
gd       the paper's gray-box gradient descent alone, from the nominal candidate (CMA-ES when the
         gradient fails the run's own check)
ur+gd    UR, GD from the best sample after 50 samples without improvement (the paper's K)
sa+gd    SA, GD after 30 proposals without improvement (the paper's K)
cmaes+gd CMA-ES, GD after 30 samples without improvement
vertex+gd from the nominal input, jump to the input box's worst vertex under the linearization
         (up to 5 times while it improves), then GD (``GradientDescent(vertex_jumps=5)``)
======== =====================================================================================

Options: a sampler takes ``parameterization`` (a :class:`~fmu_falsifier.parameterization.Scheme`,
:class:`~fmu_falsifier.parameterization.ControlPoints`, bound ``Parameterization`` or a mapping
such as ``{"kind": "hold", "control_points": 12, "varying_times": True}``) and its own fields
(e.g. ``sigma`` for CMA-ES, ``beta_start`` for SA). A hybrid takes ``patience``, ``local`` (a
mapping of :class:`~fmu_falsifier.search.gradient.GradientDescent` options — with
``family = true`` the descent stays in the sampler's input parameterization — or a local-search
object) and the sampler's options. ``gd`` takes GradientDescent's options (and ignores a
``parameterization``: it moves the whole signal on the grid). A parameterization that is a
constraint (``min_step`` with varying times, :func:`~fmu_falsifier.parameterization.constrains`)
is the input class: then ``family`` defaults to true and ``gd``/``vertex+gd`` keep it too, so
that no candidate leaves the class; ``gd``/``vertex+gd`` also take ``family = true`` themselves.
A co-simulation FMU needs none of it: its impulse-response gradient (the auto mode) is over every
grid sample or in a family alike; only ``mode = "perturbation"`` lives in a parameterization.
"""

from __future__ import annotations

import dataclasses
import functools
from collections.abc import Callable, Mapping
from typing import Any

from ..errors import FalsifierError
from ..parameterization import Parameterization, as_scheme, constrains
from .base import Sampler, SamplerSearch, Strategy
from .hybrid import Hybrid
from .samplers import CmaEs, NelderMead, SimulatedAnnealing, UniformRandom


class StrategyError(FalsifierError, ValueError):
    """An unknown strategy name or option."""


#: Sampler classes by name.
SAMPLERS: dict[str, type[Sampler]] = {"ur": UniformRandom, "sa": SimulatedAnnealing, "cmaes": CmaEs}
#: The paper's stagnation limits K (50 for UR, 30 for SA); CMA-ES uses the SA value.
DEFAULT_PATIENCE: dict[str, int] = {"ur": 50, "sa": 30, "cmaes": 30}
#: Every registered name, in the order of the table above.
METHODS: tuple[str, ...] = ("ur", "sa", "cmaes", "nm", "gd", "ur+gd", "sa+gd", "cmaes+gd", "vertex+gd")


def available() -> tuple[str, ...]:
    """The names :func:`make_strategy` accepts."""
    return METHODS


def _gradient_descent() -> type:
    from .gradient import GradientDescent
    return GradientDescent


def _fields(cls: type | Callable[..., Any]) -> set[str]:
    return {f.name for f in dataclasses.fields(cls) if f.init} if dataclasses.is_dataclass(cls) else set()


def accepted_options(name: str) -> tuple[str, ...]:
    """The options :func:`make_strategy` accepts for ``name``, sorted: the one list its errors name.

    ``gd``/``vertex+gd``: GradientDescent's fields but ``name`` (the registry's) and ``family``; a
    hybrid: its sampler's fields, ``patience`` and ``local``; a sampler or ``nm``: its fields."""
    key = str(name).strip().lower()
    if key in ("gd", "vertex+gd"):
        names = (_fields(_gradient_descent()) - {"name"}) | {"family", "parameterization"}   # the name is ours
    elif key == "nm":
        names = _fields(NelderMead)
    elif key in SAMPLERS:
        names = _fields(SAMPLERS[key])
    elif key in METHODS:
        names = _fields(SAMPLERS[key.partition("+")[0]]) | {"patience", "local"}
    else:
        names = set()
    return tuple(sorted(names))


def _build(cls: type | Callable[..., Any], method: str, options: Mapping[str, Any], local: bool = False) -> Any:
    """``cls(**options)``; an option ``cls`` does not take is refused with the list of
    :func:`accepted_options` (``local``: of the hybrid ``method``'s local search, a GradientDescent)."""
    if dataclasses.is_dataclass(cls):
        unknown = sorted(set(options) - _fields(cls))
        if unknown:
            accepted = sorted(_fields(cls) | {"family"}) if local else accepted_options(method)
            raise StrategyError(f"method {method!r}: unknown {'local ' if local else ''}option(s) "
                                f"{', '.join(unknown)}; {'its local search' if local else repr(method)} "
                                f"accepts {', '.join(accepted) or 'no options'}")
    try:
        return cls(**options)
    except (TypeError, ValueError) as exc:
        raise StrategyError(f"method {method!r}: {exc}") from exc


def cmaes_search(parameterization: Any = None) -> Strategy:
    """CMA-ES alone over ``parameterization`` (the black-box fallback of gd and vertex+gd)."""
    return SamplerSearch(CmaEs(parameterization=sampler_basis(parameterization)))


def sampler_basis(parameterization: Any) -> Any:
    """What a sampler of gd/vertex+gd (restarts, fallback) draws from: ``parameterization``, but the
    default control points where it is the free grid signal alone (one value per grid sample: no basis
    a sampler can search)."""
    if parameterization is None:
        return None
    scheme = as_scheme(parameterization)
    shapes = scheme.shapes if isinstance(scheme, Parameterization) else (scheme.default, *scheme.inputs.values())
    return None if all(s.kind == "grid" for s in shapes) else parameterization


def make_strategy(name: str, **options: Any) -> Strategy:
    """The strategy called ``name`` (see the module table) configured with ``options``.

    Raises :class:`StrategyError` naming the valid names (or options) on a bad name (or option).
    """
    key = str(name).strip().lower()
    if key not in METHODS:
        raise StrategyError(f"unknown search method {name!r}; valid methods are {', '.join(METHODS)}")
    if key in ("gd", "vertex+gd"):  # the full-resolution signal moves, unless the family is a constraint
        family = options.get("family")  # true: stay in the parameterization (e.g. a co-simulation FMU)
        opts = {k: v for k, v in options.items()
                if k != "family" and (k != "parameterization" or (constrains(v) if family is None else family))}
        if key == "vertex+gd":
            opts = {"vertex_jumps": 5, "name": "vertex+gd", **opts}
        # when the gradient fails the run's check, CMA-ES over the spec's input class spends the budget
        # (built only then: importing cma costs seconds)
        opts.setdefault("fallback", functools.partial(cmaes_search, options.get("parameterization")))
        # after the first descent, descents from uniform random members until the budget is spent
        opts.setdefault("restarts", UniformRandom(parameterization=sampler_basis(options.get("parameterization"))))
        return _build(_gradient_descent(), key, opts)
    if key == "nm":
        return _build(NelderMead, key, options)
    if key in SAMPLERS:
        return SamplerSearch(_build(SAMPLERS[key], key, options))
    sampler_name, _, _local_name = key.partition("+")
    opts = dict(options)
    patience = opts.pop("patience", DEFAULT_PATIENCE[sampler_name])
    local = opts.pop("local", None)
    if local is None or isinstance(local, Mapping):
        local_opts = dict(local or {})
        family = local_opts.pop("family", None)  # default: stay in the family when it is a constraint
        if family is None:
            family = constrains(opts.get("parameterization"))
        if family:  # the local search stays in the sampler's input family
            local_opts.setdefault("parameterization", opts.get("parameterization"))
        local = _build(_gradient_descent(), key, local_opts, local=True)
    sampler = _build(SAMPLERS[sampler_name], key, opts)
    try:
        return Hybrid(sampler, local, int(patience))
    except (TypeError, ValueError) as exc:
        raise StrategyError(f"method {key!r}: {exc}") from exc


__all__ = ["make_strategy", "available", "accepted_options", "METHODS", "SAMPLERS", "DEFAULT_PATIENCE", "StrategyError"]
