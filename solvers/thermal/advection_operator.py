"""The upwind advection operator of the pore fluid's enthalpy on the shared tetrahedra: the matrix and
source of :math:`C_i\\, dT_i/dt = \\ldots + (s - A T)_i` that the heat step adds to the conduction of
:mod:`solvers.thermal.finite_volume_operator`, on a CSR pattern kept per mesh (:class:`AdvectionPattern`),
its values in one compiled pass (:mod:`solvers.thermal.advection_kernels`)."""

from __future__ import annotations

import numpy as np
import scipy.sparse as sp

from solvers.thermal.advection_kernels import sum_into_places_kernel, upwind_data_kernel, upwind_values_kernel
from solvers.thermal.properties import AdvectedPhase


class AdvectionPattern:
    """The CSR pattern of the upwind advection matrices of a mesh (fixed until a remesh): for every
    channel (face channels, then contact channels) between cells a and b the entries (a, a), (a, b),
    (b, b), (b, a), and the diagonal of every boundary face's cell; ``matrix(values)`` sums the
    values given in that order into it (one ``bincount``: no sort, no duplicate summation per step)."""

    def __init__(self, mesh):
        faces = mesh.face_cells[mesh.channel_face]
        self.n_face = len(faces)
        if len(mesh.contact_channel_vp):
            faces = np.concatenate([faces, mesh.fluid_cells[mesh.contact_channel_vp]])
        self.mesh, self.n = mesh, mesh.n_cells
        self.cell_a, self.cell_b = faces[:, 0].astype(np.int64), faces[:, 1].astype(np.int64)
        a, b, bc = self.cell_a, self.cell_b, np.asarray(mesh.boundary_cell, np.int64)
        rows, cols = np.concatenate([a, a, b, b, bc]), np.concatenate([a, b, b, a, bc])
        unique, self.position = np.unique(rows * self.n + cols, return_inverse=True)
        self.position = self.position.ravel()
        self.nnz = len(unique)
        self.indices = (unique % self.n).astype(np.int32)
        self.indptr = np.searchsorted(unique // self.n, np.arange(self.n + 1)).astype(np.int32)

    def fits(self, mesh) -> bool:
        """Whether this is ``mesh``'s pattern (the same mesh object, its channels unchanged)."""
        return self.mesh is mesh and len(self.cell_a) == len(mesh.channel_face) + len(mesh.contact_channel_vp)

    def matrix(self, values):
        # np.bincount(self.position, values, self.nnz) bit for bit, in one compiled pass
        return self.matrix_of_data(sum_into_places_kernel(self.position, np.asarray(values, dtype=np.float64), self.nnz))

    def matrix_of_data(self, data):
        """The CSR matrix of the values ``data`` (nnz,) summed into this pattern's places."""
        return sp.csr_matrix((data, self.indices, self.indptr), shape=(self.n, self.n))


def upwind_advection_operator(mesh, mass_flux, specific_heat, contact_flux=None, boundary_flux=None,
                              held_temperature=None, pattern=None):
    """Advection matrix A (M, M) [W/K] and source (M,) [W] of the upwind enthalpy inflow into FLUID cells.

    For each channel c with mass flow rate :math:`\\dot m_c` [kg/s] (positive from
    ``face_cells[channel_face[c], 0]`` to ``[.., 1]``), and each contact channel k (``contact_flux``
    (K,), positive from the cell of ``mesh.contact_channel_vp[k, 0]`` to that of ``[k, 1]``), upwind
    cell u and downwind cell w:

    .. math:: C_w \\, dT_w/dt \\mathrel{+}= |\\dot m| \\, c_{p,u} (T_u - T_w)

    (``specific_heat`` (M,) [J/(kg K)]). Through a boundary face j (``boundary_flux`` (G,), positive
    OUT of the specimen) fluid enters (:math:`\\dot m_j < 0`) with the enthalpy of the face's held
    temperature ``held_temperature[j]`` where that is finite, else of its own cell (no term):

    .. math:: C_c \\, dT_c/dt \\mathrel{+}= |\\dot m_j| \\, c_{p,c} (T_{f,j} - T_c)

    and leaves at its cell's temperature (no term). This is the conservative upwind enthalpy flux
    :math:`\\sum \\dot m c_p T_{up}` of eq. 4 wherever the mass fluxes of a pore balance
    (incompressible flow), and keeps a uniform temperature uniform when they do not.
    Returns ``(A, source)``: the net heat gained by cell i by advection is ``(source - A @ T)[i]``;
    A on the fixed pattern of :class:`AdvectionPattern` (``pattern``: the mesh's, if kept), with
    explicit zeros where a channel's other direction would be. One phase (or the homogenised
    mixture); :func:`phase_advection_operator` sums phases that each flow their own way.
    """
    return phase_advection_operator(mesh, [AdvectedPhase(specific_heat, mass_flux, contact_flux, boundary_flux)],
                                    held_temperature, pattern)


def phase_advection_operator(mesh, phases, held_temperature=None, pattern=None, inflow=False):
    """:func:`upwind_advection_operator` summed over ``phases``
    (:class:`~solvers.thermal.properties.AdvectedPhase`), each upwinded by the direction of its own flux.

    Phase k adds :math:`|\\dot m_{k,c}|\\, c_{p,k,u_k} (T_{u_k} - T_{w_k})` to its downwind cell
    :math:`w_k` of channel c, and the enthalpy :math:`|\\dot m_{k,j}|\\, c_{p,k,c} T_{f,j}` of its
    inflow through a held boundary face j; liquid and gas through one channel may go opposite ways.
    With the phases' own specific heats this is the enthalpy flux
    :math:`\\sum_k \\dot m_k c_{p,k} T_{u_k}` the capacity inflow of
    :func:`~solvers.thermal.properties.phase_capacity_inflow` belongs to (a mixture c_p with the total
    flux misbooks it when the phases move at different rates). Values of all phases are summed on the
    pattern's places before one assembly; one phase gives :func:`upwind_advection_operator`'s matrix.
    ``inflow``: also return the phases' capacity inflow, from the same passes
    (:func:`~solvers.thermal.properties.phase_capacity_inflow` bit for bit), as a third value."""
    pattern = AdvectionPattern(mesh) if pattern is None else pattern
    values, source, total = None, np.zeros(pattern.n), None
    held = None
    if len(phases) == 1:  # one phase: its values summed into the pattern's places in the same pass
        phase = phases[0]
        if phase.boundary is not None and len(phase.boundary):
            held = (np.full(len(phase.boundary), np.nan) if held_temperature is None
                    else np.asarray(held_temperature, dtype=np.float64))
        d = np.zeros(pattern.n) if inflow else None
        matrix = pattern.matrix_of_data(_upwind_values(mesh, pattern, phase, held, source, d, places=True))
        return (matrix, source, d) if inflow else (matrix, source)
    for phase in phases:
        if held is None and phase.boundary is not None and len(phase.boundary):
            held = (np.full(len(phase.boundary), np.nan) if held_temperature is None
                    else np.asarray(held_temperature, dtype=np.float64))
        d = np.zeros(pattern.n) if inflow else None
        v = _upwind_values(mesh, pattern, phase, held, source, d)
        values = v if values is None else values + v
        if inflow:
            total = d if total is None else total + d  # summed as phase_capacity_inflow sums the phases
    if values is None:
        values = np.zeros(4 * len(pattern.cell_a) + len(mesh.boundary_cell))
    if inflow:
        return pattern.matrix(values), source, np.zeros(pattern.n) if total is None else total
    return pattern.matrix(values), source


def _upwind_values(mesh, pattern, phase, held, source, inflow=None, places=False):
    """The values of one phase in the order of :class:`AdvectionPattern`; its inflow enthalpy is added to
    ``source`` (one compiled pass, :func:`~solvers.thermal.advection_kernels.upwind_values_kernel`, the
    values of the former array form bit for bit); ``inflow`` (M,) zeros, if given, receive the phase's
    capacity inflow (:func:`~solvers.thermal.properties.capacity_inflow`'s). ``places``: the values
    summed into the pattern's places instead (``pattern.matrix``'s data, from
    :func:`~solvers.thermal.advection_kernels.upwind_data_kernel`: the same bit for bit)."""
    empty = np.zeros(0)
    channel = empty if phase.channel is None else np.asarray(phase.channel, dtype=np.float64)
    contact = empty if phase.contact is None or not len(phase.contact) else np.asarray(phase.contact, dtype=np.float64)
    with_boundary = phase.boundary is not None and len(phase.boundary) > 0
    boundary = np.asarray(phase.boundary, dtype=np.float64) if with_boundary else empty
    args = (pattern.cell_a, pattern.cell_b, pattern.n_face, channel, contact,
            np.asarray(phase.specific_heat, dtype=np.float64), np.asarray(mesh.boundary_cell),
            boundary, held if with_boundary else empty, source, with_boundary, empty if inflow is None else inflow)
    if places:
        return upwind_data_kernel(*args, pattern.position, pattern.nnz)
    return upwind_values_kernel(*args)
