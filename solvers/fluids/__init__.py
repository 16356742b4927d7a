"""Fluid property backends (equations of state + transport) and the two-phase pore split.

>>> from solvers.fluids import fluid_model, split_two_phase
>>> water = fluid_model("peng_robinson", "water")        # PR 1976 + Péneloux (SRK form)
>>> air = fluid_model("peng_robinson", "air")
>>> water.density(1e6, 293.15)                           # kg/m^3

Backends: "peng_robinson", "coolprop" (HEOS, ``tabular=True`` for TTSE tables), "thermo"
(thermo's PR, a slow cross-check), "linear". Fluids: "water", "air". Every model has
density(P, T), pressure(rho, T), dpressure_ddensity(rho, T), dynamic_viscosity(P, T),
thermal_conductivity(P, T), isobaric_heat_capacity(P, T) on numpy arrays, SI units; transport
is constant unless ``transport="coolprop"``.
"""

from __future__ import annotations

from .model import CANONICAL_FLUIDS, ConstantTransport, CoolPropTransport, FluidModel
from .two_phase import split_two_phase

__all__ = ["fluid_model", "split_two_phase", "FluidModel", "ConstantTransport",
           "CoolPropTransport", "BACKENDS", "FLUIDS"]

BACKENDS = ("peng_robinson", "coolprop", "thermo", "linear")
FLUIDS = CANONICAL_FLUIDS


def fluid_model(backend: str, fluid: str, **params) -> FluidModel:
    """The fluid model ``backend`` for ``fluid``.

    ``params`` go to the backend: for "peng_robinson" and "thermo" any PengRobinsonConstants
    field (critical_temperature [K], critical_pressure [Pa], acentric_factor, molar_mass
    [kg/mol], volume_shift [m^3/mol], peneloux = "srk" | "pr" | "none"), and for
    "peng_robinson" also root = "stable" | "liquid" | "vapour"; for "coolprop" tabular = False |
    True (= "ttse") | "bicubic"; for "linear" any LinearConstants field. All take
    transport = "constant" (default) | "coolprop" | a ConstantTransport.
    """
    if backend not in BACKENDS:
        raise ValueError(f"unknown fluid backend {backend!r}; allowed: {', '.join(BACKENDS)}")
    if fluid not in FLUIDS:
        raise ValueError(f"unknown fluid {fluid!r}; allowed: {', '.join(FLUIDS)}")
    try:
        if backend == "peng_robinson":
            from .peng_robinson import PengRobinsonFluid

            return PengRobinsonFluid.for_fluid(fluid, **params)
        if backend == "coolprop":
            from .coolprop_backend import CoolPropFluid

            return CoolPropFluid(fluid, **params)
        if backend == "thermo":
            from .thermo_backend import ThermoPengRobinsonFluid

            return ThermoPengRobinsonFluid(fluid, **params)
        from .linear import LinearFluid

        return LinearFluid.for_fluid(fluid, **params)
    except TypeError as error:            # an unknown keyword: say which backend refused it
        raise ValueError(f"fluid backend {backend!r}: {error}") from None
