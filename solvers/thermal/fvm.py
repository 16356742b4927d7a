"""Backend ``thermal.fvm``: cell-centred finite volumes of the energy equation on the shared mesh.

One unknown per tetrahedron (SOLID and FLUID alike), :math:`C_i dT_i/dt = s_i - (K T)_i`:

- conduction in every cell, two-point flux with harmonic face conductance plus (by default) the
  least-squares non-orthogonal correction (:mod:`solvers.thermal.finite_volume_operator`);
- the correction limited to a monotone one by default (:mod:`solvers.thermal.limited_correction`):
  each step bounded by a two-point backward-Euler step, so no new extrema at any conductivity
  contrast and step, with every time scheme;
- in FLUID cells, the homogenised pore fluid (paper eq. 4–7) and, when advection is on, upwind
  advection of enthalpy through channels and contact channels (each phase of a two-phase network by
  its own flux and specific heat), and the enthalpy of the fluid that enters through a boundary
  face: at the face's held temperature where it has one, else at its cell's (no term); no advection matrix at all when every flux is zero; optionally TVD face
  temperatures on the channels (:mod:`solvers.thermal.tvd_advection`);
- boundary conditions per specimen face; theta or TR-BDF2 time stepping
  (:mod:`solvers.thermal.time_scheme`), residual-checked solves (:mod:`solvers.thermal.linear_solvers`).
"""

from __future__ import annotations

import copy

import numpy as np

from solvers.thermal.component_base import ThermalComponentBase
from solvers.thermal.advection_operator import AdvectionPattern, phase_advection_operator
from solvers.thermal.finite_volume_operator import (
    FLUX,
    TEMPERATURE,
    boundary_face_conditions,
    cell_heights,
    conduction_parts,
    geometry_lag,
    least_squares_gradient,
)
from solvers.thermal.limited_correction import CorrectionLimiter
from solvers.thermal.tvd_advection import TvdCorrection


