r"""Mass flow rates and the explicit step limit of a pore state (a mixin of :class:`.component.VirtualPoreNetwork`).

:meth:`PoreRates._rates` evaluates, without changing any state, the channel and boundary mass flow
rates of both phases (cubic law single phase, two stratified layers otherwise; densities,
viscosities and the face liquid fraction upwind) and the largest stable explicit step (module
docstring of :mod:`.component`), returned as one :class:`Rates`.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from .channel_flow import cubic_law_conductance
from .network import boundary_face_outflow, net_outflow, pore_capacitance, pressure_step_limit, two_phase_rates


class Rates(NamedTuple):
    """Mass flow rates of a pore state (:meth:`VirtualPoreNetwork._rates`)."""

    liquid_flux: np.ndarray  #: channel fluxes (C,) i -> j [kg/s]
    gas_flux: np.ndarray
    liquid_out: np.ndarray | None  #: net outflow of every pore (V,) [kg/s]; None for an absent phase
    gas_out: np.ndarray | None
    max_dt: float  #: the largest stable explicit step [s]
    liquid_boundary: np.ndarray  #: outflow through every boundary face (G,) [kg/s]
    gas_boundary: np.ndarray
    sound2: tuple  #: (dP/drho)_T of liquid and gas [Pa m^3/kg], for the next split's predictor


class PoreRates:
    """The rates of the current pore state; needs the pore arrays and channels of :class:`.component.VirtualPoreNetwork`."""

    def _rates(self) -> Rates:
        """Channel and boundary mass flow rates of both phases and the pressure-step limit of the
        current state, as :class:`Rates` (no side effect)."""
        P, T = self.pressure, self.temperature
        phases = ("liquid", "gas") if self.phases == "two_phase" else (self.phases,)
        mu = {k: (self.liquid if k == "liquid" else self.gas).dynamic_viscosity(P, T) for k in phases}
        rho = {"liquid": self.liquid_density, "gas": self.gas_density}
        if self.phases == "two_phase":
            flux, out, held_out, s = self._two_phase_flow(mu, rho)
        else:
            flux, out, held_out, s = self._single_phase_flow(phases[0], mu[phases[0]], rho[phases[0]])
        limit, sound2 = self._step_limit(phases, out, s)
        zero, hi = np.zeros(len(self._i)), self._held_vp
        boundary = {k: self._boundary_outflow(held_out.get(k, np.zeros(len(hi))), k) for k in ("liquid", "gas")}
        return Rates(flux.get("liquid", zero), flux.get("gas", zero), out.get("liquid"), out.get("gas"), limit,
                     boundary["liquid"], boundary["gas"], sound2)

    def _two_phase_flow(self, mu, rho):
        """Both phases' channel fluxes (C,), pore net outflows (V,), held-face outflows (H,) [kg/s]
        (dicts by phase) and the pores' stability sums (V,) [m^3/(Pa s)], in one compiled pass
        (:func:`.network.two_phase_rates`, the same formulas as :meth:`_single_phase_flow`)."""
        P, i, j, hi = self.pressure, self._i, self._j, self._held_vp
        held = (hi, self._held_h, self._held_b, self._held_L, self._held_pressure, self._held_alpha,
                self.held_density("liquid"), self.held_density("gas"), self.held_viscosity("liquid"),
                self.held_viscosity("gas"))
        fq, fp, oq, op, s, hq, hp = two_phase_rates(i, j, self._h, self._b, self._L, P, self.liquid_fraction,
                                                    rho["liquid"], rho["gas"], mu["liquid"], mu["gas"], held,
                                                    with_held=True)
        flux, out = {"liquid": fq, "gas": fp}, {"liquid": oq, "gas": op}
        held_out = {"liquid": hq, "gas": hp}
        if len(self._rate_vp):
            for k in ("liquid", "gas"):
                out[k] -= self._boundary_rate(k)
        return flux, out, held_out, s

    def _single_phase_flow(self, k, mu, r):
        """As :meth:`_two_phase_flow` for the one phase ``k`` with viscosity ``mu`` and density ``r``
        (V,): cubic law, density and viscosity upwind (the pore on outflow through a held face, its
        reservoir on inflow); the stability sum takes each channel's larger upwind conductance."""
        P, i, j, hi, n = self.pressure, self._i, self._j, self._held_vp, len(self.volume)
        dp = P[i] - P[j]
        up = dp >= 0.0
        dpb = P[hi] - self._held_pressure  # > 0: out of the pore
        upb = dpb >= 0.0
        k_i = cubic_law_conductance(self._h, self._b, self._L, mu[i])
        k_j = cubic_law_conductance(self._h, self._b, self._L, mu[j])
        kb_i = cubic_law_conductance(self._held_h, self._held_b, self._held_L, mu[hi])
        kb_r = cubic_law_conductance(self._held_h, self._held_b, self._held_L, self.held_viscosity(k))
        g_i, g_j = r[i] * k_i, r[j] * k_j  # mass conductances with i or j upwind [kg/(Pa s)]
        flux = {k: np.where(up, g_i, g_j) * dp}
        g_pore, g_res = r[hi] * kb_i, self.held_density(k) * kb_r
        bflux = np.where(upb, g_pore, g_res) * dpb
        with np.errstate(divide="ignore", invalid="ignore"):
            s_i = np.maximum(g_i, g_j) / r[i]
            s_j = np.maximum(g_i, g_j) / r[j]
            s_b = np.maximum(g_pore, g_res) / r[hi]
        out = {k: net_outflow(n, i, j, flux[k], hi, bflux)}
        if len(self._rate_vp):
            out[k] -= self._boundary_rate(k)
        s = np.bincount(i, weights=s_i, minlength=n) + np.bincount(j, weights=s_j, minlength=n)
        if len(hi):
            s += np.bincount(hi, weights=s_b, minlength=n)
        return flux, out, {k: bflux}, s

    def _step_limit(self, phases, out, s):
        """The largest stable explicit step [s]: the pressure-step limit of the pore capacitances and
        stability sums ``s``, half the time to drain a phase (two-phase) and half the time to collapse
        a pore; and the (dP/drho)_T of both phases (1.0 for an absent one) [Pa m^3/kg]."""
        T, V = self.temperature, self.volume
        c2q = self.liquid.dpressure_ddensity(self.liquid_density, T) if "liquid" in phases else 1.0
        c2p = self.gas.dpressure_ddensity(self.gas_density, T) if "gas" in phases else 1.0
        cap = pore_capacitance(V, self.liquid_fraction, self.liquid_density if "liquid" in phases else 1.0, c2q,
                               self.gas_density if "gas" in phases else 1.0, c2p)
        limit = pressure_step_limit(cap, np.nan_to_num(s))
        if self.phases == "two_phase":  # no phase drained below half in one step
            for k, m in (("liquid", self.liquid_mass), ("gas", self.gas_mass)):
                draining = out[k] > 0.0
                if draining.any():
                    limit = min(limit, 0.5 * float(np.min(m[draining] / out[k][draining])))
        shrinking = self.volume_rate < 0.0
        if shrinking.any():
            limit = min(limit, 0.5 * float(np.min(V[shrinking] / -self.volume_rate[shrinking])))
        return limit, (c2q, c2p)

    def _mass_flow_face_rates(self, phase: str) -> np.ndarray:
        """Inflow [kg/s] of ``phase`` through each mass-flow face: inflow of the face's phase,
        outflow (negative rates) in proportion to the pore's phase masses."""
        vp, value = self._rate_vp, self._rate_value
        if len(vp) == 0:
            return np.zeros(0)
        liquid = self.liquid_mass[vp] if self.liquid_mass is not None else 0.0
        gas = self.gas_mass[vp] if self.gas_mass is not None else 0.0
        own = liquid if phase == "liquid" else gas
        inflow = np.where(value > 0, value * ((self._rate_liquid if phase == "liquid" else ~self._rate_liquid)), 0.0)
        outflow = np.where(value < 0, value * own / np.maximum(liquid + gas, 1e-300), 0.0)
        return inflow + outflow

    def _boundary_rate(self, phase: str) -> np.ndarray:
        """Net inflow (V,) [kg/s] of ``phase`` from the mass-flow faces (:meth:`_mass_flow_face_rates`)."""
        return np.bincount(self._rate_vp, weights=self._mass_flow_face_rates(phase), minlength=len(self.volume))

    def _boundary_outflow(self, held_outflow, phase: str) -> np.ndarray:
        """Outflow of ``phase`` through every boundary face (G,) [kg/s], positive out
        (:func:`.network.boundary_face_outflow`)."""
        return boundary_face_outflow(len(self.mesh.boundary_cell), self._held_faces, held_outflow,
                                     self._rate_faces, -self._mass_flow_face_rates(phase))

    def _current_rates(self):
        """:meth:`_rates` of the current state, computed once per state (max_dt and step share it)."""
        if self._cached_rates is None:
            self._cached_rates = self._rates()
        return self._cached_rates
