"""What the finite-volume and finite-element thermal components share: options, the fields they
read and write, material properties per cell (solvers/thermal/cell_properties.py), the time scheme,
exchange, state, a moving mesh and remeshing (solvers/thermal/remesh.py) and what advection carries
(solvers/thermal/phase_advection.py).

A backend supplies four methods over its unknowns u (cell or node temperatures [K]):
``_assemble() -> (capacity, K, s, limiter)`` (a monotone
:class:`~solvers.thermal.limited_correction.CorrectionLimiter` or None), ``_cell_values(u)``, ``_unknowns_from_cells(T_cell)`` and
``_capacity_of_unknowns()``; and optionally ``_unknown_points()`` (their coordinates, for the
nested-dissection order of sparse LU factors).

**A moving mesh** (``mesh.move_nodes`` replaces ``mesh.nodes`` and ``mesh.volumes``; detected by
identity, so free of cost): the material keeps its mass, so its heat capacity. A sphere of the
packing keeps its mass through its density (:func:`solvers.thermal.properties.solid_density_factor`);
a pore keeps its fluid mass until the pore network sends the next fluid state (a density factor
:math:`V_{ref} / V` on its fluid, :math:`V_{ref}` the pore's volume when that state came), and a solid
cell of a mesh without spheres keeps its own mass (the same factor, :math:`V_{ref}` its initial
volume). A pore or such a cell so keeps its temperature; a sphere's heat is redistributed over its
cells, its total kept and each cell within the range of the sphere's old temperatures
(:func:`solvers.thermal.move.redistribute_group_heat`), so the total energy is conserved to round-off
and no temperature leaves the range it had before the move. The new capacities come first, at the
pore fluid the system was built with; the operator is rebuilt from
the current node positions once, when the step needs it (after the receive that follows the move,
so the move and the new fluxes make one assembly; an unconditionally stable scheme's ``max_dt``
needs none).
"""

from __future__ import annotations

import logging

import numpy as np

from cosim.component import StepTooLargeError
from cosim.mesh import FLUID
from cosim.wiring import SwitchedReads
from solvers.thermal.advection_kernels import same_values
from solvers.thermal.declaration import FLUID_FIELDS, FLUX_FIELDS, PHASE_FLUX_FIELDS
from solvers.thermal.linear_solvers import JACOBI_CONTRACTION
from solvers.thermal.move import fit_group_heat, redistribute_group_heat
from solvers.thermal.options import ThermalOptions, resolve_fluid
from solvers.thermal.properties import particle_solid_volumes
from solvers.thermal.cell_properties import CellPropertiesMixin
from solvers.thermal.phase_advection import PhaseAdvectionMixin
from solvers.thermal.remesh import RemeshMixin
from solvers.thermal.step_reuse import StepReuseMixin
from solvers.thermal.time_scheme import TimeScheme

log = logging.getLogger(__name__)

