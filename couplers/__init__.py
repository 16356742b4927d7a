"""Couplers: orchestrate components through the Component contract (they never import a solver).

Schemes (entry-point group ``cosim.couplers``): ``lie`` and ``strang`` (:mod:`couplers.sequential`),
``jacobi`` (:mod:`couplers.jacobi`), ``implicit`` (:mod:`couplers.implicit`); the machinery they
share is in :mod:`couplers.base`.
"""

from couplers.base import (Coupler, MeshInverted, NonFiniteError, StepRecord, SubstepLimitError, WiringError, check_wiring,
                           macro_steps)
from couplers.implicit import ImplicitCoupler
from couplers.jacobi import JacobiCoupler
from couplers.remesh_policy import RemeshPolicy
from couplers.sequential import SequentialCoupler, StrangCoupler

__all__ = ["Coupler", "ImplicitCoupler", "JacobiCoupler", "MeshInverted", "NonFiniteError", "RemeshPolicy", "SequentialCoupler",
           "StepRecord", "StrangCoupler", "SubstepLimitError", "WiringError", "check_wiring", "macro_steps"]
