"""Cross-check backend: the ``thermo`` package's Peng–Robinson (thermo.eos.PRTranslated).

Same constants and Péneloux shift as ``peng_robinson`` (thermo's translation c has the same
sign convention, v = v_PR − c), solved by thermo point by point in a Python loop: slow, exact
to round-off against our closed form, and independent of it. At three real roots thermo's
``more_stable_phase`` (lowest Gibbs energy) picks the root. Units: P [Pa], T [K], rho [kg/m^3].
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np

from .model import TransportDelegation, make_transport
from .peng_robinson import PENG_ROBINSON_CONSTANTS, PengRobinsonConstants

__all__ = ["ThermoPengRobinsonFluid"]


class ThermoPengRobinsonFluid(TransportDelegation):
    """PR + Péneloux via thermo; ``constants`` overrides as in ``PengRobinsonFluid.for_fluid``."""

    name = "thermo"

    def __init__(self, fluid: str, *, transport="constant", **constants):
        self.fluid = fluid
        self.constants: PengRobinsonConstants = replace(PENG_ROBINSON_CONSTANTS[fluid],
                                                        **constants)
        self.transport = make_transport(fluid, transport)

    def __repr__(self) -> str:
        return f"ThermoPengRobinsonFluid({self.fluid!r}, {self.constants!r})"

    def _eos(self, **state):
        from thermo.eos import PRTranslated

        c = self.constants
        return PRTranslated(Tc=c.critical_temperature, Pc=c.critical_pressure,
                            omega=c.acentric_factor, c=c.shift, **state)

    @staticmethod
    def _stable_phase(eos) -> str:
        return eos.more_stable_phase if eos.phase == "l/g" else eos.phase

    def _map(self, function, x, y) -> np.ndarray:
        x_b, y_b = np.broadcast_arrays(np.asarray(x, float), np.asarray(y, float))
        out = np.array([function(a, b) for a, b in zip(x_b.ravel(), y_b.ravel())], float)
        return out.reshape(x_b.shape)

    def density(self, P, T) -> np.ndarray:
        """rho = M / V [kg/m^3], V of the most stable root."""
        M = self.constants.molar_mass

        def one(p, t):
            eos = self._eos(T=t, P=p)
            return M / (eos.V_l if self._stable_phase(eos) == "l" else eos.V_g)

        return self._map(one, P, T)

    def pressure(self, rho, T) -> np.ndarray:
        """P [Pa] at rho [kg/m^3], T [K]."""
        M = self.constants.molar_mass
        return self._map(lambda r, t: self._eos(T=t, V=M / r).P, rho, T)

    def dpressure_ddensity(self, rho, T) -> np.ndarray:
        """(dP/drho)_T = −(M / rho^2) (dP/dV)_T [Pa m^3/kg]."""
        M = self.constants.molar_mass

        def one(r, t):
            eos = self._eos(T=t, V=M / r)
            dP_dV = eos.dP_dV_l if hasattr(eos, "dP_dV_l") else eos.dP_dV_g
            return -dP_dV * M / (r * r)

        return self._map(one, rho, T)
