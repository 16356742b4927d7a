r"""The cheap model: density linear in pressure and temperature.

.. math::

    \rho = \rho_0 \left(1 + \frac{P - P_0}{K} - \beta_T (T - T_0)\right),\qquad
    P = P_0 + K\left(\frac{\rho}{\rho_0} - 1 + \beta_T (T - T_0)\right),\qquad
    \left(\frac{\partial P}{\partial \rho}\right)_T = \frac{K}{\rho_0},

with K the isothermal bulk modulus [Pa] and beta_T the volumetric thermal expansion coefficient
[1/K] at the reference state (P0 [Pa], T0 [K], rho0 [kg/m^3]).

Defaults at T0 = 293.15 K, P0 = 0.101325 MPa, from CoolProp 8:

- water (IAPWS-95): rho0 = 998.207 kg/m^3, K = 1 / 4.5891e-10 Pa^-1 = 2.179 GPa,
  beta_T = 2.068e-4 1/K; within −0.00 % … +0.25 % of IAPWS-95 over 283–313 K, 0.1–20 MPa.
- air: rho0 = 1.2046 kg/m^3 (Lemmon et al. 2000) with K = P0 and beta_T = 1 / T0, i.e. the ideal
  gas linearised at the reference state (exact in P for an ideal gas at T0; a rough model only).
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace

import numpy as np

from .model import TransportDelegation, make_transport

__all__ = ["LinearConstants", "LINEAR_CONSTANTS", "LinearFluid", "linear_density",
           "linear_pressure"]


@dataclass(frozen=True, kw_only=True)
class LinearConstants:
    """Reference state and moduli of the linear model.

    Attributes
    ----------
    reference_density : float
        rho0 [kg/m^3].
    reference_pressure : float
        P0 [Pa].
    reference_temperature : float
        T0 [K].
    bulk_modulus : float
        K [Pa], isothermal.
    thermal_expansion : float
        beta_T [1/K], volumetric.
    """

    reference_density: float
    reference_pressure: float
    reference_temperature: float
    bulk_modulus: float
    thermal_expansion: float

    def __post_init__(self):
        for key in ("reference_density", "reference_temperature", "bulk_modulus"):
            value = getattr(self, key)
            if not (np.isfinite(value) and value > 0.0):
                raise ValueError(f"{key} must be positive and finite, got {value!r}")


LINEAR_CONSTANTS = {
    "water": LinearConstants(reference_density=998.207, reference_pressure=101325.0,
                             reference_temperature=293.15, bulk_modulus=1.0 / 4.5891e-10,
                             thermal_expansion=2.068e-4),
    "air": LinearConstants(reference_density=1.2046, reference_pressure=101325.0,
                           reference_temperature=293.15, bulk_modulus=101325.0,
                           thermal_expansion=1.0 / 293.15),
}


def linear_density(P, T, constants: LinearConstants):
    """rho = rho0 (1 + (P − P0)/K − beta_T (T − T0)) [kg/m^3]."""
    c = constants
    return c.reference_density * (1.0 + (np.asarray(P, float) - c.reference_pressure)
                                  / c.bulk_modulus
                                  - c.thermal_expansion
                                  * (np.asarray(T, float) - c.reference_temperature))


def linear_pressure(rho, T, constants: LinearConstants):
    """P = P0 + K (rho/rho0 − 1 + beta_T (T − T0)) [Pa]."""
    c = constants
    return c.reference_pressure + c.bulk_modulus * (
        np.asarray(rho, float) / c.reference_density - 1.0
        + c.thermal_expansion * (np.asarray(T, float) - c.reference_temperature))


@dataclass(frozen=True)
class LinearFluid(TransportDelegation):
    """Linear-compressibility fluid; see the module docstring."""

    fluid: str
    constants: LinearConstants
    transport: object = field(default=None)
    name: str = "linear"

    def __post_init__(self):
        if self.transport is None:
            object.__setattr__(self, "transport", make_transport(self.fluid))

    @classmethod
    def for_fluid(cls, fluid: str, *, transport="constant", **constants):
        """Built-in constants of ``fluid`` with any LinearConstants field overridden."""
        return cls(fluid, replace(LINEAR_CONSTANTS[fluid], **constants),
                   make_transport(fluid, transport))

    def density(self, P, T) -> np.ndarray:
        """rho [kg/m^3] at P [Pa], T [K]."""
        return linear_density(P, T, self.constants)

    def pressure(self, rho, T) -> np.ndarray:
        """P [Pa] at rho [kg/m^3], T [K]."""
        return linear_pressure(rho, T, self.constants)

    def dpressure_ddensity(self, rho, T) -> np.ndarray:
        """(dP/drho)_T = K / rho0 [Pa m^3/kg], broadcast to rho and T."""
        shape = np.broadcast(np.asarray(rho), np.asarray(T)).shape
        return np.full(shape, self.constants.bulk_modulus / self.constants.reference_density)
