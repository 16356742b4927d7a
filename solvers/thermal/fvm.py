"""Backend ``thermal.fvm``: cell-centred finite volumes of the energy equation on the shared mesh.

One unknown per tetrahedron (SOLID and FLUID alike), :math:`C_i dT_i/dt = s_i - (K T)_i`:

- conduction in every cell, two-point flux with harmonic face conductance plus (by default) the
  least-squares non-orthogonal correction (:mod:`solvers.thermal.finite_volume_operator`);
- in FLUID cells, the homogenised pore fluid (paper eq. 4–7) and, when ``channel.mass_flux`` is
  wired, upwind advection of enthalpy (no advection matrix at all when it is not);
- boundary conditions per specimen face; theta time stepping with a reused factorisation.
"""

from __future__ import annotations

import numpy as np

from solvers.thermal.component_base import ThermalComponentBase
from solvers.thermal.finite_volume_operator import boundary_face_conditions, conduction_operator, upwind_advection_operator


class FiniteVolumeHeat(ThermalComponentBase):
    """The ``thermal.fvm`` component (see :func:`solvers.thermal.create_fvm`)."""

    backend = "fvm"

    def _assemble(self):
        mesh = self.mesh
        kind, value = boundary_face_conditions(mesh, self.options.boundary)
        k_mat, source = conduction_operator(mesh, self.lam, kind, value, self.options.nonorthogonal_correction)
        if self.advection and self._mass_flux is not None and np.any(self._mass_flux):
            k_mat = (k_mat + upwind_advection_operator(mesh, self._mass_flux, self.cp)).tocsr()
        return self.rho_c * mesh.volumes, k_mat, source

    def _cell_values(self, u):
        return u.copy()

    def _unknowns_from_cells(self, t_cell):
        return np.array(t_cell, dtype=np.float64)

    def _capacity_of_unknowns(self):
        return self.rho_c * self.mesh.volumes
