"""The validated spec: what a spec file describes, and the problems, strategies and budgets built from it.

:func:`~fmu_falsifier.spec.load_spec` makes a :class:`Spec`; nothing here reads or checks TOML.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace
from functools import cached_property
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from ..budget import Budget
from ..errors import FalsifierError
from ..names import did_you_mean
from ..problem import Problem, Requirement, SimulationOptions
from ..signals import InitialSpace, InputRange, InputSpace

if TYPE_CHECKING:
    from ..fmu import FmuSystem
    from ..search.base import Strategy


@dataclass(frozen=True)
class InputSpec:
    """One searched FMU input: its box, nominal value and parameterization."""

    name: str
    lower: float
    upper: float
    nominal: float | None = None
    parameterization: str = "grid"
    control_points: int | None = None
    varying_times: bool = False
    min_step: float | None = None
    description: str = ""
    integer: bool = False   # an FMI Integer/Boolean/Enumeration input: searched over integers
    #: ``class = "free"``: any signal on the grid within the range is in the class (the parameterization
    #: only shapes the samplers); otherwise the parameterization is the input class
    free: bool = False

    def range(self) -> InputRange:
        return InputRange(self.name, self.lower, self.upper, self.nominal, self.integer)

    @property
    def declared(self) -> bool:
        """The parameterization is a constraint: counterexamples are members of it."""
        return not self.free and self.parameterization != "grid"


@dataclass(frozen=True)
class RequirementSpec:
    """One named requirement: STL text (parsed once at load time) and a description."""

    name: str
    formula: str
    description: str = ""
    parsed: Any = field(default=None, compare=False, repr=False)

    def requirement(self) -> Requirement:
        if self.parsed is not None:
            return Requirement(self.name, self.formula, self.parsed, self.description)
        return Requirement.parse(self.formula, self.name, self.description)


@dataclass(frozen=True, eq=False)
class Spec:
    """A loaded, validated spec file. Build problems, strategies and budgets from it."""

    path: Path
    name: str
    description: str
    fmu_path: Path
    horizon: float
    grid: float
    inputs: tuple[InputSpec, ...]
    fixed_start: dict[str, float]
    searched_start: tuple[InputRange, ...]
    requirements: tuple[RequirementSpec, ...]
    simulation: SimulationOptions
    confirmation: SimulationOptions
    method: str
    method_options: dict[str, Any]
    max_simulations: int | None
    max_seconds: float | None
    max_linearizations: int | None
    seed: int | None
    markers: tuple[str, ...]
    data: dict[str, Any] = field(repr=False)
    text: str = field(default="", repr=False)
    #: the FMI interface the FMU is opened through: "auto" (model exchange where offered), "me", "cs"
    interface: str = "auto"
    _system: Any = field(default=None, repr=False)
    #: the ``[confirmation]`` ensemble (``None``: the FMU's default); ``confirmation`` is its first
    confirmations: tuple[SimulationOptions, ...] | None = None
    #: ``[search] robust``: solver-robust search over the ensemble
    robust: bool = False
    #: ``[search] confirm_below``: near misses below this robustness are confirmed too
    confirm_below: float = 0.0
    #: ``[search] margin``: take the worst-case margin before the search (``false``: the spec's author
    #: knows it cannot hold here, e.g. a hybrid loop whose linearization fails its check)
    margin: bool = True
    #: ``[search] warm_start``: counterexample CSVs the run simulates first and starts from
    warm_start: tuple[Path, ...] = ()

    # -- the pieces of a falsification -----------------------------------------------------------------
    @cached_property
    def system(self) -> FmuSystem:
        """The FMU, opened once."""
        if self._system is not None:
            return self._system
        from ..fmu import FmuSystem
        return FmuSystem(str(self.fmu_path), interface=self.interface)

    @property
    def times(self) -> np.ndarray:
        """The simulation grid ``0, grid, 2 grid, ..., horizon``."""
        n = int(round(self.horizon / self.grid))
        return np.arange(n + 1, dtype=float) * self.grid

    @property
    def requirement_names(self) -> tuple[str, ...]:
        return tuple(r.name for r in self.requirements)

    def requirement(self, name: str | None = None) -> RequirementSpec:
        """The requirement called ``name``; ``None`` is allowed when the spec has exactly one."""
        if name is None:
            if len(self.requirements) == 1:
                return self.requirements[0]
            raise FalsifierError(f"{self.path}: the spec has {len(self.requirements)} requirements "
                                 f"({', '.join(self.requirement_names)}); name one")
        for r in self.requirements:
            if r.name == name:
                return r
        hint = did_you_mean(name, self.requirement_names)
        raise FalsifierError(f"{self.path}: no requirement named {name!r}{hint}"
                             f"; the spec has {', '.join(self.requirement_names)}")

    def input_space(self) -> InputSpace:
        return InputSpace(tuple(i.range() for i in self.inputs), self.times)

    def problem(self, requirement: str | None = None) -> Problem:
        """The :class:`~fmu_falsifier.problem.Problem` of one requirement (``None``: the only one)."""
        req = self.requirement(requirement)
        problem = Problem(self.system, req.requirement(), self.input_space(),
                          InitialSpace(self.searched_start), dict(self.fixed_start), self.simulation,
                          self.confirmations, name=f"{self.name}/{req.name}", robust=self.robust,
                          confirm_below=self.confirm_below)
        if self.constrained:
            from ..parameterization import bind
            problem = replace(problem, input_class=bind(self.input_class(), problem))
        return problem

    def parameterization(self) -> Any:
        """The samplers' input parameterization built from the ``[inputs.*]`` tables."""
        from .. import parameterization as par
        return _build_parameterization(par, self)

    @property
    def constrained(self) -> bool:
        """Some input's parameterization is its declared class (not ``class = "free"``, not ``grid``)."""
        return any(i.declared for i in self.inputs)

    def input_class(self) -> Any:
        """The declared input class as a parameterization scheme: each input's own, the grid signal for
        an input of ``class = "free"`` (every counterexample is a member, :meth:`Problem.in_class
        <fmu_falsifier.problem.Problem.in_class>`)."""
        from ..parameterization import ControlPoints, Scheme
        scheme = self.parameterization()
        return Scheme(scheme.default, {i.name: scheme.shape_of(i.name) if i.declared else ControlPoints("grid")
                                       for i in self.inputs})

    def strategy_options(self, method: str | None = None) -> dict[str, Any]:
        """The options :func:`~fmu_falsifier.search.registry.make_strategy` gets for ``method``.

        ``[search] options`` apply to the spec's own method only; every method gets the
        parameterization of ``[inputs.*]`` (``gd`` for its restarts). With a declared input class
        (:attr:`constrained`) the descent of ``gd``, ``vertex+gd`` and the hybrids stays in it
        (``family``); ``family = false`` there is refused: it would leave the class the spec declares.
        """
        method = method or self.method
        key = method.strip().lower()
        opts = dict(self.method_options) if method == self.method else {}
        if "parameterization" not in opts:
            opts["parameterization"] = self.parameterization()
        if not self.constrained:
            return opts
        leave = ('would leave the input class the spec declares; give the inputs class = "free" for the '
                 "whole-signal descent")
        if key in ("gd", "vertex+gd"):
            if opts.get("family") is False:
                raise FalsifierError(f"{self.path}: [search] options family = false {leave}")
            opts["family"] = True
            opts["parameterization"] = self.input_class()
        elif "+" in key:
            local = opts.get("local")
            if local is None or isinstance(local, dict):
                local = dict(local or {})
                if local.get("family") is False:
                    raise FalsifierError(f"{self.path}: [search] options local.family = false {leave}")
                local["family"] = True
                local["parameterization"] = self.input_class()
                opts["local"] = local
        return opts

    def strategy(self, method_override: str | None = None, **options: Any) -> Strategy:
        """The search strategy of ``[search]`` (or ``method_override``), with its options."""
        from ..search.registry import make_strategy
        method = method_override or self.method
        return make_strategy(method, **{**self.strategy_options(method), **options})

    def budget(self, max_simulations: int | None = None, max_seconds: float | None = None,
               max_linearizations: int | None = None) -> Budget:
        """The ``[budget]`` of the spec; each argument given overrides its field."""
        return Budget(max_simulations=(max_simulations if max_simulations is not None
                                       else self.max_simulations),
                      max_seconds=max_seconds if max_seconds is not None else self.max_seconds,
                      max_linearizations=(max_linearizations if max_linearizations is not None
                                          else self.max_linearizations))

    def describe(self) -> dict[str, Any]:
        """The spec as stored in result files: its path, its resolved FMU and its TOML data."""
        return {"path": str(self.path), "name": self.name, "fmu": str(self.fmu_path), "data": self.data}


def _build_parameterization(par: Any, spec: Spec) -> Any:
    """Map the ``[inputs.*]`` tables onto :mod:`fmu_falsifier.parameterization` objects."""
    builder = getattr(par, "from_spec", None)
    if builder is not None:
        return builder(spec)
    kwargs_list = [dict(name=i.name, kind=i.parameterization, control_points=i.control_points,
                        varying_times=i.varying_times, min_step=i.min_step) for i in spec.inputs]
    make = getattr(par, "make_parameterization", None)
    if make is None:
        raise FalsifierError("fmu_falsifier.parameterization has no builder the spec loader knows")
    return make(kwargs_list, spec.input_space())
