r"""The derivatives of an equation of state that set pore pressures in coupled scenes.

For a fluid model (:class:`solvers.fluids.model.FluidModel`) at P [Pa], T [K]:

* density :math:`\rho(P, T)` [kg/m^3];
* isothermal bulk modulus :math:`K_T = \rho\,(\partial P/\partial \rho)_T` [Pa] (a pore's
  stiffness: :math:`dP = K_T\, d\rho/\rho`);
* thermal pressure coefficient :math:`(\partial P/\partial T)_\rho` [Pa/K], by the central
  difference :math:`[P(\rho, T + \delta) - P(\rho, T - \delta)] / 2\delta` of the model's own
  explicit pressure (error :math:`\delta^2 \partial^3_T P / 6`, below 1e-8 relative at
  :math:`\delta` = 1e-3 K): what a rigid sealed pore gains per kelvin.
"""

from __future__ import annotations

import numpy as np

__all__ = ["eos_derivatives", "coolprop_reference_derivatives", "thermal_pressure_coefficient"]


def thermal_pressure_coefficient(model, rho, T, delta_T: float = 1e-3):
    """(dP/dT) at constant density ``rho`` [kg/m^3] and ``T`` [K], in Pa/K (central difference of
    the model's explicit pressure, module docstring)."""
    rho, T = np.broadcast_arrays(np.asarray(rho, float), np.asarray(T, float))
    return (model.pressure(rho, T + delta_T) - model.pressure(rho, T - delta_T)) / (2.0 * delta_T)


def eos_derivatives(model, P, T, delta_T: float = 1e-3):
    """``(rho, bulk_modulus, dP_dT_at_constant_density)`` of ``model`` at ``P`` [Pa], ``T`` [K]
    (arrays broadcast), in kg/m^3, Pa, Pa/K (module docstring)."""
    P, T = np.broadcast_arrays(np.asarray(P, float), np.asarray(T, float))
    rho = model.density(P, T)
    bulk = rho * model.dpressure_ddensity(rho, T)
    return rho, bulk, thermal_pressure_coefficient(model, rho, T, delta_T)


def coolprop_reference_derivatives(P, T, fluid: str = "Water"):
    """The same three from CoolProp's HEOS (IAPWS-95 for water, on its liquid root), its analytic derivatives."""
    import CoolProp.CoolProp as CP

    P, T = np.broadcast_arrays(np.asarray(P, float), np.asarray(T, float))
    out = np.empty((3,) + P.shape)
    for idx in np.ndindex(P.shape):
        state = CP.AbstractState("HEOS", fluid)
        if fluid.lower() == "water":
            state.specify_phase(CP.iphase_liquid)  # the liquid root (metastable just above boiling)
        state.update(CP.PT_INPUTS, float(P[idx]), float(T[idx]))
        rho = state.rhomass()
        out[(0,) + idx] = rho
        out[(1,) + idx] = rho * state.first_partial_deriv(CP.iP, CP.iDmass, CP.iT)
        out[(2,) + idx] = state.first_partial_deriv(CP.iP, CP.iT, CP.iDmass)
    return out[0], out[1], out[2]
