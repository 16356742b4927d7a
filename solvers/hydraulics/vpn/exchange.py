"""Publish and receive of the pore network (a mixin of :class:`.component.VirtualPoreNetwork`).

The published fluxes are averages over the steps since the last receive (the running sums
``_sum_*`` over ``_sum_t`` seconds); before any step, those of the current state. ``publish``
changes nothing; the averages start again at the first step after a receive.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from .network import (add_channel_shear, add_volume_work_forces, channel_shear_owners, fluid_cell_nodes,
                      packed_shear_owners, particle_fluid_forces)


class PoreExchange:
    """``receive``, ``publish`` and the flux averages they share."""

    @property
    def initial_reads(self) -> frozenset:
        """Fields whose initial values :meth:`initialize` takes when they are in the store: the pores
        fill at the cells' initial temperatures (so the coupler initialises the thermal component first,
        :func:`couplers.base.initialisation_order`, and the initial state published is the settled one)."""
        return frozenset({"cell.temperature"}) if self.read_temperature else frozenset()

    def _reset_average(self) -> None:
        c, g = len(self._i), len(self.mesh.boundary_cell)
        self._sum_q, self._sum_p, self._sum_t = np.zeros(c), np.zeros(c), 0.0
        self._sum_bq, self._sum_bp = np.zeros(g), np.zeros(g)
        self._reset_pending = False

    def _accumulate(self, phase: str, channel_mass, boundary_mass) -> None:
        """Add the mass [kg] of ``phase`` ("liquid" or "gas") moved through every channel (C,)
        and out through every boundary face (G,) to the running sums of the published averages."""
        if phase == "liquid":
            self._sum_q += channel_mass
            self._sum_bq += boundary_mass
        else:
            self._sum_p += channel_mass
            self._sum_bp += boundary_mass

    def _start_average(self) -> None:
        """At the first step after a receive: the published averages start again (publish itself
        changes nothing, so that it can be called any number of times)."""
        if self._reset_pending:
            self._reset_average()

    def receive(self, fields) -> None:
        mesh = self.mesh
        rate = fields.get("cell.volume_rate")
        self.volume_rate = np.zeros(mesh.n_vp) if rate is None else np.asarray(rate, float)[mesh.fluid_cells]  # (a copy)
        if self.read_temperature and "cell.temperature" in fields:
            self.temperature = np.asarray(fields["cell.temperature"], float)[mesh.fluid_cells]  # (a copy)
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

    def absent_density(self, model) -> np.ndarray:
        """The density [kg/m^3] published for the phase a single-phase network does not hold (V,):
        ``model``'s at the network's initial pressure (at least 1 Pa) and ``initial_temperature``, one
        value for every pore, evaluated once per pore count. That phase carries no mass (its volume
        fraction is exactly 0), so its readers weigh it by zero (the heat's homogenised fluid); it must
        only be finite. (Evaluated at each pore's own pressure and temperature, as before, it cost one
        Peng-Robinson root per pore and publish, 0.4 ms at the coupled benchmark's 6,450 pores, and told
        a reader nothing the network holds.) Where that state lies outside the model's domain (no finite
        positive density), the model's at each pore's pressure (at least 1 Pa) and temperature, else at
        that pressure and ``initial_temperature``."""
        n = len(self.pressure)
        kept = getattr(self, "_absent_densities", {}).get(id(model))
        if kept is not None and len(kept) == n:
            return kept
        o = self.options
        with np.errstate(invalid="ignore", divide="ignore", over="ignore"):
            rho = float(np.asarray(model.density(np.array([max(o.initial_pressure, 1.0)]),
                                                 np.array([float(o.initial_temperature)])), dtype=np.float64)[0])
        if np.isfinite(rho) and rho > 0.0:
            kept = np.full(n, rho)
            kept.flags.writeable = False  # published as it is (the store copies it) and kept
            self._absent_densities = getattr(self, "_absent_densities", {}) | {id(model): kept}
            return kept
        P, T = np.maximum(self.pressure, 1.0), self.temperature
        with np.errstate(invalid="ignore", divide="ignore", over="ignore"):
            rho = model.density(P, T)
        bad = ~(np.isfinite(rho) & (rho > 0.0))
        if np.any(bad):
            rho = np.where(bad, model.density(P, np.full_like(P, o.initial_temperature)), rho)
        return rho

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

    def _published_fluxes(self, sums, rates):
        """(liquid, gas, total) of :meth:`channel_fluxes` (``sums = (_sum_q, _sum_p)``) or
        :meth:`boundary_fluxes` (``_sum_bq, _sum_bp``): the averages and their sum in one compiled pass
        (:func:`averaged_fluxes`, the same divisions and sum); before any step ``rates()`` and their sum."""
        if self._sum_t > 0.0:
            return averaged_fluxes(sums[0], sums[1], self._sum_t)
        q, p = rates()
        return q, p, q + p

    def publish(self, fields) -> None:
        M_q, M_p, M = self._published_fluxes((self._sum_q, self._sum_p), self.channel_fluxes)
        fields["vp.pressure"] = self.pressure
        fields["vp.liquid_fraction"] = self.liquid_fraction
        fields["vp.liquid_density"] = self.liquid_density if self.liquid_density is not None else self.absent_density(self.liquid)
        fields["vp.gas_density"] = self.gas_density if self.gas_density is not None else self.absent_density(self.gas)
        (fq, cq), (fp, cp), (f, c) = self.channels.split(M_q), self.channels.split(M_p), self.channels.split(M)
        fields["channel.liquid_mass_flux"] = fq
        fields["channel.gas_mass_flux"] = fp
        fields["channel.mass_flux"] = f
        fields["contact_channel.liquid_mass_flux"] = cq
        fields["contact_channel.gas_mass_flux"] = cp
        fields["contact_channel.mass_flux"] = c
        fields["contact_channel.aperture"] = self.channels.split(self._h)[1]
        B_q, B_p, B = self._published_fluxes((self._sum_bq, self._sum_bp), self.boundary_fluxes)
        fields["boundary.liquid_mass_flux"] = B_q
        fields["boundary.gas_mass_flux"] = B_p
        fields["boundary.mass_flux"] = B
        fields["particle.fluid_force"] = self.fluid_forces(fields.size("particle"))

    def fluid_forces(self, n_particles: int) -> np.ndarray:
        """Pressure and channel wall-shear forces on the particles (P, 3) [N] (:func:`.network.particle_fluid_forces`,
        or with ``hydraulics.pressure_force = "volume_work"`` the pressure's by :func:`.network.add_volume_work_forces`);
        a contact channel's wall shear goes half to each sphere of its contact, along the channel's
        direction (kept with its geometry, ``hydraulics.geometry_tolerance``)."""
        m, P = self.mesh, self.pressure
        key = (m.channel_face, m.node_particle, m.face_nodes, m.contact_channel_pair)
        kept = getattr(self, "_shear_owners", None)
        if kept is None or any(a is not b for a, b in zip(kept[0], key)):  # the connectivity changed (a remesh)
            pair = m.contact_channel_pair
            kept = self._shear_owners = (key, packed_shear_owners(channel_shear_owners(m)),
                                         [np.ascontiguousarray(pair[:, side], dtype=np.int64) for side in (0, 1)])
        if self.options.pressure_force == "volume_work":
            force = np.zeros((n_particles, 3))
            cells = getattr(self, "_fluid_cell_nodes", None)
            if cells is None or cells[0] is not m.cells or cells[1] is not m.fluid_cells:  # a new connectivity
                cells = self._fluid_cell_nodes = (m.cells, m.fluid_cells, fluid_cell_nodes(m))
            add_volume_work_forces(force, m, P - self.reference_pressure, cells[2])
        else:
            force = particle_fluid_forces(n_particles, m, self._faces, P - self.reference_pressure, None)
        if len(self._i):
            add_channel_shear(force, P, self._i, self._j, self._h, self._b, np.ascontiguousarray(self._direction),
                              self.channels.n_face, *kept[1], *kept[2])
        return force


def averaged_fluxes(sum_liquid, sum_gas, elapsed: float):
    """``(a, b, a + b)`` with ``a = sum_liquid / elapsed``, ``b = sum_gas / elapsed`` [kg/s] ((N,) each, from the
    masses (N,) [kg] moved in ``elapsed`` > 0 seconds): the published averages and their total, each element
    the same division and sum as numpy's, in one pass without the temporaries (five passes over the
    48,410 channels before)."""
    n = len(sum_liquid)
    a, b, total = np.empty(n), np.empty(n), np.empty(n)
    _averaged_fluxes(np.ascontiguousarray(sum_liquid, dtype=np.float64), np.ascontiguousarray(sum_gas, dtype=np.float64),
                     float(elapsed), a, b, total)
    return a, b, total


@njit(cache=True)
def _averaged_fluxes(sum_liquid, sum_gas, elapsed, a, b, total):
    for k in range(sum_liquid.shape[0]):
        x = sum_liquid[k] / elapsed
        y = sum_gas[k] / elapsed
        a[k] = x
        b[k] = y
        total[k] = x + y
