"""The fluid-model interface and the transport properties shared by all backends.

A fluid model answers, for arrays of states (broadcast like numpy ufuncs):

- ``density(P, T)``                 rho [kg/m^3] from pressure P [Pa] and temperature T [K]
- ``pressure(rho, T)``              P [Pa] from density and temperature (inverse of the above)
- ``dpressure_ddensity(rho, T)``    (dP/drho)_T [Pa m^3/kg] = 1 / (rho * kappa_T)
- ``dynamic_viscosity(P, T)``       mu [Pa s]
- ``thermal_conductivity(P, T)``    lambda [W/(m K)]
- ``isobaric_heat_capacity(P, T)``  c_p [J/(kg K)]

Backends differ only in the first three (the equation of state); the transport properties come
from a transport object, constant by default (as in the paper, §3: "other fluid properties were
independent of temperature") or CoolProp's correlations on request.

Default constant values, evaluated with CoolProp 8 at 293.15 K and 0.101325 MPa and rounded:

=========  ==============  ===================  =====================  ============================
fluid      mu [Pa s]       lambda [W/(m K)]     c_p [J/(kg K)]         source
=========  ==============  ===================  =====================  ============================
water      1.0016e-3       0.598                4184                   IAPWS 2008 viscosity, IAPWS
                                                                       2011 conductivity, IAPWS-95
air        1.82e-5         0.0259               1006                   Lemmon & Jacobsen (2004)
                                                                       transport, Lemmon et al.
                                                                       (2000) EOS
=========  ==============  ===================  =====================  ============================
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol, runtime_checkable

import numpy as np

__all__ = [
    "FluidModel",
    "ConstantTransport",
    "CoolPropTransport",
    "DEFAULT_TRANSPORT",
    "CANONICAL_FLUIDS",
    "COOLPROP_NAMES",
    "make_transport",
]

#: The fluids every backend knows, and their CoolProp names.
CANONICAL_FLUIDS = ("water", "air")
COOLPROP_NAMES = {"water": "Water", "air": "Air"}


@runtime_checkable
class FluidModel(Protocol):
    """What every fluid backend provides (all inputs array-like, SI units, broadcasting)."""

    name: str    # backend name, e.g. "peng_robinson"
    fluid: str   # "water" or "air"

    def density(self, P, T) -> np.ndarray: ...
    def pressure(self, rho, T) -> np.ndarray: ...
    def dpressure_ddensity(self, rho, T) -> np.ndarray: ...
    def dynamic_viscosity(self, P, T) -> np.ndarray: ...
    def thermal_conductivity(self, P, T) -> np.ndarray: ...
    def isobaric_heat_capacity(self, P, T) -> np.ndarray: ...


@dataclass(frozen=True, kw_only=True)
class ConstantTransport:
    """Transport and caloric properties independent of state.

    Attributes
    ----------
    dynamic_viscosity : float
        mu [Pa s].
    thermal_conductivity : float
        lambda [W/(m K)].
    isobaric_heat_capacity : float
        c_p [J/(kg K)].
    """

    dynamic_viscosity: float
    thermal_conductivity: float
    isobaric_heat_capacity: float

    def __post_init__(self):
        for key in ("dynamic_viscosity", "thermal_conductivity", "isobaric_heat_capacity"):
            value = getattr(self, key)
            if not (np.isfinite(value) and value > 0.0):
                raise ValueError(f"{key} must be a positive finite number, got {value!r}")

    def viscosity_at(self, P, T) -> np.ndarray:
        """mu [Pa s], broadcast to the shape of P and T."""
        return np.full(np.broadcast(np.asarray(P), np.asarray(T)).shape, self.dynamic_viscosity)

    def conductivity_at(self, P, T) -> np.ndarray:
        """lambda [W/(m K)], broadcast to the shape of P and T."""
        return np.full(np.broadcast(np.asarray(P), np.asarray(T)).shape, self.thermal_conductivity)

    def heat_capacity_at(self, P, T) -> np.ndarray:
        """c_p [J/(kg K)], broadcast to the shape of P and T."""
        return np.full(np.broadcast(np.asarray(P), np.asarray(T)).shape,
                       self.isobaric_heat_capacity)


DEFAULT_TRANSPORT = {
    "water": ConstantTransport(dynamic_viscosity=1.0016e-3, thermal_conductivity=0.598,
                               isobaric_heat_capacity=4184.0),
    "air": ConstantTransport(dynamic_viscosity=1.82e-5, thermal_conductivity=0.0259,
                             isobaric_heat_capacity=1006.0),
}


@dataclass(frozen=True)
class CoolPropTransport:
    """State-dependent mu, lambda, c_p from CoolProp's HEOS backend and transport correlations.

    Evaluated with ``CoolProp.CoolProp.PropsSI`` on arrays (the loop runs in C++).
    ``coolprop_name`` is CoolProp's fluid string, e.g. ``"Water"``.
    """

    coolprop_name: str

    def _props(self, key: str, P, T) -> np.ndarray:
        from CoolProp.CoolProp import PropsSI

        P_b, T_b = np.broadcast_arrays(np.asarray(P, float), np.asarray(T, float))
        out = PropsSI(key, "P", P_b.ravel(), "T", T_b.ravel(), self.coolprop_name)
        return np.asarray(out, float).reshape(P_b.shape)

    def viscosity_at(self, P, T) -> np.ndarray:
        return self._props("V", P, T)

    def conductivity_at(self, P, T) -> np.ndarray:
        return self._props("L", P, T)

    def heat_capacity_at(self, P, T) -> np.ndarray:
        return self._props("Cpmass", P, T)


def make_transport(fluid: str, transport="constant"):
    """The transport object for ``fluid``: "constant" (the table above), "coolprop", a ready
    ``ConstantTransport`` / ``CoolPropTransport`` instance, or a dict of the three constants."""
    if isinstance(transport, (ConstantTransport, CoolPropTransport)):
        return transport
    if isinstance(transport, dict):  # a scene's table of the three constants
        try:
            return ConstantTransport(**transport)
        except TypeError as error:
            raise ValueError(f"transport = {transport}: {error}; give dynamic_viscosity [Pa s], "
                             "thermal_conductivity [W/(m K)] and isobaric_heat_capacity [J/(kg K)]") from None
    if transport == "constant":
        return DEFAULT_TRANSPORT[fluid]
    if transport == "coolprop":
        return CoolPropTransport(COOLPROP_NAMES[fluid])
    raise ValueError(f"unknown transport {transport!r}; allowed: 'constant', 'coolprop', "
                     "or a ConstantTransport instance")


class TransportDelegation:
    """Gives a backend the three transport methods of ``FluidModel`` from ``self.transport``."""

    transport: ConstantTransport | CoolPropTransport

    def dynamic_viscosity(self, P, T) -> np.ndarray:
        """Dynamic viscosity mu [Pa s] at P [Pa], T [K]."""
        return self.transport.viscosity_at(P, T)

    def thermal_conductivity(self, P, T) -> np.ndarray:
        """Thermal conductivity lambda [W/(m K)] at P [Pa], T [K]."""
        return self.transport.conductivity_at(P, T)

    def isobaric_heat_capacity(self, P, T) -> np.ndarray:
        """Isobaric specific heat capacity c_p [J/(kg K)] at P [Pa], T [K]."""
        return self.transport.heat_capacity_at(P, T)
