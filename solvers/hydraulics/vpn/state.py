"""Saved state and remeshing of the pore network (a mixin of :class:`.component.VirtualPoreNetwork`).

The state is data only: the pores' masses, volumes and temperatures with what follows from them,
the running flux sums of the published averages, the time and the received volume rates.
"""

from __future__ import annotations

import numpy as np
from scipy.special import expit, logit

from cosim.component import StepFailed

_SUMS = ("_sum_q", "_sum_p", "_sum_bq", "_sum_bp")
_STATE = ("liquid_mass", "gas_mass", "volume", "temperature", "pressure", "liquid_fraction", "liquid_density", "gas_density")
#: the fit of the phase totals stops at this relative residual of each phase's total (Newton converges
#: quadratically; an EOS's density is known to its solver's tolerance, ~1e-12 for CoolProp's): the final
#: scaling to the totals then moves a liquid-only pore's pressure by at most ~1e-11 K_T ~ 0.02 Pa
_FIT_TOLERANCE = 1e-11
_FIT_ITERATIONS = 50


def remapped_phase_masses(liquid, gas, pressure, liquid_fraction, temperature, volume, totals):
    r"""Phase masses of a re-discretised pore space holding the network's old totals, every pore admissible.

    The pores carry the remapped intensive state (P_i, alpha_i, T_i) on their new volumes V_i. Its
    masses :math:`\alpha_i V_i \rho_q(P_i, T_i)` and :math:`(1 - \alpha_i) V_i \rho_p(P_i, T_i)` do
    not sum to the old totals (M_q, M_p) when the new pores' total volume differs from the old
    (the meshes' pore spaces differ by a few percent). Scaling each phase by one factor then puts
    more liquid into a liquid-rich pore than its volume holds at any pressure once
    :math:`\alpha_i M_q / \sum_j m_{q,j} > 1`. Instead, two numbers for the whole network, the
    relative pressure change s and a shift theta of every pore's log-odds of liquid fraction,

    .. math::

        P_i' = s P_i,\qquad \alpha_i' = \mathrm{expit}(\mathrm{logit}(\alpha_i) + \theta),\qquad
        \sum_i \alpha_i' V_i \rho_q(P_i', T_i) = M_q,\quad
        \sum_i (1 - \alpha_i') V_i \rho_p(P_i', T_i) = M_p,

    are solved by Newton on (theta, ln s) from (0, 0) (the Jacobian has the sign pattern
    [[+, +], [-, +]], so it is never singular while a pore holds both phases). Every pore then sits
    at a state of its EOS (alpha' in [0, 1], single-phase pores stay single-phase), the volume change
    shows as one relative pressure change of every pore (the sealed pore space's response), and each
    phase is scaled at the end by a factor 1 + O(1e-11) to its total to round-off.

    ``liquid``, ``gas``: the phases' equations of state; ``pressure`` [Pa], ``liquid_fraction`` [-],
    ``temperature`` [K], ``volume`` [m^3]: (V,) arrays; ``totals``: (M_q, M_p) [kg]. Returns the
    liquid and gas masses (V,) [kg] and s. ValueError (one line) if no such state is found.
    """
    P, T, V = (np.asarray(a, dtype=np.float64) for a in (pressure, temperature, volume))
    alpha = np.clip(np.asarray(liquid_fraction, dtype=np.float64), 0.0, 1.0)
    M = np.array(totals, dtype=np.float64)
    has_q, has_p = alpha > 0.0, alpha < 1.0
    with np.errstate(divide="ignore"):
        odds = logit(alpha)  # +-inf for single-phase pores: they stay single-phase

    def masses(theta, u):
        """The phase masses (2, V), their derivatives by ln s and by theta, at (theta, u = ln s)."""
        a = expit(odds + theta)
        Pn = np.exp(u) * P
        m, dm_du, dm_dtheta = np.zeros((3, 2, len(V)))
        for k, (model, mask, share, sign) in enumerate(((liquid, has_q, a, 1.0), (gas, has_p, 1.0 - a, -1.0))):
            rho = model.density(Pn[mask], T[mask])
            m[k, mask] = share[mask] * V[mask] * rho
            # d rho / d ln P = P / (dP/drho)_T; d alpha / d theta = alpha (1 - alpha)
            dm_du[k, mask] = share[mask] * V[mask] * Pn[mask] / model.dpressure_ddensity(rho, T[mask])
            dm_dtheta[k, mask] = sign * a[mask] * (1.0 - a[mask]) * V[mask] * rho
        return m, dm_du, dm_dtheta

    x = np.zeros(2)  # theta, ln s
    for _ in range(_FIT_ITERATIONS):
        m, dm_du, dm_dtheta = masses(*x)
        total = m.sum(axis=1)
        r = total / M - 1.0
        if not np.all(np.isfinite(r)):
            break
        if np.all(np.abs(r) <= _FIT_TOLERANCE):
            m *= (M / total)[:, None]
            return m[0], m[1], float(np.exp(x[1]))
        J = np.column_stack([dm_dtheta.sum(axis=1), dm_du.sum(axis=1)]) / M[:, None]
        try:
            step = np.linalg.solve(J, -r)
        except np.linalg.LinAlgError:
            break
        x = x + np.clip(step, -2.0, 2.0)  # a factor e^2 in P or in the odds per iteration at most
    raise ValueError("no common pressure change and liquid-fraction shift of the remapped pores holds the old phase "
                     f"masses (liquid {M[0]:.6g} kg, gas {M[1]:.6g} kg) in the new pore volume {V.sum():.6g} m^3")


