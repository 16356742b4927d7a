r"""The virtual pore network as a component of the contract in :mod:`cosim.component` (``hydraulics.vpn``).

State per virtual pore i (a fluid cell of the shared mesh): liquid mass :math:`m_q`, gas mass
:math:`m_p` [kg], volume :math:`V` [m^3] and temperature T [K]; pressure P, liquid fraction
:math:`\alpha` and phase densities follow from the masses by the equations of state at one
pressure (:func:`solvers.fluids.split_two_phase`; closed form for a single phase).

One explicit step (the paper's eq. 3, for each phase k):

.. math:: m_{k,i}^{n+1} = m_{k,i}^n - \Delta t \sum_f M_{k,f}^n,\qquad
          V_i^{n+1} = V_i^n + \Delta t\, \dot V_i

with :math:`M_{k,f}` the channel mass flow rates of :mod:`.channel_flow` (cubic law single phase,
two stratified layers otherwise; densities, viscosities and the face liquid fraction taken
upwind) and :math:`\dot V` from ``cell.volume_rate``. Masses change only by fluxes that leave one
pore and enter another, so each phase's total is conserved to round-off in a closed network.

Time step: :meth:`VirtualPoreNetwork.max_dt` is the smallest of the limit of the linearised
pressure equation (:func:`.network.pressure_step_limit`, with each channel's conductance the
larger of its two possible upwind choices, so that the limit holds whichever way the flow turns),
half the time to drain a phase from a pore at the current rate (two-phase only) and half the
time to collapse a pore at its volume rate. ``step(dt)`` refuses ``dt`` above the last reported
``max_dt`` with :class:`cosim.component.StepTooLargeError`; inside an accepted step, if the state
has stiffened since (e.g. gas compressed), it takes as many sub-steps as the current limit needs
(counted in ``internal_substeps``), so no step beyond the stability limit is ever taken.

Published fluxes -- ``channel.*`` (face channels), ``contact_channel.*`` (the contact channels of
:mod:`cosim.mesh.contacts`, with their ``aperture``) and ``boundary.*`` (per boundary face,
positive out of the specimen, 0 on solid and impervious faces) -- are averages over the steps
since the last receive (the mass actually moved, for the thermal advection; their sum over the
boundary times the time stepped is the network's loss of mass); before any step, those of the
current state. ``publish`` changes nothing (it may be called any number of times); the averages
start again at the first step after a receive. A step that cannot be taken (a non-finite state)
raises :class:`cosim.component.StepFailed` with the state unchanged.
"""

from __future__ import annotations

import hashlib
import logging
from typing import NamedTuple

import numpy as np

from cosim.component import StepFailed, StepTooLargeError
from cosim.wiring import SwitchedReads
from solvers.fluids import split_two_phase

from .channel_flow import cubic_law_conductance
from .channels import network_channels
from .network import (boundary_arrays, boundary_face_outflow, boundary_half_channels, interface_faces, net_outflow,
                      particle_fluid_forces, pore_capacitance, pressure_step_limit, two_phase_rates)

log = logging.getLogger(__name__)

WRITES = frozenset({
    "vp.pressure", "vp.liquid_fraction", "vp.liquid_density", "vp.gas_density",
    "channel.mass_flux", "channel.liquid_mass_flux", "channel.gas_mass_flux", "particle.fluid_force",
    "contact_channel.mass_flux", "contact_channel.liquid_mass_flux", "contact_channel.gas_mass_flux",
    "contact_channel.aperture", "boundary.mass_flux", "boundary.liquid_mass_flux", "boundary.gas_mass_flux",
})
_SUMS = ("_sum_q", "_sum_p", "_sum_bq", "_sum_bp")
_STATE = ("liquid_mass", "gas_mass", "volume", "temperature", "pressure", "liquid_fraction", "liquid_density", "gas_density")


