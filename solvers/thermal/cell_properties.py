"""The material properties per cell of a thermal component (:class:`CellPropertiesMixin`, a part of
:class:`solvers.thermal.component_base.ThermalComponentBase`): the solid's from the materials and each
sphere's kept mass, the pore fluid's from the received state (or the constants), each pore's and each
sphere-less solid cell's kept mass, and the groups a move of the mesh redistributes heat within.

Each part is kept while what it is computed from is the same (a move and a remesh replace the mesh's
arrays, a receive the fluid state's, never changing them in place), so a move and the next fluid
state share the solid's part and a step of the same fluid state the fluid's
(tests/solvers/thermal/test_cell_property_caches.py: each is rebuilt when its input changes).
"""

from __future__ import annotations

import numpy as np

from cosim.mesh import FLUID
from solvers.thermal.properties import (cell_properties, homogenised_fluid, homogenised_fluid_cells, solid_cell_properties,
                                        solid_density_factor)


class CellPropertiesMixin:
    """Cell properties of a thermal component (its ``mesh``, ``options``, ``context``, ``_fluid_state``,
    ``_reference_volumes``, ``_cell_reference_volumes`` and ``_cell_unknowns``)."""

    def _cell_properties(self):
        """(lam, rho_c, c_p) per cell: conductivity, volumetric and specific heat capacity."""
        mesh = self.mesh
        lam, rho_c = self._solid_properties_of_mesh()
        fluid_lam, fluid_rho_c, fluid_cp = self._fluid_properties()
        # each pore keeps its fluid mass, a solid cell without a sphere its own (V_ref / V where held)
        ref = getattr(self, "_cell_reference_volumes", None)
        ref = ref if ref is not None and len(ref) == len(mesh.volumes) else None
        return cell_properties(lam, rho_c, mesh.fluid_cells, fluid_lam, fluid_rho_c, fluid_cp, ref, mesh.volumes)

    def _solid_properties_of_mesh(self):
        """(lam, rho_c) per cell (M,) of the solid (NaN in the pores), each sphere keeping its mass: kept
        while the mesh's volumes and kinds and the spheres' reference volumes are the same arrays (a move
        and a remesh replace them), the materials' values while the mesh's kinds are."""
        mesh = self.mesh
        materials = getattr(self.context, "materials", None) or []
        specimen = getattr(self.context, "specimen", None)
        material = None if specimen is None else specimen.material
        reference = getattr(self, "_reference_volumes", None)
        key = (mesh, mesh.volumes, mesh.cell_kind, mesh.cell_particle, reference, materials, material)
        kept = getattr(self, "_solid_properties", None)
        if kept is None or len(kept[0]) != len(key) or any(a is not b for a, b in zip(kept[0], key)):
            table_key = (mesh, mesh.cell_kind, mesh.cell_particle, materials, material)
            table = getattr(self, "_solid_table", None)
            if table is None or len(table[0]) != len(table_key) or any(a is not b for a, b in zip(table[0], table_key)):
                table = self._solid_table = (table_key, *solid_cell_properties(mesh, materials, material))
            rho_c = table[2] * solid_density_factor(mesh, reference)  # each sphere keeps its mass
            self._solid_properties = kept = (key, table[1], rho_c)
        return kept[1], kept[2]

    def _fluid_properties(self):
        """(lam, rho c_p, c_p) per pore (V,) of the homogenised fluid (paper eq. 4-7) of the received state,
        else of the constants; kept while the state (a new tuple at every receive that changes it) and
        the constants are the same."""
        opt, f, n = self.options, self.options.fluid, len(self.mesh.fluid_cells)
        state = self._fluid_state if self._fluid_state is not None and len(self._fluid_state[0]) == n else None
        constants = (f.liquid_fraction, f.density, f.gas_density, f.thermal_conductivity, f.gas_thermal_conductivity,
                     f.heat_capacity, f.gas_heat_capacity, opt.heat_capacity_average)
        key = (state, n, constants)
        kept = getattr(self, "_fluid_properties_kept", None)
        if kept is None or kept[0][0] is not state or kept[0][1:] != key[1:]:
            if state is not None and all(len(a) == n for a in state):  # per pore: one compiled pass
                values = homogenised_fluid_cells(*state, *constants[3:])
            else:
                fraction, rho_l, rho_g = state if state is not None else constants[:3]
                rho, lam_f, cp_f = homogenised_fluid(fraction, rho_l, rho_g, *constants[3:])
                values = tuple(np.ascontiguousarray(np.broadcast_to(x, (n,)), dtype=np.float64) for x in (lam_f, rho * cp_f, cp_f))
            kept = self._fluid_properties_kept = (key, values)
        return kept[1]

    def _initial_cell_reference_volumes(self) -> np.ndarray:
        """The current cell volumes (M,) [m^3], NaN in the solid cells of the spheres (which keep
        their mass by the sphere's density)."""
        ref = np.array(self.mesh.volumes, dtype=np.float64)
        if self._reference_volumes is not None:
            ref[self.mesh.cell_kind != FLUID] = np.nan
        return ref

    def _move_groups(self, n: int):
        """``(group, n_groups, members)`` of :func:`~solvers.thermal.move.redistribute_group_heat` for ``n``
        unknowns: with cell unknowns on a packing, each solid cell in its sphere's group (``members``),
        every other unknown -1; kept while the mesh, its kinds and particles and the spheres' count are
        the same."""
        mesh, ref = self.mesh, self._reference_volumes
        grouped = self._cell_unknowns and ref is not None and n == mesh.n_cells
        key = (mesh, mesh.cell_kind, mesh.cell_particle, n, len(ref) if grouped else 0)
        kept = getattr(self, "_move_groups_kept", None)
        if kept is None or any(a is not b for a, b in zip(kept[0][:3], key[:3])) or kept[0][3:] != key[3:]:
            group = np.full(n, -1, dtype=np.int64)
            if grouped:
                solid = mesh.cell_kind != FLUID
                group[solid] = mesh.cell_particle[solid]
            kept = self._move_groups_kept = (key, group, np.flatnonzero(group >= 0))
        return kept[1], kept[0][4], kept[2]
