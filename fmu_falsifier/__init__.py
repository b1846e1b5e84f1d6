"""fmu-falsifier: gray-box falsification of FMI 2.0 closed loops by optimal control.

>>> from fmu_falsifier import falsify, load_spec
>>> spec = load_spec("specs/steam_condenser.toml")                       # doctest: +SKIP
>>> result = falsify(spec.problem(), search=spec.strategy(), budget=spec.budget())  # doctest: +SKIP
"""

from __future__ import annotations

__version__ = "0.1.0"

_EXPORTS = {
    "Budget": "budget", "falsify": "search.base", "Result": "search.base", "load_spec": "spec",
    "make_strategy": "search.registry", "FmuSystem": "fmu", "Problem": "problem",
    "Requirement": "problem", "Candidate": "signals", "InputRange": "signals", "InputSpace": "signals",
    "InitialSpace": "signals", "GradientDescent": "search.gradient", "worst_case_margin": "margin",
    "check_gradient": "gradients.check", "parse": "stl", "robustness": "stl",
}
__all__ = sorted(_EXPORTS)


def __getattr__(name: str):
    """Import on first use, so ``import fmu_falsifier`` stays cheap for the CLI."""
    if name in _EXPORTS:
        import importlib

        return getattr(importlib.import_module(f".{_EXPORTS[name]}", __name__), name)
    raise AttributeError(f"module 'fmu_falsifier' has no attribute {name!r}")
