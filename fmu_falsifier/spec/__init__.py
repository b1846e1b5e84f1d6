"""Spec files: a falsification problem written down in TOML, validated all at once.

A spec names an FMU (path relative to the spec file), the inputs to search and how they are
parameterized, start values or parameters (fixed, or a range to search), the horizon and grid,
solver tolerances, one or more named STL requirements, and the search method, budget and seed.
See ``docs/spec-reference.md`` for every key.

:func:`load_spec` checks the whole file before returning and raises one
:class:`~fmu_falsifier.errors.SpecError` listing *every* problem, each naming the file, the
field, what was expected and what was found::

    specs/sc.toml: [inputs.Fs] range = [4.01, 3.99]: lower bound must be below upper (line 9)

Rooms: :mod:`.model` (the validated :class:`Spec` and what it builds), :mod:`.checker` (reading
TOML values into problems), :mod:`.load` (one reader per section of the file).

>>> spec = load_spec("specs/steam_condenser.toml")                      # doctest: +SKIP
>>> problem = spec.problem("pressure")                                  # doctest: +SKIP
>>> result = falsify(problem, search=spec.strategy(), budget=spec.budget(), seed=spec.seed)  # doctest: +SKIP
"""

from .load import METHODS, PARAMETERIZATIONS, SOLVERS, known_methods, load_spec, load_spec_text, load_specs
from .model import InputSpec, RequirementSpec, Spec

__all__ = ["load_spec", "load_spec_text", "load_specs", "Spec", "InputSpec", "RequirementSpec", "known_methods",
           "METHODS", "PARAMETERIZATIONS", "SOLVERS"]
