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

import logging

import numpy as np
from numba import njit

from cosim.component import StepFailed, StepTooLargeError
from cosim.wiring import SwitchedReads
from solvers.fluids import split_two_phase

from .channels import network_channels
from .exchange import PoreExchange
from .network import boundary_arrays, boundary_half_channels, interface_faces
from .rates import PoreRates, Rates
from .state import PoreState
from .step_bounds import channel_parts

log = logging.getLogger(__name__)

WRITES = frozenset({
    "vp.pressure", "vp.liquid_fraction", "vp.liquid_density", "vp.gas_density",
    "channel.mass_flux", "channel.liquid_mass_flux", "channel.gas_mass_flux", "particle.fluid_force",
    "contact_channel.mass_flux", "contact_channel.liquid_mass_flux", "contact_channel.gas_mass_flux",
    "contact_channel.aperture", "boundary.mass_flux", "boundary.liquid_mass_flux", "boundary.gas_mass_flux",
})


class VirtualPoreNetwork(PoreRates, PoreExchange, PoreState, SwitchedReads):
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
        self._geometry_seen = None  # a new mesh: refresh in full
        self._lag_reference = self.channels = None
        #: the reference packing's overlaps of the contact channels' sphere pairs (their openings' origin)
        self._overlap0 = None
        if self._reference is not None and len(mesh.contact_channel_pair):
            from solvers.hydraulics.apertures import reference_overlap

            self._overlap0 = reference_overlap(self._reference[0], self._reference[1], mesh.contact_channel_pair)
        self._refresh_geometry()
        self._reset_average()

    # --- per phase (the paper's subscripts: q liquid, p gas) -------------------------------------

    def held_density(self, phase: str) -> np.ndarray:
        """Density [kg/m^3] of ``phase`` ("liquid" or "gas") in the reservoirs behind the
        pressure-held faces (H,), at their pressure and temperature; zeros for an absent phase."""
        return self._held_rho_q if phase == "liquid" else self._held_rho_p

    def held_viscosity(self, phase: str) -> np.ndarray:
        """Dynamic viscosity [Pa s] of ``phase`` in the reservoirs behind the pressure-held faces (H,)."""
        return self._held_mu_q if phase == "liquid" else self._held_mu_p

    def _refresh_geometry(self) -> None:
        """Channels and held half-channels at the mesh's current nodes and spheres (recomputed only
        when those have changed since the last refresh: the contact sheets' geometry is costly).

        The channels' lengths and widths (and the face apertures of ``aperture = "face"``) are kept
        from the nodes they were computed at while no node has moved by more than
        ``hydraulics.geometry_tolerance`` of the smallest altitude of a cell it belongs to
        (:func:`solvers.thermal.finite_volume_operator.geometry_lag`, the heat operator's lag); the
        apertures the spheres' positions set (the contact openings, the gaps of ``"gap"``) follow
        every move, and the pore volumes too, so the mass balance is exact either way."""
        self._cached_rates = None
        m, gamma, aperture = self.mesh, self.options.gamma, self.options.aperture
        if _geometry_unchanged(getattr(self, "_geometry_seen", None), m):
            return
        self._geometry_seen = _geometry_inputs(m)
        kept = self.channels if self._geometry_lag_holds() else None
        if kept is None:
            self._lag_reference = self._reference_geometry(m)
            self._direction = self._channel_directions(m)
        self.channels = network_channels(m, self.options, self._reference, kept, self._overlap0)
        self._L, self._h, self._b = self.channels.length, self.channels.aperture, self.channels.width
        if kept is None or aperture == "gap":
            self._held_vp, self._held_L, self._held_h, self._held_b = boundary_half_channels(m, self._held_faces, gamma, aperture)

    def _channel_directions(self, mesh):
        """Unit vectors (C + K, 3) from pore i to pore j of every channel (their centroids), the
        direction of its wall shear (kept with the channel geometry)."""
        t = mesh.centroids[mesh.fluid_cells[self._j]] - mesh.centroids[mesh.fluid_cells[self._i]]
        return t / np.maximum(np.linalg.norm(t, axis=1), 1e-300)[:, None]

    def _reference_geometry(self, mesh):
        """``(nodes, cell heights)`` of ``mesh`` now, the reference of the geometry lag; None when
        ``hydraulics.geometry_tolerance`` is 0."""
        if not getattr(self.options, "geometry_tolerance", 0.0) > 0:
            return None
        from solvers.thermal.finite_volume_operator import cell_heights

        return mesh.nodes.copy(), cell_heights(mesh.nodes, mesh.cells)

    def _geometry_lag_holds(self) -> bool:
        """Whether the kept channel geometry still serves the mesh's nodes (:meth:`_refresh_geometry`)."""
        ref, tol = getattr(self, "_lag_reference", None), getattr(self.options, "geometry_tolerance", 0.0)
        if ref is None or not tol > 0 or ref[0].shape != self.mesh.nodes.shape or getattr(self, "channels", None) is None:
            return False
        from solvers.thermal.finite_volume_operator import geometry_lag

        self.geometry_lag = geometry_lag(self.mesh.nodes, ref[0], self.mesh.cells, ref[1])
        return self.geometry_lag <= tol

    def save_state(self) -> object:
        # the nodes the kept channel geometry was computed at: a restored network keeps the same geometry
        ref = getattr(self, "_lag_reference", None)
        return super().save_state() | {"geometry_nodes": None if ref is None else ref[0].copy()}

    def restore_state(self, state) -> None:
        super().restore_state(state)
        nodes, ref = state.get("geometry_nodes"), getattr(self, "_lag_reference", None)
        if nodes is None or self.mesh is None or np.shape(nodes) != self.mesh.nodes.shape \
                or (ref is not None and np.array_equal(ref[0], nodes)):
            return
        import copy

        at = copy.copy(self.mesh)  # the mesh's arrays are replaced, never changed, by a move
        at.move_nodes(np.array(nodes, dtype=np.float64), 1.0)
        self.channels = network_channels(at, self.options, self._reference, None, self._overlap0)
        self._direction = self._channel_directions(at)
        held = boundary_half_channels(at, self._held_faces, self.options.gamma, self.options.aperture)
        self._held_vp, self._held_L, self._held_h, self._held_b = held
        self._lag_reference = self._reference_geometry(at)
        self._geometry_seen = None  # the apertures at the current nodes and spheres, on the kept geometry
        self._refresh_geometry()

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

    # --- contract -------------------------------------------------------------------------------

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

    def _advance(self, h: float, rates: Rates) -> None:
        """One explicit sub-step of ``h`` seconds at the ``rates`` of the current state (eq. 3)."""
        self._start_average()
        # no clipping: the drain limit keeps masses positive, and clipping would break conservation
        # (a non-finite input gives a non-finite state, which _update_state reports: step() makes it a
        # StepFailed with the state as before, so numpy's warning would only repeat it)
        with np.errstate(invalid="ignore", over="ignore"):
            if rates.liquid_out is not None:
                self.liquid_mass = self.liquid_mass - h * rates.liquid_out
            if rates.gas_out is not None:
                self.gas_mass = self.gas_mass - h * rates.gas_out
            self.volume = self.volume + h * self.volume_rate
        self._accumulate("liquid", h * rates.liquid_flux, h * rates.liquid_boundary)
        self._accumulate("gas", h * rates.gas_flux, h * rates.gas_boundary)
        self._sum_t += h
        self.time += h
        self._update_state(self._predicted_pressure(rates.sound2) if self.phases == "two_phase" else None)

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

    def _parts(self):
        """Connected parts of the network through open channels (h h h b > 0, as their conductance):
        ``(label (V,), count)`` (:func:`.step_bounds.channel_parts`), recomputed only when the set of
        open channels changes."""
        seen = getattr(self, "_parts_of", None)
        if seen is not None and seen[0] is self.mesh and seen[1] is self._h and seen[2] is self._b:
            return self._part_label, self._part_count  # the same channel arrays (never changed in place)
        # the open set compared with the kept one in one compiled pass (h h h b > 0, the numerator of the
        # cubic law as .channel_flow.upwind_conductance forms it; the same set unless h^3 b underflows)
        kept = getattr(self, "_parts_open", None)
        self._parts_of = (self.mesh, self._h, self._b)
        if kept is None or kept[0] != id(self.mesh) or not _same_open_set(self._h, self._b, kept[1]):
            open_ = self._h * self._h * self._h * self._b > 0.0
            self._part_label, self._part_count = channel_parts(len(self.volume), self._i, self._j, open_)
            # (the old mesh is still referenced (_parts_of) here: a new mesh's id differs)
            self._parts_open = (id(self.mesh), open_)
        return self._part_label, self._part_count