class PoreState:
    """``save_state``, ``restore_state``, ``on_remesh`` and the phase totals."""

    def save_state(self) -> object:
        """The pores' state, the running flux sums (the published averages) and the time: arrays and scalars."""
        state = {k: (None if getattr(self, k) is None else np.copy(getattr(self, k))) for k in _STATE}
        state.update({k: np.copy(getattr(self, k)) for k in _SUMS})
        # (whether a receive has come since the last step is exchange bookkeeping, not state: a
        # restored network continues its saved sums until the next receive)
        return state | {"sum_time": self._sum_t, "time": self.time, "volume_rate": np.copy(self.volume_rate),
                        "temperature_read": bool(self._temperature_read)}

    def restore_state(self, state) -> None:
        for k in _STATE:
            setattr(self, k, None if state[k] is None else np.copy(state[k]))
        for k in _SUMS:
            setattr(self, k, np.copy(state[k]))
        self._sum_t, self._reset_pending = state["sum_time"], False
        self.volume_rate = np.copy(state["volume_rate"])
        self._temperature_read = state["temperature_read"]
        self.time = state["time"]
        self._cached_rates = None
        self._promised = None

    def on_remesh(self, remap) -> None:
        """Move the pore fluid to the new mesh, keeping each phase's total mass exactly.

        The sampled overlap of :class:`cosim.mesh.Remap` is too noisy for liquid masses pore by pore
        (on a packing mesh, remapped densities spread over 0.03–22x the true one, i.e. GPa
        pressures); so the intensive state (P, alpha, T) is remapped as overlap means and the phase
        masses are rebuilt from the EOS on the new volumes. With two phases the totals are then
        restored by one relative pressure change and one shift of the liquid fractions' log-odds
        common to all pores (:func:`remapped_phase_masses`), so that every pore stays at a state of
        its EOS; a single phase is scaled by one factor (its density, and so its pressure, changes
        uniformly). A change of the total fluid volume by the re-discretisation thus shows as a
        uniform pressure change, as in a sealed pore space. A state that cannot be fitted raises
        :class:`cosim.component.StepFailed` (an adaptive coupler retries the step).
        """
        old_totals = self.total_masses()
        P = remap.vp_intensive(self.pressure)
        alpha = np.clip(remap.vp_intensive(self.liquid_fraction), 0.0, 1.0)
        temperature = remap.vp_intensive(self.temperature)
        new = remap.new_mesh
        self._bind(new)
        self.temperature = temperature
        self.volume = new.volumes[new.fluid_cells].astype(np.float64).copy()
        self.volume_rate = np.zeros(new.n_vp)
        self.liquid_mass = self.gas_mass = None
        two_phase = self.phases not in ("liquid", "gas") and min(old_totals) > 0 and np.any((alpha > 0) & (alpha < 1))
        try:
            if two_phase:
                self.liquid_mass, self.gas_mass, s = remapped_phase_masses(
                    self.liquid, self.gas, P, alpha, temperature, self.volume, old_totals)
                self.pressure = s * P  # the split's start
                self._update_state()
            else:
                self.impose(pressure=P, liquid_fraction=alpha)
                for name, total in zip(("liquid_mass", "gas_mass"), old_totals):
                    mass = getattr(self, name)
                    if mass.sum() > 0:
                        setattr(self, name, mass * (total / mass.sum()))
                self._update_state()
        except (ValueError, RuntimeError, FloatingPointError) as err:
            raise StepFailed(f"hydraulics: the pore fluid cannot be moved to the new mesh: {err}") from None
        self._promised = None

    def total_masses(self) -> tuple[float, float]:
        """Total liquid and gas mass in the pores [kg]."""
        return float(self.liquid_mass.sum()), float(self.gas_mass.sum())