class VirtualPoreNetwork(SwitchedReads):
    """Explicit two-phase (or single-phase) VPN; see the module docstring.

    ``options``: a validated :class:`.options.VpnOptions`; ``liquid``, ``gas``: fluid models
    (:func:`solvers.fluids.fluid_model`); ``phases``: "liquid", "gas" or "two_phase" (resolved);
    ``read_temperature``: take pore temperatures from ``cell.temperature``; ``n_particles``:
    rows of ``particle.fluid_force`` if the store has no particle size yet.
    """

    name = "hydraulics"

    def __init__(self, options, liquid, gas, phases: str, read_temperature: bool = False, n_particles: int | None = None,
                 reference=None):
        self.options = options
        #: the stress-free packing (centres (P, 3), radii (P,)) the contact openings are measured
        #: against; None: the mesh's spheres when the network is first built
        self._reference = None if reference is None else (np.array(reference[0], float), np.array(reference[1], float))
        self.liquid, self.gas = liquid, gas
        self.phases = phases
        # pore temperatures from cell.temperature: when the coupler finds a writer, unless set (cosim.wiring)
        self._set_switches({"read_temperature": (read_temperature, ("cell.temperature",))}, always={"cell.volume_rate"})
        self.writes = WRITES
        self._n_particles = n_particles
        self.reference_pressure = options.initial_pressure if options.reference_pressure is None else options.reference_pressure
        self.time = 0.0
        self.internal_substeps = 0
        self.mesh = None
        self._promised = None
        self._cached_rates = None

    # --- set-up ---------------------------------------------------------------------------------

    def initialize(self, mesh, fields) -> None:
        """Build the network on ``mesh``, fill the pores with the initial state, publish it."""
        for entity, n in mesh.entity_sizes().items():
            fields.set_size(entity, n)
        if fields.size("particle") is None:
            fields.set_size("particle", self._n_particles if self._n_particles is not None else int(mesh.cell_particle.max(initial=-1)) + 1)
        self._bind(mesh)
        o = self.options
        n = mesh.n_vp
        self.volume = mesh.volumes[mesh.fluid_cells].astype(np.float64).copy()
        self.temperature = np.full(n, o.initial_temperature)
        #: whether the pores' temperatures have come from ``cell.temperature`` yet (the initial state
        #: is then set at those temperatures: at the first receive if the field was not there yet)
        self._temperature_read = False
        if self.read_temperature and "cell.temperature" in fields:
            self.temperature = np.array(fields["cell.temperature"][mesh.fluid_cells], dtype=np.float64)
            self._temperature_read = True
        self.volume_rate = np.zeros(n)
        self.impose(pressure=o.initial_pressure, liquid_fraction=o.initial_liquid_fraction)
        self.publish(fields)

    def _bind(self, mesh) -> None:
        """Topology-dependent arrays: channels, boundary half-channels, interface faces."""
        self.mesh = mesh
        if self._reference is None and mesh.sphere_centres is not None:
            self._reference = (mesh.sphere_centres.copy(), mesh.sphere_radii.copy())
        channels = network_channels(mesh, self.options, self._reference)
        self._i, self._j = channels.i, channels.j
        self._faces = interface_faces(mesh)
        b = boundary_arrays(mesh, self.options, self.phases)
        self._held_faces, self._held_pressure = b["held_faces"], b["held_pressure"]
        self._held_alpha, self._held_temperature = b["held_liquid_fraction"], b["held_temperature"]
        self._rate_vp, self._rate_value, self._rate_liquid = b["rate_vp"], b["rate_value"], b["rate_liquid"]
        self._rate_faces = b["rate_faces"]
        P, T = self._held_pressure, self._held_temperature
        self._held_rho_q = self.liquid.density(P, T) if self.phases != "gas" else np.zeros(len(P))
        self._held_rho_p = self.gas.density(P, T) if self.phases != "liquid" else np.zeros(len(P))
        self._held_mu_q = self.liquid.dynamic_viscosity(P, T)
        self._held_mu_p = self.gas.dynamic_viscosity(P, T)
        self._geometry_digest = None  # a new mesh: refresh in full
        self._refresh_geometry()
        self._reset_average()

    def _refresh_geometry(self) -> None:
        """Channels and held half-channels at the mesh's current nodes and spheres (recomputed only
        when those have changed since the last refresh: the contact sheets' geometry is costly)."""
        self._cached_rates = None
        m, gamma, aperture = self.mesh, self.options.gamma, self.options.aperture
        key = _geometry_digest(m)
        if key == getattr(self, "_geometry_digest", None):
            return
        self._geometry_digest = key
        self.channels = network_channels(m, self.options, self._reference)
        self._L, self._h, self._b = self.channels.length, self.channels.aperture, self.channels.width
        self._held_vp, self._held_L, self._held_h, self._held_b = boundary_half_channels(m, self._held_faces, gamma, aperture)

    def impose(self, pressure=None, liquid_fraction=None) -> None:
        """Set the pores to ``pressure`` [Pa] and ``liquid_fraction`` [-] (scalars or (V,) arrays; None:
        keep) at their current volume and temperature, recomputing the phase masses."""
        P = np.broadcast_to(np.asarray(self.pressure if pressure is None else pressure, float), self.volume.shape).copy()
        a = np.broadcast_to(np.asarray(self.liquid_fraction if liquid_fraction is None else liquid_fraction, float), self.volume.shape).copy()
        if self.phases == "liquid":
            a[:] = 1.0
        elif self.phases == "gas":
            a[:] = 0.0
        T = self.temperature
        self.liquid_mass = np.where(a > 0, a * self.volume * (self.liquid.density(P, T) if self.phases != "gas" else 0.0), 0.0)
        self.gas_mass = np.where(a < 1, (1.0 - a) * self.volume * (self.gas.density(P, T) if self.phases != "liquid" else 0.0), 0.0)
        self._update_state()
        self._promised = None

    # --- equations of state ---------------------------------------------------------------------

    def _update_state(self, pressure_guess=None) -> None:
        """Pressure, liquid fraction and densities from the masses, volumes and temperatures
        (two-phase: the split starts from ``pressure_guess``, else from the last pressures)."""
        self._cached_rates = None
        V, T = self.volume, self.temperature
        if self.phases == "liquid":
            self.liquid_density = self.liquid_mass / V
            self.pressure = self.liquid.pressure(self.liquid_density, T)
            self.liquid_fraction = np.ones_like(V)
            self.gas_density = None  # evaluated when published
        elif self.phases == "gas":
            self.gas_density = self.gas_mass / V
            self.pressure = self.gas.pressure(self.gas_density, T)
            self.liquid_fraction = np.zeros_like(V)
            self.liquid_density = None
        else:
            previous = getattr(self, "pressure", None) if pressure_guess is None else pressure_guess
            guess = previous if previous is not None and np.shape(previous) == np.shape(V) else None  # warm start
            self.pressure, self.liquid_fraction, self.liquid_density, self.gas_density = split_two_phase(
                self.liquid, self.gas, self.liquid_mass, self.gas_mass, V, T, pressure_guess=guess)
        if not np.all(np.isfinite(self.pressure)):
            bad = int(np.flatnonzero(~np.isfinite(self.pressure))[0])
            raise FloatingPointError(f"hydraulics: pore {bad} has a non-finite pressure")

    def _absent_density(self, model) -> np.ndarray:
        return model.density(np.maximum(self.pressure, 1.0), self.temperature)

    # --- fluxes and limits ----------------------------------------------------------------------

    def _rates(self) -> "Rates":
        """Channel and boundary mass flow rates of both phases and the pressure-step limit of the
        current state, as :class:`Rates` (no side effect)."""
        P, T, V = self.pressure, self.temperature, self.volume
        i, j, hi = self._i, self._j, self._held_vp
        dp = P[i] - P[j]
        up = dp >= 0.0
        dpb = P[hi] - self._held_pressure  # > 0: out of the pore
        upb = dpb >= 0.0
        n = len(V)
        phases = ("liquid", "gas") if self.phases == "two_phase" else (self.phases,)
        mu = {k: (self.liquid if k == "liquid" else self.gas).dynamic_viscosity(P, T) for k in phases}
        rho = {"liquid": self.liquid_density, "gas": self.gas_density}
        held_rho = {"liquid": self._held_rho_q, "gas": self._held_rho_p}
        held_mu = {"liquid": self._held_mu_q, "gas": self._held_mu_p}
        if self.phases == "two_phase":  # one compiled pass (the same formulas as the branch below)
            held = (hi, self._held_h, self._held_b, self._held_L, self._held_pressure, self._held_alpha,
                    self._held_rho_q, self._held_rho_p, self._held_mu_q, self._held_mu_p)
            fq, fp, oq, op, s, hq, hp = two_phase_rates(i, j, self._h, self._b, self._L, P, self.liquid_fraction,
                                                        rho["liquid"], rho["gas"], mu["liquid"], mu["gas"], held,
                                                        with_held=True)
            flux, out = {"liquid": fq, "gas": fp}, {"liquid": oq, "gas": op}
            held_out = {"liquid": hq, "gas": hp}
            if len(self._rate_vp):
                for k in phases:
                    out[k] -= self._boundary_rate(k)
        else:
            k = phases[0]
            k_i = cubic_law_conductance(self._h, self._b, self._L, mu[k][i])
            k_j = cubic_law_conductance(self._h, self._b, self._L, mu[k][j])
            kb_i = cubic_law_conductance(self._held_h, self._held_b, self._held_L, mu[k][hi])
            kb_r = cubic_law_conductance(self._held_h, self._held_b, self._held_L, held_mu[k])
            r = rho[k]
            g_i, g_j = r[i] * k_i, r[j] * k_j  # mass conductances with i or j upwind [kg/(Pa s)]
            flux = {k: np.where(up, g_i, g_j) * dp}
            g_pore, g_res = r[hi] * kb_i, held_rho[k] * kb_r
            bflux = np.where(upb, g_pore, g_res) * dpb
            held_out = {k: bflux}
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
        zero = np.zeros(len(i))
        boundary = {k: self._boundary_outflow(held_out.get(k, np.zeros(len(hi))), k) for k in ("liquid", "gas")}
        return Rates(flux.get("liquid", zero), flux.get("gas", zero), out.get("liquid"), out.get("gas"), limit,
                     boundary["liquid"], boundary["gas"], (c2q, c2p))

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

    # --- contract -------------------------------------------------------------------------------

    def _current_rates(self):
        """:meth:`_rates` of the current state, computed once per state (max_dt and step share it)."""
        if self._cached_rates is None:
            self._cached_rates = self._rates()
        return self._cached_rates

    def max_dt(self) -> float:
        self._promised = self._current_rates().max_dt
        return self._promised

    def step(self, dt: float) -> None:
        if not dt > 0:
            raise ValueError(f"hydraulics: step must be positive, got {dt!r}")
        rates = self._current_rates()
        if self._promised is None:
            self._promised = rates.max_dt
        if dt > self._promised * (1.0 + 1e-9):
            raise StepTooLargeError(f"hydraulics: step {dt:.6g} s exceeds max_dt {self._promised:.6g} s "
                                    "(stability of the explicit pressure update)")
        before = self.save_state()
        try:
            remaining = dt
            while remaining > 0.0:
                h = min(remaining, rates.max_dt)
                if h < remaining * (1.0 - 1e-12):
                    self.internal_substeps += 1
                else:
                    h = remaining
                self._advance(h, rates)
                remaining -= h
                if remaining > 0.0:
                    rates = self._current_rates()
        except (FloatingPointError, ValueError) as err:
            self.restore_state(before)
            raise StepFailed(f"hydraulics.vpn: {err}; the step is not taken (try a smaller one)") from None

    def _advance(self, h: float, rates: "Rates") -> None:
        M_q, M_p, out_q, out_p, _, B_q, B_p, sound2 = rates
        self._start_average()
        # no clipping: the drain limit keeps masses positive, and clipping would break conservation
        if out_q is not None:
            self.liquid_mass = self.liquid_mass - h * out_q
        if out_p is not None:
            self.gas_mass = self.gas_mass - h * out_p
        self.volume = self.volume + h * self.volume_rate
        self._sum_q += h * M_q
        self._sum_p += h * M_p
        self._sum_bq += h * B_q
        self._sum_bp += h * B_p
        self._sum_t += h
        self.time += h
        self._update_state(self._predicted_pressure(sound2) if self.phases == "two_phase" else None)

    def _predicted_pressure(self, c2):
        r"""One Newton step of the pore volume balance from the last state, with its densities and
        :math:`\partial_\rho P` (no EOS call): :math:`P + g / \sum_k m_k / (V \rho_k^2 \partial_\rho P_k)`,
        :math:`g = \sum_k m_k / (V \rho_k) - 1`. The split then starts O(dt^2) from its root and
        needs one Newton update instead of two or three. ``c2`` = the (dP/drho)_T of both phases
        at the last state (:attr:`Rates.sound2`). None if not available."""
        if c2 is None or self.pressure is None or np.shape(c2[0]) != np.shape(self.volume):
            return None
        V, rq, rp = self.volume, self.liquid_density, self.gas_density
        vq, vp = self.liquid_mass / (V * rq), self.gas_mass / (V * rp)
        with np.errstate(divide="ignore", invalid="ignore"):
            guess = self.pressure * (1.0 + (vq + vp - 1.0) / (self.pressure * (vq / (rq * c2[0]) + vp / (rp * c2[1]))))
        return np.where(np.isfinite(guess) & (guess > 0.0), guess, self.pressure)

    def _reset_average(self) -> None:
        c, g = len(self._i), len(self.mesh.boundary_cell)
        self._sum_q, self._sum_p, self._sum_t = np.zeros(c), np.zeros(c), 0.0
        self._sum_bq, self._sum_bp = np.zeros(g), np.zeros(g)
        self._reset_pending = False

    def _start_average(self) -> None:
        """At the first step after a receive: the published averages start again (publish itself
        changes nothing, so that it can be called any number of times)."""
        if self._reset_pending:
            self._reset_average()

    def receive(self, fields) -> None:
        mesh = self.mesh
        rate = fields.get("cell.volume_rate")
        self.volume_rate = np.zeros(mesh.n_vp) if rate is None else np.asarray(rate, float)[mesh.fluid_cells].copy()
        if self.read_temperature and "cell.temperature" in fields:
            self.temperature = np.asarray(fields["cell.temperature"], float)[mesh.fluid_cells].copy()
            if not self._temperature_read and self.time == 0.0:
                # the initial state is the given pressure and liquid fraction at the pores' first
                # temperatures (the thermal component's initial field), not at initial_temperature
                o = self.options
                self.impose(pressure=o.initial_pressure, liquid_fraction=o.initial_liquid_fraction)
            else:
                self._update_state()
            self._temperature_read = True
        self._refresh_geometry()
        self._cached_rates = None
        self._promised = None
        self._reset_pending = True

    def channel_fluxes(self):
        """(liquid, gas) channel mass flow rates (C + K,) [kg/s], face then contact channels: the
        average over the steps since the last receive, or (before any) those of the current state."""
        if self._sum_t > 0.0:
            return self._sum_q / self._sum_t, self._sum_p / self._sum_t
        M_q, M_p, *_ = self._current_rates()
        return M_q, M_p

    def boundary_fluxes(self):
        """(liquid, gas) mass flow rates out through every boundary face (G,) [kg/s], averaged as
        :meth:`channel_fluxes`."""
        if self._sum_t > 0.0:
            return self._sum_bq / self._sum_t, self._sum_bp / self._sum_t
        rates = self._current_rates()
        return rates.liquid_boundary, rates.gas_boundary

    def publish(self, fields) -> None:
        M_q, M_p = self.channel_fluxes()
        fields["vp.pressure"] = self.pressure
        fields["vp.liquid_fraction"] = self.liquid_fraction
        fields["vp.liquid_density"] = self.liquid_density if self.liquid_density is not None else self._absent_density(self.liquid)
        fields["vp.gas_density"] = self.gas_density if self.gas_density is not None else self._absent_density(self.gas)
        (fq, cq), (fp, cp) = self.channels.split(M_q), self.channels.split(M_p)
        fields["channel.liquid_mass_flux"] = fq
        fields["channel.gas_mass_flux"] = fp
        fields["channel.mass_flux"] = fq + fp
        fields["contact_channel.liquid_mass_flux"] = cq
        fields["contact_channel.gas_mass_flux"] = cp
        fields["contact_channel.mass_flux"] = cq + cp
        fields["contact_channel.aperture"] = self.channels.split(self._h)[1]
        B_q, B_p = self.boundary_fluxes()
        fields["boundary.liquid_mass_flux"] = B_q
        fields["boundary.gas_mass_flux"] = B_p
        fields["boundary.mass_flux"] = B_q + B_p
        fields["particle.fluid_force"] = self.fluid_forces(fields.size("particle"))

    def fluid_forces(self, n_particles: int) -> np.ndarray:
        """Pressure and channel wall-shear forces on the particles (P, 3) [N] (:func:`.network.particle_fluid_forces`);
        a contact channel's wall shear goes half to each sphere of its contact."""
        m, P = self.mesh, self.pressure
        t = m.centroids[m.fluid_cells[self._j]] - m.centroids[m.fluid_cells[self._i]]
        t /= np.maximum(np.linalg.norm(t, axis=1), 1e-300)[:, None]
        shear = ((P[self._i] - P[self._j]) * self._h * self._b)[:, None] * t
        face_shear, contact_shear = self.channels.split(shear)
        force = particle_fluid_forces(n_particles, m, self._faces, P - self.reference_pressure, face_shear)
        if len(contact_shear) and n_particles:
            pair = m.contact_channel_pair
            for side in (0, 1):
                for axis in range(3):
                    force[:, axis] += np.bincount(pair[:, side], weights=0.5 * contact_shear[:, axis],
                                                  minlength=n_particles)[:n_particles]
        return force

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
        pressures); so the intensive state (P, alpha, T) is remapped as overlap means, the phase
        masses are rebuilt from the EOS on the new volumes, and each phase is scaled by one factor
        so that its total equals the old one to round-off. A change of the total fluid volume
        by the re-discretisation then shows as a uniform pressure change (as in a sealed pore space).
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
        self.impose(pressure=P, liquid_fraction=alpha)
        for name, total in zip(("liquid_mass", "gas_mass"), old_totals):
            mass = getattr(self, name)
            if mass.sum() > 0:
                setattr(self, name, mass * (total / mass.sum()))
        self._update_state()
        self._promised = None

    def total_masses(self) -> tuple[float, float]:
        """Total liquid and gas mass in the pores [kg]."""
        return float(self.liquid_mass.sum()), float(self.gas_mass.sum())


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


def _geometry_digest(mesh) -> tuple:
    """Identifies what the channel geometry depends on between remeshes (a new topology rebinds the
    network): the mesh object, its nodes and its spheres (a digest of their bytes)."""
    h = hashlib.blake2b(digest_size=16)
    for a in (mesh.nodes, mesh.sphere_centres, mesh.sphere_radii):
        if a is not None:
            h.update(np.ascontiguousarray(a).tobytes())
    return id(mesh), mesh.cells.shape, h.hexdigest()
