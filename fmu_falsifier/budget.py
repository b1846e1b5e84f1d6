"""What a search may spend, and the counters of what it spent.

>>> b = Budget(max_simulations=100, max_seconds=60.0)
>>> b.max_simulations
100
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

from .errors import BudgetExhausted


@dataclass(frozen=True)
class Budget:
    """Limits of one falsification run; ``None`` means unlimited (at least one must be set)."""

    max_simulations: int | None = 1000
    max_seconds: float | None = None
    max_linearizations: int | None = None

    def __post_init__(self) -> None:
        for name in ("max_simulations", "max_seconds", "max_linearizations"):
            v = getattr(self, name)
            if v is not None and not v > 0:
                raise ValueError(f"Budget.{name} must be positive or None, got {v!r}")
        if self.max_simulations is None and self.max_seconds is None:
            raise ValueError("Budget needs max_simulations or max_seconds (or both)")


@dataclass
class Counters:
    """What a run has spent so far; the driver checks it against the :class:`Budget`."""

    budget: Budget
    simulations: int = 0
    failed_simulations: int = 0
    linearizations: int = 0
    confirmations: int = 0
    gradient_storage: list[str] = field(default_factory=list)   # how linearized runs kept their Jacobians
    started: float = field(default_factory=time.perf_counter)

    @property
    def seconds(self) -> float:
        return time.perf_counter() - self.started

    def exhausted(self) -> str | None:
        """The reason the budget is spent, or ``None`` while there is budget left."""
        b = self.budget
        if b.max_simulations is not None and self.simulations >= b.max_simulations:
            return f"simulation budget of {b.max_simulations} spent"
        if b.max_seconds is not None and self.seconds >= b.max_seconds:
            return f"time budget of {b.max_seconds:g} s spent"
        if b.max_linearizations is not None and self.linearizations >= b.max_linearizations:
            return f"linearization budget of {b.max_linearizations} spent"
        return None

    def check(self) -> None:
        reason = self.exhausted()
        if reason is not None:
            raise BudgetExhausted(reason)
