"""The adapter over fmpy: open once, reset many; simulate and linearize through FMI calls only."""

from .linearization import Linearization
from .protocol import InProcessSystem, System
from .system import Capabilities, FmuSystem

__all__ = ["Capabilities", "FmuSystem", "InProcessSystem", "Linearization", "System"]