class ThermalComponentBase(CellPropertiesMixin, RemeshMixin, PhaseAdvectionMixin, StepReuseMixin, SwitchedReads):
    """The Component contract for heat transfer; see :mod:`solvers.thermal`."""

    name = "thermal"
    backend = ""
    #: whether the unknowns are the cells (a move redistributes each sphere's heat over its cells)
    _cell_unknowns = False

    def __init__(self, options: ThermalOptions, context=None):
        self.options = options = resolve_fluid(options, context)  # one water: the scene's [fluids]
        self.context = context
        if options.backend is not None and options.backend != self.backend:
            raise ValueError(f"thermal.backend = {options.backend!r} given to the {self.backend!r} factory")
        # advection and the fluid state from the pore network: read when the coupler finds a writer
        # (cosim.wiring), unless the option says true or false
        self._set_switches({"advection": (options.advection, FLUX_FIELDS),
                            "fluid_from_hydraulics": (options.fluid_from_hydraulics, FLUID_FIELDS)})
        self.writes = frozenset({"cell.temperature", "particle.temperature"})
        self._phase_reads = frozenset()  # the per-phase fluxes connected (a two-phase network publishes them)
        self.time = 0.0
        self.mesh = None
        self._scheme = TimeScheme(options.scheme, options.linear_solver, component=f"thermal.{self.backend}")
        for solver in (self._scheme.solver, self._scheme.low_solver):  # a strongly diagonal step matrix (a tiny
            solver.jacobi_below = JACOBI_CONTRACTION                    # step) is solved without its LU
        self._fluid_state = None  # (liquid_fraction, liquid_density, gas_density) per VP, or None: constants
        self._fluxes = {}  # name -> mass flux array, of FLUX_FIELDS
        self._dirty = True
        self._keep_heat = False  # after a remesh: the next rebuild (the pore fluid received) keeps each unknown's heat
        self._remesh_fluid_heat = None  # after a remesh by body: the old fluid heat [J] the pores are fitted to
        self._hosts = None  # after a remesh: where the spheres that have no solid cells are (solvers/thermal/remesh.py)
        # the conservative step (_advance): the heat capacities the temperatures u are at, for the array u they
        # were taken with (another u, set by initialize, a restore, a remesh or a rescale keeping heat, is at
        # the capacities of the operator built for it), and the capacity inflow of the last fluxes
        self._heat_capacity = self._heat_capacity_of = None
        self._inflow = None
        self._exchanged = False  # whether the initial exchange's receive has happened

    # --- reads -----------------------------------------------------------------------------

    @property
    def optional_reads(self) -> frozenset[str]:
        """The switches' unset fields (:class:`cosim.wiring.SwitchedReads`) and, unless advection is off,
        the per-phase mass fluxes (read with advection where a component publishes them)."""
        extra = frozenset(PHASE_FLUX_FIELDS) if self._switches["advection"][0] is not False else frozenset()
        return super().optional_reads | extra

    def connect(self, connected) -> None:
        super().connect(connected)
        self._phase_reads = frozenset(PHASE_FLUX_FIELDS) & frozenset(connected) if self.advection else frozenset()
        self._update_reads()

    def _update_reads(self) -> None:
        super()._update_reads()
        if self.advection and getattr(self, "_phase_reads", None):
            self.reads = self.reads | self._phase_reads

    # --- properties ------------------------------------------------------------------------

    @property
    def n_particles(self) -> int:
        specimen = getattr(self.context, "specimen", None)
        if specimen is not None:
            return int(specimen.n_particles)
        return max(1, int(self.mesh.cell_particle.max()) + 1) if self.mesh.n_cells else 1

    # --- the contract ----------------------------------------------------------------------

    def initialize(self, mesh, fields) -> None:
        self.mesh = mesh
        # a step matrix that changes with the received fields at every step (the fluxes advected, the pore
        # water's heat capacity) is solved by refinement with kept factors anyway: those factors are kept
        # in float32 (SingleLU, refined in float64: cheaper solves at the same rates); a constant system
        # keeps float64 factors and its direct solves
        for solver in (self._scheme.solver, self._scheme.low_solver):
            solver.single_precision = bool(self.advection or self.fluid_from_hydraulics)
        # on a packing mesh, each sphere's solid volume at which the materials' densities hold (the
        # sphere keeps its mass after); a mesh without spheres keeps rho c_p per volume
        packing = getattr(mesh, "sphere_radii", None) is not None and np.any(mesh.cell_kind != FLUID)
        self._reference_volumes = particle_solid_volumes(mesh) if packing else None
        self._cell_reference_volumes = self._initial_cell_reference_volumes()
        self._geometry = (mesh.nodes, mesh.volumes)
        self.receive(fields)
        self._rebuild()
        if fields is not None and "cell.temperature" in fields:
            self.u = self._unknowns_from_cells(np.asarray(fields["cell.temperature"], dtype=np.float64))
        else:
            self.u = self._unknowns_from_cells(np.full(mesh.n_cells, self.options.initial_temperature))
        self._hosts = self._initial_hosts()  # the spheres without solid cells: read where they are (remesh.py)
        self._exchanged = False  # the initial exchange's receive is still to come
        if fields is not None and fields.size("cell") == mesh.n_cells and fields.size("particle") is not None:
            self.publish(fields)  # initial values for whoever reads them before the first exchange

    def _rebuild(self) -> None:
        # the cell properties taken for this build already (:meth:`_scale_before_build`), else now
        props, self._next_properties = getattr(self, "_next_properties", None), None
        self.lam, self.rho_c, self.cp = props if props is not None else self._cell_properties()
        capacity, k_mat, source, limiter = self._assemble()
        # the unknowns' points only if a factorisation needs them (a step split-solved or refined does not)
        self._scheme.set_system(capacity, k_mat, source, limiter, getattr(self, "_explicit", None), self._unknown_points)
        self._unknown_capacity = self._capacity_of_unknowns()
        self._built_from = self._build_key()  # (what a move alone keeps: _operator_kept)
        self._inflow_taken = None
        self._dirty = False

    def _refresh(self, operator: bool = True) -> None:
        """Bring the system up to date: a move of the mesh first (each unknown keeps its heat, at the
        pore fluid the system was built with), then, with ``operator``, the operator if the mesh moved
        or what it is built from changed (one assembly for both)."""
        self._take_move()
        if self._dirty and operator:
            if self._keep_heat:  # the first fluid state after a remesh: the remeshed heat content holds
                self._rebuild_keeping_heat()
            else:
                self._rebuild()

    def _move_pending(self) -> bool:
        """Whether the mesh moved since the last move taken (its nodes or volumes are new arrays)."""
        return self.mesh.nodes is not self._geometry[0] or self.mesh.volumes is not self._geometry[1]

    def _take_move(self) -> None:
        """Take a move of the mesh not taken yet (at the pore fluid the system was built with)."""
        if self._move_pending():
            self._geometry = (self.mesh.nodes, self.mesh.volumes)
            self._keep_heat_through_move()

    def _keep_heat_through_move(self) -> None:
        """The temperatures at the capacities of the moved mesh (the backend's :meth:`_moved_capacity`;
        the operator is assembled later, once, with whatever the next receive brings): with cell
        unknowns each sphere's heat is redistributed over its solid cells and every other cell keeps
        its heat (:func:`solvers.thermal.move.redistribute_group_heat`: energy exact, every
        temperature in its old range); otherwise each unknown keeps its heat,
        :math:`u_i \\leftarrow u_i C_i^{old} / C_i^{new}`. A backend without :meth:`_moved_capacity`
        rebuilds keeping the heat."""
        new = self._moved_capacity()
        if new is None:
            self._rebuild_keeping_heat()
            return
        group, n_groups, members = self._move_groups(len(new))
        self.u = redistribute_group_heat(self.u, self._unknown_capacity, new, group, n_groups, members)
        self._unknown_capacity = new
        # the temperatures are at the moved capacities (the conservative step starts from them)
        self._heat_capacity, self._heat_capacity_of = new, self.u
        self._dirty = True

    def _moved_capacity(self):
        """The unknowns' heat capacity (N,) [J/K] at the current nodes, with the cell properties updated
        to them and the operator left for the next rebuild; None where only a rebuild gives it."""
        return None

    def _rebuild_keeping_heat(self) -> None:
        """Rebuild, each unknown keeping its heat: :math:`u_i \\leftarrow u_i C_i^{old} / C_i^{new}`."""
        old = self._unknown_capacity
        before = self.u
        self._rebuild()
        new = self._capacity_of_unknowns()
        keep = (old > 0) & (new > 0)
        self.u = np.where(keep, self.u * old / np.where(keep, new, 1.0), self.u)
        self._keep_heat = False
        fluid_heat, self._remesh_fluid_heat = self._remesh_fluid_heat, None
        if fluid_heat is not None and self._cell_unknowns and len(new) == self.mesh.n_cells:  # after a remesh
            fluid = self.mesh.fluid_cells
            self.u[fluid] = fit_group_heat(before[fluid], new[fluid], np.zeros(len(fluid), dtype=np.int64),
                                           np.array([fluid_heat]))

    def _unknown_points(self):
        """Coordinates (N, 3) [m] of the unknowns (for the ordering of sparse LU factors), or None."""
        return None

    def stability_limit(self) -> float:
        """The explicit stability limit [s] (inf for implicit schemes) of the system brought up to date, its
        operator as it is (with the capacity inflow of the last step, :meth:`_take_inflow`, until a new build)."""
        self._refresh()
        return self._scheme.explicit_limit()

    def max_dt(self) -> float:
        scheme = self._scheme
        if scheme.scheme == "tr_bdf2" or scheme.theta >= 0.5:  # unconditionally stable: no operator needed yet
            self._refresh(operator=False)  # (a move of the mesh is taken at the fluid state it happened in)
            return np.inf
        self._take_move()
        if self._dirty and self._operator_kept():
            # the mesh only moved since the system was built, and a build now would give the same operators
            # (the next receive brings the step's fluxes, and the step builds with them): Gershgorin's limit
            # of the kept operators (a new system has no inflow) at the moved capacities, the value a build
            # now would give, without the build
            return self.options.safety * scheme.explicit_limit(self._unknown_capacity, inflow=False)
        return self.options.safety * self.stability_limit()

    def step(self, dt: float) -> None:
        if not dt > 0:
            raise ValueError(f"thermal.{self.backend}: dt must be positive, got {dt!r}")
        scaled = self._scale_before_build(dt)
        self._refresh()
        if not self._scheme.allows(dt, 1e-12):  # (dt > stability_limit() * (1 + 1e-12))
            limit = self.stability_limit()
            raise StepTooLargeError(
                f"thermal.{self.backend}: an explicit step of {dt:.6g} s exceeds the stability limit of "
                f"{limit:.6g} s (Fourier/advection); take steps of at most max_dt() = {self.max_dt():.6g} s or "
                f"set thermal.scheme = 'implicit'"
            )
        self._keep_heat = False  # the step is taken with the fluid received (a later change of it does not keep heat)
        self._remesh_fluid_heat = None
        try:
            self.u = self._advance(self.u, dt, scaled=True) if scaled else self._advance(self.u, dt)  # (fem: no scale)
        finally:
            self._next_properties = None
        self.time += dt

    @property
    def conservative(self) -> bool:
        """Whether the step takes the conservative form of the fluid's energy equation: with advection and
        the pore fluid's state from the network, whose masses change by the net inflow of the fluxes
        advected with (with constant capacities the temperature form is the conservative one where the
        fluxes balance, and keeps a uniform temperature uniform where they do not). The capacities move
        to the received water's in the first step after a receive; further sub-steps of the same macro
        step start from those, with the same capacity inflow (still conservative; a uniform temperature
        then drifts by the second order of the capacity change, and the first sub-step's deviation is
        undone by the later ones)."""
        return bool(self.advection and self.fluid_from_hydraulics and self._fluid_state is not None)

    def _state_capacity(self):
        """The heat capacities [J/K] the temperatures ``self.u`` are at (module docstring of
        :mod:`solvers.thermal.time_scheme`): those the last step ended with, else the operator's."""
        if self._heat_capacity is not None and self._heat_capacity_of is self.u:
            return self._heat_capacity
        return self._scheme.capacity

    def _advance(self, u, dt, scaled=False):
        """One step of the time scheme; in the conservative form from the capacities u is at to the
        operator's (the pore water the network holds at the step's end) with the capacity inflow of the
        fluxes, so that :math:`\\sum C u` changes by the boundary terms alone (exactly). ``scaled``: the
        fluxes' moved-mass scale was taken before the build (:meth:`_scale_before_build`)."""
        scheme = self._scheme
        if not self.conservative:
            scheme.set_inflow(None)
            x = scheme.step(u, dt)
        else:
            c0 = self._state_capacity() if u is self.u else scheme.capacity
            if (scheme.scheme == "tr_bdf2" or scheme.theta >= 0.5) and not scaled:
                self._advect_moved_mass(c0, dt)
            self._take_inflow()
            x = scheme.step(u, dt, start_capacity=None if c0 is scheme.capacity else c0)
        self._heat_capacity, self._heat_capacity_of = scheme.capacity, x
        return x

    def receive(self, fields) -> None:
        if fields is None:
            return
        if self.fluid_from_hydraulics and all(name in fields for name in FLUID_FIELDS):
            received = [fields[name] for name in FLUID_FIELDS]  # compared first, copied if new
            old = self._fluid_state
            if old is None or not all(same_values(a, b) for a, b in zip(old, received)):
                state = tuple(np.array(a, dtype=np.float64) for a in received)
                if getattr(self, "u", None) is not None:
                    self._take_move()  # a move before it is taken at the pore fluid it happened in
                if self._exchanged and old is not None and self.advection and not self._keep_heat \
                        and (self._heat_capacity is None or self._heat_capacity_of is not self.u):
                    # the temperatures are at the capacities of the pore water received before (not built
                    # yet, e.g. the initial exchange's): build them, so that the next step starts from them
                    # (after a remesh they are at none yet: the rebuild with the pores' state received keeps
                    # each cell's heat, _rebuild_keeping_heat, also in a retry or a restart of that step)
                    self._refresh()
                    self._heat_capacity, self._heat_capacity_of = self._scheme.capacity, self.u
                self._fluid_state = state
                # the new fluid state holds the pore's fluid mass at its current volume
                ref = getattr(self, "_cell_reference_volumes", None)
                if ref is not None and len(ref) == self.mesh.n_cells:
                    fluid = self.mesh.fluid_cells  # (the FLUID cells, in order)
                    ref[fluid] = self.mesh.volumes[fluid]
                self._dirty = True
        if self.advection:
            for name in FLUX_FIELDS + PHASE_FLUX_FIELDS:
                if name not in fields:
                    continue
                flux = fields[name]
                old = self._fluxes.get(name)
                if old is None or not same_values(flux, old):
                    self._fluxes[name] = np.array(flux, dtype=np.float64)
                    self._flux_scale = 1.0  # new rates: scaled again at the first step from a new pore state
                    self._dirty = True
        # the first receive after initialize (the initial exchange's) gives the pore water the initial
        # temperatures are at: the operator is built with it now (a move of the mesh before the first
        # step rescales from its capacities); a later change of it is a change over the next step
        started = getattr(self, "u", None) is not None
        if started and not self._exchanged:
            self._refresh()
        self._exchanged = started

    def publish(self, fields) -> None:
        t_cell = self.cell_temperature()
        fields["cell.temperature"] = t_cell
        if fields.size("particle") is None:
            raise ValueError("thermal: the FieldStore has no particle count; set_size('particle', P) first")
        fields["particle.temperature"] = self.sphere_temperatures(t_cell)  # (a sphere without solid cells: remesh.py)

    def save_state(self) -> object:
        # the heat capacity of the unknowns at the last rebuild (with the fluid properties received
        # then): the next move of the mesh rescales the temperatures from it (each unknown keeps its heat)
        fluid = None if self._fluid_state is None else [np.array(a) for a in self._fluid_state]
        # the matrices of the kept factorisations: changed matrices are solved by refinement with them, so a
        # restored run must go on with the same factors to step bit-identically
        return {"u": self.u.copy(), "time": self.time, "capacity": np.array(self._unknown_capacity), "fluid": fluid,
                "reference_volumes": None if self._reference_volumes is None else self._reference_volumes.copy(),
                "cell_reference_volumes": self._cell_reference_volumes.copy(),
                "solvers": self._scheme.solver_state(), "keep_heat": self._keep_heat,
                "remesh_fluid_heat": self._remesh_fluid_heat,
                # where the spheres without solid cells since a remesh are (their temperature follows it)
                "hosts": None if self._hosts is None else {k: v.copy() for k, v in self._hosts.items()},
                # the heat capacities the temperatures are at (the conservative step starts from them)
                "heat_capacity": self._heat_capacity.copy() if self._heat_capacity_of is self.u else None,
                "exchanged": self._exchanged,
                # a move of the mesh not taken yet (the DEM moved it after this step): u and the capacity
                # above are at the nodes before it, and the restored component takes it as this one would
                "move_pending": self.mesh is not None and self._move_pending(),
                # where the operator kept through moves of the mesh was built (thermal.geometry_tolerance)
                "geometry": self._geometry_state()}

    def restore_state(self, state) -> None:
        self.u = state["u"].copy()
        self.time = state["time"]
        self._keep_heat = bool(state.get("keep_heat", False))
        self._remesh_fluid_heat = state.get("remesh_fluid_heat")
        if "hosts" in state:  # (a state saved before hosts were kept: those of initialize)
            hosts = state["hosts"]
            self._hosts = None if hosts is None else {k: np.array(v) for k, v in hosts.items()}
        self._exchanged = bool(state.get("exchanged", True))
        heat = state.get("heat_capacity")
        self._heat_capacity = None if heat is None else np.array(heat, dtype=np.float64)
        self._heat_capacity_of = None if heat is None else self.u
        if state.get("reference_volumes") is not None:
            self._reference_volumes = np.array(state["reference_volumes"], dtype=np.float64)
        if state.get("cell_reference_volumes") is not None:
            self._cell_reference_volumes = np.array(state["cell_reference_volumes"], dtype=np.float64)
        fluid = state.get("fluid")
        if fluid is not None and (self._fluid_state is None
                                  or any(not np.array_equal(a, b) for a, b in zip(fluid, self._fluid_state))):
            self._fluid_state = tuple(np.array(a) for a in fluid)  # the pore fluid the operator was built with
            self._dirty = True  # rebuilt at the next refresh
        if state.get("capacity") is not None:  # the next move of the mesh rescales from it, as the run would
            self._unknown_capacity = np.array(state["capacity"])
        if self.mesh is not None:  # the state is that of the mesh as it is now (a coupler restores the nodes first):
            self._geometry = (self.mesh.nodes, self.mesh.volumes)  # no move to take, unless the saved run had one
            if state.get("move_pending", False):  # pending: taken from the saved capacity at the next refresh
                self._geometry = (None, None)
        self._scheme.restore_solver_state(state.get("solvers"))
        self._restore_geometry(state.get("geometry"))

    def _geometry_state(self):
        """Where a backend's operator kept through moves of the mesh was built (data), or None."""
        return None

    def _restore_geometry(self, state) -> None:
        """Build the next operator where :meth:`_geometry_state` says (a backend keeping one through moves)."""

    # --- diagnostics -----------------------------------------------------------------------

    def cell_temperature(self) -> np.ndarray:
        """Cell temperatures (M,) [K]."""
        return self._cell_values(self.u)

    def energy(self) -> float:
        """Total thermal energy :math:`\\sum_c \\rho_c c_{p,c} V_c T_c` [J] (from 0 K)."""
        return float(np.dot(self.rho_c * self.mesh.volumes, self.cell_temperature()))

    @property
    def factorizations(self) -> int:
        """How many sparse LU factorisations were made so far."""
        return self._scheme.factorizations

    @property
    def solver(self):
        """The :class:`~solvers.thermal.linear_solvers.SparseSolver` (counters for tests and benchmarks)."""
        return self._scheme.solver
