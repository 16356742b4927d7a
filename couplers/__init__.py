"""Couplers: orchestrate components through the Component contract (they never import a solver)."""

from couplers.sequential import SequentialCoupler, StepRecord, WiringError, check_wiring, macro_steps

__all__ = ["SequentialCoupler", "StepRecord", "WiringError", "check_wiring", "macro_steps"]
