"""The thermal components' remesh: the temperature handed to a re-discretised mesh with the energy
kept (each sphere's heat by the sphere, the pore fluid's as a whole), as a mixin of
:class:`solvers.thermal.component_base.ThermalComponentBase` (which supplies the mesh, the unknowns,
the fluid state and the rebuild)."""

from __future__ import annotations

import numpy as np
from numba import njit

from cosim.mesh import FLUID, SOLID
from cosim.mesh.remap import correct_total
from solvers.thermal.move import fit_group_heat
from solvers.thermal.properties import solid_cell_properties

#: the reference solid volume [m^3] of a particle that had no heat capacity and gains cells at a
#: remesh: ~1e-292 of a sphere's volume, so its cells carry no heat capacity (a positive value, as
#: solid_density_factor takes a zero reference for "no reference")
_NO_CAPACITY = 1e-300
#: [J/K] below this a sphere's capacity is the placeholder's (_NO_CAPACITY m^3 of reference volume, ~1e-294 J/K;
#: a real sphere has ~1e-4 J/K)
_PLACEHOLDER_CAPACITY = 1e-200


class RemeshMixin:
    """``on_remesh`` and its helpers for :class:`~solvers.thermal.component_base.ThermalComponentBase`."""

    def on_remesh(self, remap) -> None:
        """Move the temperature to ``remap.new_mesh`` conserving the total energy exactly.

        Energy :math:`E_c = \\rho_c c_c V_c T_c` and capacity are remapped as extensive quantities;
        the new cell temperature is their ratio (a uniform field stays uniform), then a correction
        restores the old total energy (new and old cells may differ in heat capacity), spread within
        the old temperature bounds where it fits (:func:`cosim.mesh.remap.correct_total`).

        The pore fluid's state (liquid fraction and densities per pore, received from the hydraulics)
        is remapped as overlap means for the capacity used here; the hydraulics' own remapped state
        comes at the next receive, and the rebuild with it keeps each unknown's heat (so the total
        energy stays the old one to round-off, instead of the temperature staying and the energy
        jumping with the fluid's heat capacity)."""
        self._refresh()
        t_old = self.cell_temperature()
        published = self.sphere_temperatures(t_old)  # what the DEM read before: kept through the remesh
        old_mesh = self.mesh
        c_old = self.rho_c * self.mesh.volumes
        energy_old = float(np.dot(c_old, t_old))
        c_remapped = np.asarray(remap.cells_extensive(c_old), dtype=np.float64)
        e_remapped = np.asarray(remap.cells_extensive(c_old * t_old), dtype=np.float64)
        by_body = (self._cell_unknowns and self._reference_volumes is not None and self.fluid_from_hydraulics
                   and self._fluid_state is not None and len(self._fluid_state[0]) == self.mesh.n_vp)
        if by_body:
            sphere_heat, sphere_capacity = self._sphere_heat(c_old * t_old), self._sphere_heat(c_old)
            fluid_heat = float(np.dot(c_old, t_old * (old_mesh.cell_kind == FLUID)))
        if self._fluid_state is not None and len(self._fluid_state[0]) == self.mesh.n_vp:
            self._fluid_state = tuple(np.asarray(remap.vp_intensive(a), dtype=np.float64) for a in self._fluid_state)
        if self._reference_volumes is not None:
            self._reference_volumes = self._kept_reference_volumes(remap, c_old)
        self.mesh = remap.new_mesh
        self._geometry = (self.mesh.nodes, self.mesh.volumes)
        # the new cells start at their own volumes (each keeps its mass from here on)
        self._cell_reference_volumes = self._initial_cell_reference_volumes()
        sizes = self.mesh.entity_sizes()
        self._fluxes = {name: f for name, f in self._fluxes.items() if len(f) == sizes[name.split(".")[0]]}
        self._rebuild()
        t_new = np.where(c_remapped > 0, e_remapped / np.where(c_remapped > 0, c_remapped, 1.0), np.nanmean(t_old))
        t_new = self._regained_at(old_mesh, t_new, published)
        self._keep_heat = self.fluid_from_hydraulics
        self._remesh_fluid_heat = None
        if by_body:
            self.u = self._heat_by_body(t_new, sphere_heat, sphere_capacity, fluid_heat)
        else:
            self.u = self._unknowns_from_cells(t_new)
            free = self._capacity_of_unknowns()  # energy() is linear in u with these weights on the free unknowns
            self.u = correct_total(self.u, free, energy_old - self.energy() + float(np.dot(free, self.u)))
        self._hosts = self._remapped_hosts(remap, old_mesh, published)

    def sphere_temperatures(self, t_cell) -> np.ndarray:
        """Per particle, the temperature [K] the DEM reads (``particle.temperature``): the volume mean of
        its solid cells; for a sphere without solid cells on this mesh that had some before a remesh
        (:meth:`_remapped_hosts`) or none from the start (:meth:`_initial_hosts`), the mean over its host
        cells plus the offset that kept it through the remeshes; failing those, the mean solid temperature."""
        mesh = self.mesh
        # mesh.cell_to_particle_mean's volume means (its bincount sums, in their order) in one compiled pass
        t = _particle_means(mesh.cell_kind == SOLID, mesh.cell_particle, np.asarray(mesh.volumes, dtype=np.float64),
                            np.asarray(t_cell, dtype=np.float64), self.n_particles)
        hosts = getattr(self, "_hosts", None)
        if hosts is not None and hosts["weights"].shape[1] == mesh.n_cells:
            ids, rows = hosts["ids"], self._host_rows(hosts["weights"])
            empty = np.flatnonzero(~np.isfinite(t[ids]))  # (a host entry is dropped at the next remesh once its sphere has cells)
            if len(empty):
                w, total = self._host_slice(hosts["weights"], rows, empty)
                t[ids[empty]] = w @ t_cell / total + hosts["offset"][empty]
        empty = ~np.isfinite(t)
        if np.any(empty):
            solid = mesh.cell_kind != FLUID
            t[empty] = np.average(t_cell[solid], weights=mesh.volumes[solid]) if np.any(solid) else np.nan
        return t

    def _host_rows(self, weights):
        """The host weights (hosts, M) as a sparse matrix, kept while the dense array is the same: each
        sphere has a few host cells, and a dense product over every cell at each publish cost ~10 ms
        on the 2,273-sphere benchmark (hundreds of spheres without cells at its resolution 4)."""
        kept = getattr(self, "_host_rows_kept", None)
        if kept is None or kept[0] is not weights:
            from scipy.sparse import csr_matrix

            kept = self._host_rows_kept = (weights, csr_matrix(weights))
        return kept[1]

    def _host_slice(self, weights, rows, empty):
        """The host rows of the spheres ``empty`` (a sparse slice) and their sums, kept while the hosts
        and those spheres are the same (between remeshes, at every publish: the slice cost ~0.6 ms)."""
        kept = getattr(self, "_host_slice_kept", None)
        if kept is None or kept[0] is not weights or not np.array_equal(kept[1], empty):
            w = rows[empty]
            kept = self._host_slice_kept = (weights, empty.copy(), w, np.asarray(w.sum(axis=1)).ravel())
        return kept[2], kept[3]

    def _regained_at(self, old_mesh, t_new, published) -> np.ndarray:
        """``t_new`` with the cells of each sphere that had no solid cell on ``old_mesh`` and has some now
        at the temperature the DEM read for it (``published``; one value, as a shift of the overlap
        temperatures could push a cell out of the old range). Such a sphere holds only the
        placeholder capacity (:data:`_NO_CAPACITY`) unless it is handed the heat of a sphere that lost
        its cells (then :meth:`_heat_by_body` fits it to that heat), so the shift moves no energy."""
        mesh = self.mesh
        n = self.n_particles
        solid_new, solid_old = mesh.cell_kind != FLUID, old_mesh.cell_kind != FLUID
        had = np.bincount(old_mesh.cell_particle[solid_old], minlength=n)[:n] > 0
        has = np.bincount(mesh.cell_particle[solid_new], minlength=n)[:n] > 0
        regained = has & ~had
        if not np.any(regained):
            return t_new
        cells = solid_new & regained[np.where(solid_new, mesh.cell_particle, 0)]
        t_new = np.array(t_new, dtype=np.float64)
        t_new[cells] = published[mesh.cell_particle[cells]]  # uniform: in range where the value read is
        return t_new

    def _remapped_hosts(self, remap, old_mesh, published):
        """Where the spheres without solid cells on the new mesh are: per such sphere, the new cells over
        its old solid cells (or over its old hosts), as overlap volumes [m^3] (the new solid cells among
        them where there are any: their temperatures are final at the remesh, the pores' are fitted to
        the fluid heat later), and the offset [K] that keeps the temperature the DEM reads for it
        (``published``) through the remesh. The sphere's heat and capacity went to the spheres that took
        its material (:meth:`_kept_reference_volumes`); its own temperature then follows theirs. None
        when every sphere has cells (or none had hosts)."""
        new = self.mesh
        n = self.n_particles
        solid_new, solid_old = new.cell_kind != FLUID, old_mesh.cell_kind != FLUID
        empty_new = ~(np.bincount(new.cell_particle[solid_new], minlength=n)[:n] > 0)
        had = np.bincount(old_mesh.cell_particle[solid_old], minlength=n)[:n] > 0
        old_hosts = getattr(self, "_hosts", None)
        columns, ids = [], []
        for p in np.flatnonzero(empty_new & had):  # lost its cells now: the new cells over them
            columns.append(np.where(solid_old & (old_mesh.cell_particle == p), old_mesh.volumes, 0.0))
            ids.append(p)
        if old_hosts is not None and old_hosts["weights"].shape[1] == old_mesh.n_cells:
            for p, w in zip(old_hosts["ids"], old_hosts["weights"]):
                if empty_new[p] and not had[p]:  # no cells before or now: the new cells over its old hosts
                    columns.append(w)
                    ids.append(p)
        weights = np.zeros((0, new.n_cells))
        if ids:
            weights = np.asarray(remap.cells_extensive(np.stack(columns, axis=1)), dtype=np.float64).T
            on_solid = weights * solid_new
            weights = np.where((on_solid.sum(axis=1) > 0)[:, None], on_solid, weights)
        ids = np.asarray(ids, dtype=np.int64)
        never = np.setdiff1d(np.flatnonzero(empty_new & ~had), ids)  # never had cells: where it is
        if len(never):
            ids, weights = np.concatenate([ids, never]), np.vstack([weights, self._hosts_by_position(never)])
        total = weights.sum(axis=1)
        keep = total > 0
        ids, weights, total = ids[keep], weights[keep], total[keep]
        if not len(ids):
            return None
        offset = published[ids] - weights @ self.cell_temperature() / total
        return {"ids": ids, "weights": weights, "offset": offset}

    def _initial_hosts(self):
        """The hosts of the spheres that have no solid cell on the first mesh (swallowed by their neighbours
        or mostly outside the box): the cells where they are (:meth:`_hosts_by_position`), no offset; None
        when every sphere has cells (or the mesh is not a packing's)."""
        mesh = self.mesh
        if self._reference_volumes is None or mesh.sphere_centres is None:
            return None
        n = self.n_particles
        solid = mesh.cell_kind != FLUID
        ids = np.flatnonzero(~(np.bincount(mesh.cell_particle[solid], minlength=n)[:n] > 0))
        weights = self._hosts_by_position(ids)
        keep = weights.sum(axis=1) > 0
        if not np.any(keep):
            return None
        return {"ids": ids[keep], "weights": weights[keep], "offset": np.zeros(int(keep.sum()))}

    def _hosts_by_position(self, ids) -> np.ndarray:
        """Host weights (len(ids), M) [m^3] of spheres that have no solid cell and had none: the volumes
        of the solid cells whose centroids lie in the sphere, else of the 4 solid cells nearest its centre
        (a cut sphere mostly outside the box)."""
        from scipy.spatial import cKDTree

        mesh = self.mesh
        weights = np.zeros((len(ids), mesh.n_cells))
        solid = np.flatnonzero(mesh.cell_kind != FLUID)
        if mesh.sphere_centres is None or not len(solid):
            return weights
        tree = cKDTree(mesh.centroids[solid])
        for row, p in enumerate(ids):
            x, r = mesh.sphere_centres[p], mesh.sphere_radii[p]
            inside = tree.query_ball_point(x, r)
            near = inside if inside else np.atleast_1d(tree.query(x, k=min(4, len(solid)))[1])
            weights[row, solid[near]] = mesh.volumes[solid[near]]
        return weights

    def _sphere_heat(self, heat) -> np.ndarray:
        """Per particle, the sum of ``heat`` (per cell, e.g. [J] or [J/K]) over its solid cells on the current mesh."""
        solid = self.mesh.cell_kind != FLUID
        n = len(self._reference_volumes)
        return np.bincount(self.mesh.cell_particle[solid], weights=heat[solid], minlength=n)[:n]

    def _heat_by_body(self, t_new, sphere_heat, sphere_capacity, fluid_heat) -> np.ndarray:
        r"""Cell temperatures on the new mesh (rebuilt) with the heat kept by the bodies that hold it.

        A remesh moves no material, so the heat stays with it (cell unknowns, a packing, the pore
        fluid from the network):

        - each sphere keeps its heat as it keeps its heat capacity (:meth:`_kept_reference_volumes`;
          a sphere losing all its cells hands its heat on with its capacity, in proportion to the
          capacity each receiver gained): its cells get the remapped overlap temperatures
          ``t_new`` shifted to that heat within their range (:func:`solvers.thermal.move.fit_group_heat`);
        - the pore fluid keeps its heat as a whole: the pore network remaps its state as overlap
          means and scales each phase's masses by one factor to keep its total (per pore, the
          sampled overlap is too noisy for masses: :meth:`solvers.hydraulics.vpn.state.PoreState.on_remesh`),
          so the pores take the overlap-mean temperatures ``t_new`` (a convex combination of the old
          ones), and when the network's remapped state arrives (:meth:`_rebuild_keeping_heat`) they
          are shifted to the old fluid heat at its capacities within their range (one group of
          :func:`solvers.thermal.move.fit_group_heat`).

        Total energy: the spheres' and the fluid's heats are each kept to round-off once the network's
        state has come (until then :meth:`energy` is at the pores' interim capacities). A global correction (:func:`cosim.mesh.remap.correct_total`) is not
        needed: spread over the cells with headroom it put the 0.12% capacity mismatch of the §4 bar's
        intermediate pore capacities into its cooled ends (+15 K at one remesh).
        """
        mesh = self.mesh
        u = np.array(t_new, dtype=np.float64)
        capacity = self._capacity_of_unknowns()
        solid = mesh.cell_kind != FLUID
        n = len(self._reference_volumes)
        part = mesh.cell_particle[solid]
        present = np.bincount(part, minlength=n)[:n] > 0
        kept = np.bincount(part, weights=capacity[solid] * u[solid], minlength=n)[:n]
        new_capacity = np.bincount(part, weights=capacity[solid], minlength=n)[:n]
        # a sphere that had no capacity and gained none but the placeholder (_NO_CAPACITY) holds no heat
        # to speak of: it keeps the overlap temperatures, which the DEM reads as its temperature (without
        # this it took 0 K whenever another sphere lost its cells in the same remesh, and shrank by beta T)
        placeholder = present & ~(sphere_capacity > 0) & (new_capacity < _PLACEHOLDER_CAPACITY)
        # a sphere that had no capacity (gaining cells, it keeps none: _NO_CAPACITY) keeps the overlap temperatures
        target = np.where(present, np.where(sphere_capacity > 0, sphere_heat, kept), 0.0)
        lost = float(sphere_heat[~present].sum())
        if lost != 0.0:  # handed on as the capacity was: to the spheres in proportion to what they gained
            gained = np.maximum(new_capacity - sphere_capacity, 0.0)
            takers = present & ~placeholder
            gained = np.where(takers, gained, 0.0)
            # (a sphere that had no capacity holds only what it is handed: its "kept" heat is at the gained capacity)
            target = np.where(sphere_capacity > 0, target, 0.0)
            target += lost * gained / gained.sum() if gained.sum() > 0 else lost * takers / max(takers.sum(), 1)
            target = np.where(placeholder, kept, target)
        u[solid] = fit_group_heat(u[solid], capacity[solid], part, target)
        self._remesh_fluid_heat = float(fluid_heat)  # fitted when the network's remapped state comes
        return u

    def _kept_reference_volumes(self, remap, c_old) -> np.ndarray:
        """Per particle, the reference solid volume on ``remap.new_mesh`` that keeps its heat capacity.

        A particle's solid heat capacity is :math:`(\rho c)_0 V_{p,ref}` whatever its cells (see
        :func:`solvers.thermal.properties.solid_density_factor`), so it survives a remesh unchanged
        when the particle has solid cells in both meshes. The re-discretisation also re-owns cells: a
        small (cut) sphere can have solid cells in one mesh and none in the other. One that gains
        cells keeps the capacity it had (zero: a reference volume of ``_NO_CAPACITY`` m^3); one that
        loses all of them hands its capacity to the particles owning the new solid cells that overlap
        its old ones (``remap.F``), so that the total solid capacity is kept to round-off.
        """
        old, new = self.mesh, remap.new_mesh
        n = len(self._reference_volumes)
        solid_old, solid_new = old.cell_kind != FLUID, new.cell_kind != FLUID
        capacity = np.bincount(old.cell_particle[solid_old], weights=c_old[solid_old], minlength=n)[:n]
        present = np.bincount(new.cell_particle[solid_new], minlength=n)[:n] > 0
        lost = (capacity > 0) & ~present
        target = np.where(present, capacity, 0.0)
        if lost.any():
            handed = np.where(solid_old & lost[np.where(solid_old, old.cell_particle, 0)], c_old, 0.0)
            share = np.asarray(remap.cells_extensive(handed), dtype=np.float64) * solid_new
            if not share.sum() > 0:  # overlapping no new solid cell: in proportion to the new solid volumes
                share = new.volumes * solid_new
            receive = np.bincount(new.cell_particle[solid_new], weights=share[solid_new], minlength=n)[:n]
            target += receive * (capacity[lost].sum() / receive.sum())
        materials = getattr(self.context, "materials", None) or []
        specimen = getattr(self.context, "specimen", None)
        _, rho_c0 = solid_cell_properties(new, materials, None if specimen is None else specimen.material)
        per_volume = np.ones(n)
        per_volume[new.cell_particle[solid_new]] = rho_c0[solid_new]  # the material's rho c of each present particle
        return np.where(present, np.maximum(target / per_volume, _NO_CAPACITY), self._reference_volumes)


@njit(cache=True, error_model="numpy")
def _particle_means(solid, particle, volumes, values, n_particles):
    """Per particle (at least ``n_particles``), the volume mean of ``values`` over its SOLID cells, NaN
    for one without cells: :meth:`cosim.mesh.SharedMesh.cell_to_particle_mean` bit for bit (its two
    bincount sums add their terms in the order of the cells)."""
    n = n_particles
    for i in range(solid.shape[0]):
        if solid[i] and particle[i] >= n:
            n = particle[i] + 1
    num = np.zeros(n)
    den = np.zeros(n)
    for i in range(solid.shape[0]):
        if solid[i]:
            num[particle[i]] += volumes[i] * values[i]
            den[particle[i]] += volumes[i]
    return num / den
