"""Backend ``thermal.fem``: the heat equation by scikit-fem, P1 tetrahedra on the shared mesh's own
nodes and cells, to cross-check ``thermal.fvm``.

.. math:: M_L \\dot T + K T = f, \\qquad K_{ij} = \\sum_e \\int_e \\lambda_e \\nabla\\varphi_i\\cdot\\nabla\\varphi_j,
          \\qquad (M_L)_{ii} = \\sum_{e \\ni i} \\rho_e c_{p,e} V_e / 4

with element-wise conductivity and heat capacity (the cell's, as in the finite volumes), the mass
lumped by row sums (equal to the quarter-volume rule above), ``temperature`` faces imposed on their
nodes (eliminated), ``flux`` faces as the load :math:`q A / 3` per node of each face. The same
options and time schemes as ``thermal.fvm``; a cell's value is the mean of its four nodes.

It is a **diffusion-only** cross-check: asking for advection is an error. SUPG would need a velocity
field in the elements, and the pore network has none: its flow is a set of mass fluxes through
cell faces (channels) and contact discs, which a nodal P1 space cannot take without inventing a
velocity reconstruction that would be a model of its own, not a cross-check of the finite volumes.
"""

from __future__ import annotations

import numpy as np
import scipy.sparse as sp
from skfem import Basis, BilinearForm, ElementTetP1, MeshTet, asm
from skfem.helpers import dot, grad

from solvers.thermal.component_base import ThermalComponentBase
from solvers.thermal.finite_volume_operator import FLUX, TEMPERATURE, boundary_face_conditions


@BilinearForm
def _conduction(u, v, w):
    return w["lam"] * dot(grad(u), grad(v))


def p1_conduction_matrix(nodes, cells, lam):
    """Stiffness matrix (N, N) [W/K] of P1 tetrahedra with element conductivity ``lam`` (M,) (scikit-fem)."""
    mesh = MeshTet(np.ascontiguousarray(nodes.T), np.ascontiguousarray(cells.T), validate=False)
    basis = Basis(mesh, ElementTetP1(), intorder=1)
    nqp = basis.X.shape[1]
    return asm(_conduction, basis, lam=np.repeat(np.asarray(lam, dtype=np.float64)[:, None], nqp, axis=1)).tocsr()


def lumped_capacity(n_nodes, cells, cell_capacity):
    """Row-summed P1 mass matrix: each node gets a quarter of each cell's heat capacity [J/K]."""
    return np.bincount(cells.ravel(), weights=np.repeat(np.asarray(cell_capacity) / 4.0, 4), minlength=n_nodes)


class FiniteElementHeat(ThermalComponentBase):
    """The ``thermal.fem`` component (see :func:`solvers.thermal.create_fem`)."""

    backend = "fem"

    def __init__(self, options, context=None):
        super().__init__(options, context)
        self._refuse_advection()

    def connect(self, connected) -> None:
        super().connect(connected)
        self._refuse_advection()

    def _refuse_advection(self) -> None:
        if self.advection:
            raise ValueError(
                "thermal.advection = true: thermal.fem is a diffusion-only cross-check (the pore network's face "
                "mass fluxes define no element velocity for SUPG); set thermal.advection = false or thermal.backend = 'fvm'"
            )

    def _assemble(self):
        mesh = self.mesh
        n = len(mesh.nodes)
        capacity = lumped_capacity(n, mesh.cells, self.rho_c * mesh.volumes)
        k_full = p1_conduction_matrix(mesh.nodes, mesh.cells, self.lam)
        kind, value = boundary_face_conditions(mesh, self.options.boundary)
        load = np.zeros(n)
        flux = kind == FLUX
        np.add.at(load, mesh.boundary_nodes[flux].ravel(), np.repeat(value[flux] * mesh.boundary_area[flux] / 3.0, 3))
        fixed_value = np.full(n, np.nan)
        dirichlet = kind == TEMPERATURE
        fixed_value[mesh.boundary_nodes[dirichlet].ravel()] = np.repeat(value[dirichlet], 3)
        fixed = np.isfinite(fixed_value)
        self._fixed_value = fixed_value
        self._free = np.flatnonzero(~fixed & (capacity > 0))
        self._fixed = np.flatnonzero(fixed)
        free = self._free
        k_ff = k_full[free][:, free]
        source = load[free] - k_full[free][:, self._fixed] @ fixed_value[self._fixed]
        self._node_capacity = np.where(np.isin(np.arange(n), free), capacity, 0.0)
        return capacity[free], k_ff, source, None

    def _advance(self, u, dt):
        u = u.copy()
        u[self._free] = self._scheme.step(u[self._free], dt)
        return u

    def _cell_values(self, u):
        return u[self.mesh.cells].mean(axis=1)

    def _unknowns_from_cells(self, t_cell):
        mesh = self.mesh
        n = len(mesh.nodes)
        w = np.repeat(mesh.volumes, 4)
        num = np.bincount(mesh.cells.ravel(), weights=w * np.repeat(t_cell, 4), minlength=n)
        den = np.bincount(mesh.cells.ravel(), weights=w, minlength=n)
        u = np.where(den > 0, num / np.where(den > 0, den, 1.0), float(np.mean(t_cell)) if len(t_cell) else 0.0)
        u[self._fixed] = self._fixed_value[self._fixed]
        return u

    def _capacity_of_unknowns(self):
        return self._node_capacity

    def _unknown_points(self):
        return self.mesh.nodes[self._free]  # the step solves for the free nodes
