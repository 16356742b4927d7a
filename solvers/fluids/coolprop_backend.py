"""CoolProp backend: HEOS (IAPWS-95 water, Lemmon et al. 2000 pseudo-pure air); tables optional.

- ``density(P, T)``: ``PropsSI("Dmass", "P", P, "T", T, fluid)`` on whole arrays (the loop over
  points runs in C++). With ``tabular=True`` (= "ttse") or ``tabular="bicubic"`` the inverse
  (P, T) -> rho is read from CoolProp's ``TTSE&HEOS`` / ``BICUBIC&HEOS`` tables through one
  ``AbstractState`` (a Python loop, ~0.6 us per point vs ~20 us for a HEOS water flash).
  The first use of a table builds it (~10 s per fluid) and CoolProp caches it in ~/.CoolProp.
  Measured vs HEOS on 20 000 random states, 0.1–70 MPa, water 273–373 K, air 250–400 K
  (benchmarks/bench_fluids.py): water TTSE max 3.0e-5 (median 4e-7), BICUBIC max 1.8e-2
  (median 8e-8; 3.2e-2 in a 50 000-state probe); air TTSE 1.8e-4, BICUBIC 6e-6. BICUBIC's
  water outliers sit in a pocket near 0.14 MPa, 370–373 K, where table cells straddle the
  saturation curve and the (P, T) inversion lands on the wrong side (a known limitation:
  CoolProp issues #629, #1301, #2247), so ``tabular=True`` means TTSE.
- ``pressure(rho, T)`` and ``dpressure_ddensity(rho, T)`` always use HEOS: the Helmholtz energy
  is explicit in (rho, T), so they are exact and cheap, while the tables invert poorly there
  (TTSE's (rho, T) input is off by ~1e5 Pa in compressed liquid water).

States CoolProp refuses (e.g. water below its melting line, T < 273.153 K at 0.1 MPa) give NaN.
Units: P [Pa], T [K], rho [kg/m^3].
"""

from __future__ import annotations

import numpy as np

from .model import COOLPROP_NAMES, TransportDelegation, make_transport

__all__ = ["CoolPropFluid", "TABULAR_BACKENDS"]

TABULAR_BACKENDS = {"bicubic": "BICUBIC&HEOS", "ttse": "TTSE&HEOS"}


def _props(output: str, name1: str, value1, name2: str, value2, fluid: str) -> np.ndarray:
    """PropsSI on broadcast arrays; CoolProp's +-inf for failed points becomes NaN."""
    from CoolProp.CoolProp import PropsSI

    a, b = np.broadcast_arrays(np.asarray(value1, float), np.asarray(value2, float))
    if a.size == 0:
        return np.empty(a.shape)
    out = np.asarray(PropsSI(output, name1, a.ravel(), name2, b.ravel(), fluid), float)
    out = out.reshape(a.shape)
    out[~np.isfinite(out)] = np.nan
    return out


class CoolPropFluid(TransportDelegation):
    """Fluid properties from CoolProp; ``fluid`` is "water" or "air".

    Parameters
    ----------
    fluid : str
    tabular : bool or str
        False: HEOS everywhere. True or "ttse": TTSE&HEOS tables for density(P, T);
        "bicubic": BICUBIC&HEOS tables (smoother, but see the module docstring).
    transport : "constant", "coolprop" or a transport object (see ``model.make_transport``).
    """

    name = "coolprop"

    def __init__(self, fluid: str, *, tabular: bool | str = False, transport="constant"):
        self.fluid = fluid
        self.coolprop_name = COOLPROP_NAMES[fluid]
        if tabular is True:
            tabular = "ttse"
        if tabular not in (False, *TABULAR_BACKENDS):
            raise ValueError(f"tabular must be False, True, 'bicubic' or 'ttse', got {tabular!r}")
        self.tabular = tabular
        self.transport = make_transport(fluid, transport)
        self._state = None

    def __repr__(self) -> str:
        return f"CoolPropFluid({self.fluid!r}, tabular={self.tabular!r})"

    def _tabular_state(self):
        """The AbstractState over the tables, built on first use (not at construction)."""
        if self._state is None:
            from CoolProp.CoolProp import AbstractState

            self._state = AbstractState(TABULAR_BACKENDS[self.tabular], self.coolprop_name)
        return self._state

    def density(self, P, T) -> np.ndarray:
        """rho [kg/m^3] at P [Pa], T [K] (IAPWS-95 / Lemmon 2000, or their tables)."""
        if not self.tabular:
            return _props("Dmass", "P", P, "T", T, self.coolprop_name)
        import CoolProp

        state = self._tabular_state()
        P_b, T_b = np.broadcast_arrays(np.asarray(P, float), np.asarray(T, float))
        out = np.empty(P_b.size)
        update, inputs = state.update, CoolProp.PT_INPUTS
        for i, (p, t) in enumerate(zip(P_b.ravel().tolist(), T_b.ravel().tolist())):
            try:
                update(inputs, p, t)
                out[i] = state.rhomass()
            except ValueError:
                out[i] = np.nan
        return out.reshape(P_b.shape)

    def pressure(self, rho, T) -> np.ndarray:
        """P [Pa] at rho [kg/m^3], T [K], explicit in the HEOS Helmholtz energy."""
        return _props("P", "Dmass", rho, "T", T, self.coolprop_name)

    def dpressure_ddensity(self, rho, T) -> np.ndarray:
        """(dP/drho)_T [Pa m^3/kg] at rho [kg/m^3], T [K] from HEOS."""
        return _props("d(P)/d(Dmass)|T", "Dmass", rho, "T", T, self.coolprop_name)