class FiniteVolumeHeat(ThermalComponentBase):
    """The ``thermal.fvm`` component (see :func:`solvers.thermal.create_fvm`)."""

    backend = "fvm"
    _cell_unknowns = True

    def _conduction(self, kind, value):
        """``(parts, limiter)``: the conduction operator and (monotone correction) the limiter without
        advection, rebuilt only when the mesh, its nodes or the cell conductivities change (the pore
        water's density changes only the heat capacity, the fluxes only the advection matrix)."""
        mesh, opt = self.mesh, self.options
        cached = getattr(self, "_conduction_cache", None)
        if cached is not None and cached[0] is mesh and np.array_equal(cached[2], self.lam) \
                and (cached[1] is mesh.nodes or self._geometry_lag_holds(cached[4])):
            return cached[3][0], cached[3][1]
        geometry, reference = mesh, None
        pending, self._pending_geometry = getattr(self, "_pending_geometry", None), None
        if pending is not None and pending[0].shape == mesh.nodes.shape and np.array_equal(pending[1], self.lam):
            # restored: the operator the saved run had, at the nodes it was built at, while the lag holds
            reference = (pending[0], cell_heights(pending[0], mesh.cells))
            if self._geometry_lag_holds(reference):
                geometry = copy.copy(mesh)  # the mesh's arrays are replaced, never changed, by a move
                geometry.move_nodes(pending[0], 1.0)
            else:
                reference = None
        if reference is None and opt.geometry_tolerance > 0:
            # the nodes the geometry is taken at, and each cell's smallest altitude there (the lag's scale)
            reference = (mesh.nodes.copy(), cell_heights(mesh.nodes, mesh.cells))
            geometry = copy.copy(mesh)  # this geometry, for what is built from it later (the TVD gradients)
        parts = conduction_parts(geometry, self.lam, kind, value, opt.nonorthogonal_correction)
        self.operator_builds = getattr(self, "operator_builds", 0) + 1
        # the monotone limiter bounds the non-orthogonal correction and the TVD correction alike
        tvd = self.advection and opt.advection_scheme != "upwind"
        limited = opt.correction_limiter == "monotone" and (opt.nonorthogonal_correction or tvd)
        # the repair keeps the corrected step where it is in bounds (accurate: 0.467 K on the §3 bar against
        # 1.418 K with flux-corrected transport), but it bounds only what it is given: the TVD step (part of
        # it explicit) overshoots by 25 mK at Pe 1.7e6 and Crank-Nicolson's undamped stiff modes ring within
        # the bounds on slivers; there flux-corrected transport against the two-point backward-Euler step
        # keeps them bounded and damped (tests/extremes/test_peclet.py, test_degenerate_geometry.py)
        method = "fct" if tvd or opt.scheme == "crank_nicolson" else "repair"
        limiter = CorrectionLimiter(parts, None, cells=mesh.cells, n_nodes=len(mesh.nodes),
                                    method=method) if limited else None
        self._conduction_cache = (mesh, mesh.nodes, self.lam.copy(), [parts, limiter], reference, geometry)
        return parts, limiter

    def _operator_kept_through_move(self) -> bool:
        """Whether :meth:`_conduction` would give the last build's operator at the moved nodes: built on this
        mesh at these conductivities, and these nodes its own or within its geometry lag (the advection
        matrix follows from the fluxes and the fluid state alone, :meth:`_build_key`)."""
        cached = getattr(self, "_conduction_cache", None)
        if cached is None or cached[0] is not self.mesh or getattr(self, "_pending_geometry", None) is not None \
                or not np.array_equal(cached[2], self.lam):
            return False
        return cached[1] is self.mesh.nodes or self._geometry_lag_holds(cached[4])

    def _geometry_state(self):
        """The nodes (N, 3) and cell conductivities (M,) the kept operator was built at while it is kept
        through moves (``thermal.geometry_tolerance`` > 0), else None: a restored run builds its operator
        there, so that it steps as the saved run did."""
        pending = getattr(self, "_pending_geometry", None)
        if pending is not None:
            return {"nodes": pending[0].copy(), "lam": pending[1].copy()}
        cached = getattr(self, "_conduction_cache", None)
        if cached is None or cached[4] is None or cached[0] is not self.mesh:
            return None
        return {"nodes": cached[4][0].copy(), "lam": cached[2].copy()}

    def _restore_geometry(self, state) -> None:
        self._pending_geometry = None
        if state is None:
            return
        now = self._geometry_state()
        if now is not None and now["nodes"].shape == state["nodes"].shape and np.array_equal(now["nodes"], state["nodes"]) \
                and np.array_equal(now["lam"], state["lam"]):
            return  # the kept operator is the saved run's
        self._conduction_cache = None
        self._pending_geometry = (np.array(state["nodes"], dtype=np.float64), np.array(state["lam"], dtype=np.float64))

    def _geometry_lag_holds(self, reference) -> bool:
        """Whether the operator built at the nodes of ``cached`` still serves the moved nodes: the
        largest node displacement since it was built, relative to the smallest altitude of each cell it
        touches (:func:`~solvers.thermal.finite_volume_operator.geometry_lag`), is within
        ``thermal.geometry_tolerance``. The capacities follow the moved volumes regardless, so the energy
        balance is exact either way; the lag changes only the face conductances and the correction's
        geometry, by the relative displacement (YADE's FlowEngine likewise keeps its triangulation and
        its conductances for ``meshUpdateInterval`` iterations)."""
        tol = self.options.geometry_tolerance
        if not tol > 0 or reference is None or reference[0].shape != self.mesh.nodes.shape:
            return False
        # the lag of these nodes from this reference, kept while both are the same arrays (a move replaces the
        # mesh's nodes, never changes them in place): max_dt after a move and the build after the receive
        # that follows it ask for the same lag
        mesh, kept = self.mesh, getattr(self, "_lag_kept", None)
        if kept is None or kept[0] is not mesh.nodes or kept[1] is not reference[0] or kept[2] is not mesh.cells \
                or kept[3] is not reference[1]:
            lag = geometry_lag(mesh.nodes, reference[0], mesh.cells, reference[1])
            kept = self._lag_kept = (mesh.nodes, reference[0], mesh.cells, reference[1], lag)
        self.geometry_lag = kept[4]
        return self.geometry_lag <= tol

    def _tvd_gradient(self, kind, value):
        """The least-squares gradient map ``(Gmat, g0)`` of the TVD correction (with its Dirichlet
        values), kept with the conduction operator it belongs to."""
        store = self._conduction_cache[3]
        if len(store) == 2:
            gamma = np.where(kind == FLUX, value, 0.0)
            gmat, g0, w_d = least_squares_gradient(self._conduction_cache[5], kind, gamma, self.lam)  # its geometry
            dirichlet = np.flatnonzero(kind == TEMPERATURE)
            k3 = np.arange(3)
            np.add.at(g0, (3 * self.mesh.boundary_cell[dirichlet][:, None] + k3).ravel(), (w_d * value[dirichlet][:, None]).ravel())
            store.append((gmat, g0))
        return store[2]

    def _assemble(self):
        mesh, opt = self.mesh, self.options
        kept = getattr(self, "_boundary_kept", None)  # per boundary face, kept while the mesh and the options are
        if kept is None or kept[0] is not mesh or kept[1] is not mesh.boundary_tag or kept[2] is not opt.boundary:
            kept = self._boundary_kept = (mesh, mesh.boundary_tag, opt.boundary, *boundary_face_conditions(mesh, opt.boundary))
        kind, value = kept[3], kept[4]
        parts, limiter = self._conduction(kind, value)
        k_mat, source = parts.linear_matrix()
        advection = None
        phases = self.advected_phases() if self.advection else []
        if any(f is not None and np.any(f) for phase in phases for f in phase[1:]):
            held = np.where(kind == TEMPERATURE, value, np.nan)
            pattern = getattr(self, "_advection_pattern", None)
            if pattern is None or not pattern.fits(mesh):
                pattern = self._advection_pattern = AdvectionPattern(mesh)
            advection = phase_advection_operator(mesh, phases, held, pattern, inflow=self.conservative)
            if self.conservative:  # the capacity inflow of these fluxes from the same passes, for the step (_advance)
                self._inflow, advection = (tuple(a for phase in phases for a in phase), advection[2]), advection[:2]
            k_mat, source = (k_mat, advection[0]), source + advection[1]  # K as the pair (summed by the time scheme)
        if limiter is not None:
            limiter = limiter.with_advection(advection)
        self._explicit = None
        channels = [(p.channel, p.specific_heat) for p in phases if p.channel is not None and np.any(p.channel)]
        if advection is not None and opt.advection_scheme != "upwind" and channels:
            self._explicit = TvdCorrection(mesh, channels, self._tvd_gradient(kind, value), opt.advection_scheme)
        return self.rho_c * mesh.volumes, k_mat, source, limiter

    def _cell_values(self, u):
        return u.copy()

    def _unknowns_from_cells(self, t_cell):
        return np.array(t_cell, dtype=np.float64)

    def _capacity_of_unknowns(self):
        return self.rho_c * self.mesh.volumes

    def _moved_capacity(self):
        """Cell capacities at the moved mesh; the properties follow (each sphere's density, each pore's
        and each sphere-less solid cell's mass factor)."""
        self.lam, self.rho_c, self.cp = self._cell_properties()
        return self._capacity_of_unknowns()

    def _system_capacity(self):
        """The cell capacities the next build gives (:meth:`_assemble`), its properties kept for it."""
        self.lam, self.rho_c, self.cp = self._next_properties = self._cell_properties()
        return self.rho_c * self.mesh.volumes

    def _unknown_points(self):
        return self.mesh.centroids
