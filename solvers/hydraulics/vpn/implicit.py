r"""Single-phase implicit VPN (``hydraulics.vpn_implicit``): backward Euler on the pore pressures.

For each pore i, with the mass conductances :math:`g_f = \rho_{up} k_f` of the channels (cubic
law, upwind density and viscosity of the state at the start of the step, so that the fluxes are
linear in the new pressures) and :math:`g_b` of the pressure-held boundary faces,

.. math::

    R_i(P) = V_i^{n+1} \rho(P_i, T_i) - m_i^n
           + \Delta t \Big[\sum_f g_f (P_i - P_j) + \sum_b g_b (P_i - P_b) - \dot m_{in,i}\Big] = 0 .

Newton on the equation of state: the Jacobian is :math:`J = \mathrm{diag}(V^{n+1}/\partial_\rho P)
+ \Delta t\, \mathcal{L}(g)` with :math:`\mathcal{L}` the weighted graph Laplacian. ``J`` is
factorised (scipy SuperLU, symmetric minimum-degree ordering) once and reused as the Newton matrix over iterations and steps while
the mesh geometry and ``dt`` are unchanged; the residual is always exact, so a stale ``J`` only
slows convergence, and it is refactorised when an iteration fails to halve the residual. Newton
stops when the mass residual is below ``newton_tolerance`` of the pore's mass plus its throughput
in the step (:math:`m_i + \Delta t\, \mathcal{L}_{ii} \max|P|`), or the pressure update below
``newton_tolerance`` of the largest pressure. After
convergence the masses are advanced by the fluxes at the new pressures,
:math:`m^{n+1} = m^n - \Delta t \sum_f M_f`, which conserves the total mass exactly, and the
pressure is recomputed from them by the EOS.

The scheme is unconditionally stable: ``max_dt()`` is ``inf`` and the accuracy is set by the step
the coupler takes.
"""

from __future__ import annotations

import logging

import numpy as np
from scipy import sparse
from scipy.sparse.linalg import splu

from .channel_flow import cubic_law_conductance
from .component import VirtualPoreNetwork

log = logging.getLogger(__name__)