@njit(cache=True)
def _same_open_set(h, b, open_):
    """Whether ``h h h b > 0`` is ``open_`` channel by channel (:meth:`VirtualPoreNetwork._parts`'s open
    set, formed in its order), without the temporaries: 0.1 ms less per step than the mask and a digest
    of it at the coupled benchmark's 48,410 channels."""
    if h.shape[0] != open_.shape[0] or b.shape[0] != open_.shape[0]:
        return False
    for k in range(h.shape[0]):
        if (h[k] * h[k] * h[k] * b[k] > 0.0) != open_[k]:
            return False
    return True


def _geometry_inputs(mesh) -> tuple:
    """What the channel geometry depends on between remeshes (a new topology rebinds the network): the
    mesh object, its cells' shape and copies of its nodes and spheres (compared by
    :func:`_geometry_unchanged`: a comparison of the arrays costs a tenth of a digest of their bytes)."""
    return mesh, mesh.cells.shape, tuple(None if a is None else np.array(a) for a in
                                         (mesh.nodes, mesh.sphere_centres, mesh.sphere_radii))


def _geometry_unchanged(seen, mesh) -> bool:
    """Whether ``mesh`` holds the inputs ``seen`` (:func:`_geometry_inputs`, or None) of the last refresh."""
    if seen is None or seen[0] is not mesh or seen[1] != mesh.cells.shape:
        return False
    return all((a is None and b is None) or (a is not None and b is not None and np.array_equal(a, b))
               for a, b in zip(seen[2], (mesh.nodes, mesh.sphere_centres, mesh.sphere_radii)))