class ImplicitPoreNetwork(VirtualPoreNetwork):
    """Backward-Euler single-phase VPN; construction as :class:`.component.VirtualPoreNetwork`."""

    def __init__(self, options, liquid, gas, phases: str, read_temperature: bool = False, n_particles: int | None = None):
        if phases not in ("liquid", "gas"):
            raise ValueError(f"hydraulics.vpn_implicit is single phase; phases = {phases!r}")
        super().__init__(options, liquid, gas, phases, read_temperature, n_particles)
        self._lu = None
        self._lu_key = None
        self.factorisations = 0
        self.newton_iterations = 0

    @property
    def _model(self):
        return self.liquid if self.phases == "liquid" else self.gas

    def _mass(self):
        return self.liquid_mass if self.phases == "liquid" else self.gas_mass

    def _density(self):
        return self.liquid_density if self.phases == "liquid" else self.gas_density

    def max_dt(self) -> float:
        return np.inf

    def _conductances(self):
        """Mass conductances of channels and held faces [kg/(Pa s)], upwind from the current state."""
        P, T, rho = self.pressure, self.temperature, self._density()
        mu = self._model.dynamic_viscosity(P, T)
        i, j, hb = self._i, self._j, self._held_vp
        up = P[i] >= P[j]
        g = np.where(up, rho[i] * cubic_law_conductance(self._h, self._b, self._L, mu[i]),
                     rho[j] * cubic_law_conductance(self._h, self._b, self._L, mu[j]))
        held_rho = self._held_rho_q if self.phases == "liquid" else self._held_rho_p
        held_mu = self._held_mu_q if self.phases == "liquid" else self._held_mu_p
        out = P[hb] >= self._held_pressure
        gb = np.where(out, rho[hb] * cubic_law_conductance(self._held_h, self._held_b, self._held_L, mu[hb]),
                      held_rho * cubic_law_conductance(self._held_h, self._held_b, self._held_L, held_mu))
        return g, gb

    def _laplacian(self, g, gb):
        n, i, j = len(self.volume), self._i, self._j
        diag = np.bincount(i, g, n) + np.bincount(j, g, n) + np.bincount(self._held_vp, gb, n)
        rows = np.concatenate([i, j, np.arange(n)])
        cols = np.concatenate([j, i, np.arange(n)])
        return sparse.csc_matrix((np.concatenate([-g, -g, diag]), (rows, cols)), shape=(n, n))

    def _inflow(self):
        """Prescribed mass inflow per pore [kg/s] (single phase: all of a mass-flow face's rate)."""
        return np.bincount(self._rate_vp, self._rate_value, len(self.volume)) if len(self._rate_vp) else 0.0

    def step(self, dt: float) -> None:
        if not dt > 0:
            raise ValueError(f"hydraulics: step must be positive, got {dt!r}")
        model, T = self._model, self.temperature
        m_old = self._mass()
        V_new = self.volume + dt * self.volume_rate
        g, gb = self._conductances()
        L = self._laplacian(g, gb)
        source = np.bincount(self._held_vp, gb * self._held_pressure, len(V_new)) + self._inflow()
        key = (dt, id(self.mesh), hash(self._h.tobytes()))  # mesh geometry and step; the rest is left to Newton
        P = self.pressure.copy()
        p_scale = max(float(np.max(np.abs(P))), float(np.max(self._held_pressure, initial=0.0)), 1.0)
        # residual relative to what the pore holds plus what flows through it in the step (the
        # round-off floor of dt L P when dt is large)
        scale = np.maximum(m_old + dt * L.diagonal() * p_scale, 1e-300)

        def residual(P):
            return V_new * model.density(P, T) - m_old + dt * (L @ P - source)

        R = residual(P)
        norm = np.max(np.abs(R) / scale)
        tol = self.options.newton_tolerance
        for iteration in range(self.options.max_newton_iterations):
            if norm <= tol:
                break
            if self._lu is None or self._lu_key != key:
                rho = model.density(P, T)
                J = sparse.diags(V_new / model.dpressure_ddensity(rho, T), format="csc") + dt * L
                # J is symmetric positive definite: a symmetric minimum-degree ordering keeps the fill
                # ~3x below scipy's default COLAMD (solve 2 ms instead of 21 ms at 13,000 pores)
                self._lu = splu(J, permc_spec="MMD_AT_PLUS_A", options={"SymmetricMode": True})
                self._lu_key = key
                self.factorisations += 1
            delta = self._lu.solve(R)
            for _ in range(40):  # damp steps that leave the EOS's domain (P <= 0, e.g. gas from a stale J)
                P_new = P - delta
                if np.all(P_new > 0.0):
                    R_new = residual(P_new)
                    if np.all(np.isfinite(R_new)):
                        break
                delta = 0.5 * delta
                self._lu_key = None
            else:
                raise RuntimeError("hydraulics.vpn_implicit: the Newton update leaves the equation of state's "
                                   "domain (non-positive or non-finite pressures) even damped 40 times; "
                                   "take a smaller step")
            P = P_new
            norm_new = np.max(np.abs(R_new) / scale)
            self.newton_iterations += 1
            if np.max(np.abs(delta)) <= tol * p_scale:  # converged in pressure
                norm = norm_new
                break
            if norm_new > 0.5 * norm:
                self._lu_key = None  # stale Jacobian: refactorise at the new iterate
            R, norm = R_new, norm_new
        else:
            if norm > tol:
                raise RuntimeError(f"hydraulics.vpn_implicit: Newton did not converge in "
                                   f"{self.options.max_newton_iterations} iterations (residual {norm:.3g})")
        # conservative mass update with the fluxes at the new pressures
        flux = g * (P[self._i] - P[self._j])
        out = (np.bincount(self._i, flux, len(V_new)) - np.bincount(self._j, flux, len(V_new))
               + np.bincount(self._held_vp, gb * (P[self._held_vp] - self._held_pressure), len(V_new)) - self._inflow())
        m_new = m_old - dt * out
        if self.phases == "liquid":
            self.liquid_mass = m_new
            self._sum_q += dt * flux
        else:
            self.gas_mass = m_new
            self._sum_p += dt * flux
        self.volume = V_new
        self._sum_t += dt
        self.time += dt
        self._update_state()
