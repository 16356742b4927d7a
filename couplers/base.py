"""What every coupling scheme shares: wiring, the initial exchange, sub-cycling, checks, rollback and time.

A scheme subclasses :class:`Coupler` and writes :meth:`Coupler._macro_step` from three pieces:
:meth:`Coupler._component_step` (receive, sub-cycle, publish, check, move the mesh) and
:meth:`Coupler._snapshot` / :meth:`Coupler._restore` (the whole coupled state at the start of a
macro step: mesh nodes, fields, every component's state, the scheme's own state).

Over a macro step of ``dt`` a component takes ``n = ceil(dt / (safety · max_dt))`` sub-steps of
``dt / n``; one that would need more than ``max_substeps`` is refused before it starts
(:class:`SubstepLimitError`, naming the backend, its max_dt and the implicit alternative where one
is registered). After every component step the fields it published are checked: a non-finite
value is a :class:`NonFiniteError` naming the component, the field and the entity index. Both are
:class:`~cosim.component.StepFailed`: with ``adaptive`` the whole macro step is rolled back and
retried with half the step (down to ``dt_min``), and steps grow back by ``growth`` after each
success, up to ``dt_max``. :meth:`Coupler.run` shortens steps so that ``end`` and every time in
``stop_times`` are hit exactly.

Extra coupler state that a checkpoint must keep is in :attr:`Coupler.scheme_state` (a dict of
arrays and scalars).
"""

from __future__ import annotations

import copy
import math
from abc import ABC, abstractmethod
import time as clock
from dataclasses import dataclass, field

import numpy as np

from cosim import registry
from cosim.component import StepFailed
from cosim.fields import FieldStore, check_field_names, field_spec
from cosim.finite import first_non_finite
from cosim.wiring import WiringError, resolve_reads, unsourced_message

from couplers.mesh_following import MeshFollowing, MeshInverted  # noqa: F401 (MeshInverted: part of this module's API)
from couplers.remesh_policy import RemeshPolicy

#: steps within this fraction of the macro step of a stop time are merged into it (no sliver step)
TIME_EPS = 1e-9


class SubstepLimitError(StepFailed):
    """A component would need more sub-steps per macro step than ``max_substeps`` allows."""


class NonFiniteError(StepFailed):
    """A component published a non-finite value."""


def check_wiring(components, prescribed=(), provided=(), backends=None) -> None:
    """Connect the optional reads that have a source (:func:`cosim.wiring.resolve_reads`), then
    refuse, with one sentence, a set of components where a read field has no source.

    ``provided`` are fields the coupler itself publishes (``cell.volume_rate`` with a mesh);
    ``backends`` maps a component name to its registered backend, whose declaration gives the
    sentence (:class:`cosim.declaration.Read`).
    """
    written = {}
    for comp in components:
        check_field_names(comp.reads, comp.name)
        check_field_names(comp.writes, comp.name)
        for name in comp.writes:
            if name in written:
                raise WiringError(f"{name} is written by both {written[name]} and {comp.name}; only one component may write a field")
            written[name] = comp.name
    resolve_reads(components, prescribed, provided)
    for comp in components:
        for name in sorted(comp.reads):
            if name not in written and name not in prescribed and name not in provided:
                backend = (backends or {}).get(comp.name)
                raise WiringError(unsourced_message(comp, name, registry.declaration(backend) if backend else None))


def macro_steps(span: float, dt: float) -> int:
    """Number of macro steps of ``dt`` in ``span`` [s]; ValueError unless it is a whole number."""
    n = max(0, round(span / dt))
    if abs(n * dt - span) > 1e-9 * max(span, dt):
        raise ValueError(f"time.end = {span} is not a whole number of macro steps coupling.dt = {dt}")
    return n


@dataclass
class StepRecord:
    """What one macro step cost: per component sub-steps and wall time [s], and what the coupler did.

    ``time`` is the end of the step [s], ``dt`` its length [s], ``iterations`` the fixed-point
    iterations (1 for explicit schemes), ``retries`` the halvings before it succeeded.
    """

    time: float
    dt: float = 0.0
    substeps: dict[str, int] = field(default_factory=dict)
    wall: dict[str, float] = field(default_factory=dict)
    iterations: int = 1
    remeshed: bool = False
    retries: int = 0
    accepted_inversion: bool = False


class FrozenFields:
    """Copies of the fields ``names`` of a store, read like one (``[]``, ``in``, ``get``, ``size``):
    what the components of a Jacobi or implicit step read, without copying the fields nobody reads (the
    store's arrays are read-only and a write replaces them, so the arrays held are the copies)."""

    def __init__(self, store: FieldStore, names):
        self._store = store
        self._data = {n: store[n] for n in names if n in store}

    def __getitem__(self, name: str) -> np.ndarray:
        if name in self._data:
            return self._data[name]
        return self._store[name]  # not a read field: the store's error message

    def __contains__(self, name: str) -> bool:
        return name in self._data

    def get(self, name: str, default=None):
        return self._data.get(name, default)

    def size(self, entity: str):
        return self._store.size(entity)


def initialisation_order(components) -> list:
    """The components in the order they initialise: the given order, except that a component with
    ``initial_reads`` (fields whose initial values its ``initialize`` takes from the store when they
    are there) comes after every other component that writes one of them (a component publishes its
    initial values in its ``initialize``). Where that is circular the given order decides."""
    remaining, order = list(components), []
    while remaining:
        def waits(comp):
            wanted = set(getattr(comp, "initial_reads", ()))
            return any(other is not comp and wanted & set(other.writes) for other in remaining)

        comp = next((c for c in remaining if not waits(c)), remaining[0])
        remaining.remove(comp)
        order.append(comp)
    return order


class Coupler(MeshFollowing, ABC):
    """Base of the coupling schemes; see the module docstring. Subclasses define :meth:`_macro_step`.

    ``prescribed`` maps field names to values set once into the store before initialisation (for
    fields no component writes). ``order`` lists component names (default: the given order).
    ``backends`` maps a component name to its registered backend (``"hydraulics.vpn"``) and
    ``alternatives`` a component name to the backend to suggest when it needs too many sub-steps.
    ``remesher(mesh, fields) -> (new mesh, Remap)`` rebuilds the mesh when ``remesh_policy`` says so.
    """

    scheme = "base"
    #: consult the remesh policy right after the mesh moved (sequential schemes), else at the end of the macro step
    remesh_after_motion = False

    def __init__(self, components, *, dt: float, mesh=None, fields: FieldStore | None = None, safety: float = 0.9,
                 order=None, prescribed=None, particle_count: int | None = None, remesher=None,
                 remesh_policy: RemeshPolicy | None = None, remesh_threshold: float | None = None,
                 adaptive: bool = False, dt_min: float | None = None, dt_max: float | None = None,
                 growth: float = 1.5, max_substeps: float = 1e6, backends=None, alternatives=None):
        if not dt > 0:
            raise ValueError(f"coupling.dt = {dt}: must be positive")
        if not 0 < safety <= 1:
            raise ValueError(f"coupling.safety = {safety}: must lie in (0, 1]")
        if not max_substeps >= 1:
            raise ValueError(f"coupling.max_substeps = {max_substeps}: must be at least 1")
        by_name = {c.name: c for c in components}
        if order is not None:
            missing = [n for n in order if n not in by_name]
            if missing:
                raise ValueError(f"coupling.order names {missing}; components are {list(by_name)}")
            components = [by_name[n] for n in order] + [c for c in components if c.name not in order]
        self.components = list(components)
        self.prescribed = dict(prescribed or {})
        check_wiring(self.components, self.prescribed, provided={"cell.volume_rate"} if mesh is not None else (),
                     backends=backends)
        self.dt = float(dt)
        self.safety = float(safety)
        self.adaptive = bool(adaptive)
        self.dt_min = float(dt_min) if dt_min is not None else 1e-6 * self.dt
        self.dt_max = float(dt_max) if dt_max is not None else self.dt
        if self.dt_min > self.dt_max:
            raise ValueError(f"coupling.dt_min = {self.dt_min} exceeds coupling.dt_max = {self.dt_max}")
        if not growth >= 1:
            raise ValueError(f"coupling growth = {growth}: must be at least 1")
        self.growth = float(growth)
        self.max_substeps = float(max_substeps)
        self.backends = dict(backends or {})
        self.alternatives = dict(alternatives or {})
        self.mesh = mesh
        self.fields = fields if fields is not None else FieldStore()
        if mesh is not None:
            for entity, n in mesh.entity_sizes().items():
                self.fields.set_size(entity, n)
        if particle_count is not None:
            self.fields.set_size("particle", particle_count)
        self.remesher = remesher
        if remesh_policy is None:
            remesh_policy = RemeshPolicy(quality=0.2 if remesh_threshold is None else remesh_threshold)
        self.remesh_policy = remesh_policy
        self.read_fields = sorted({name for c in self.components for name in c.reads})
        self.time = 0.0
        self.records: list[StepRecord] = []
        #: extra state of the scheme, arrays and scalars only (checkpointed with the coupler)
        self.scheme_state: dict = {}
        self._initialized = False

    # --- initial exchange -------------------------------------------------------------------

    def _apply_prescribed(self, only_missing: bool = False) -> None:
        for name, value in self.prescribed.items():
            if only_missing and name in self.fields:
                continue
            spec = field_spec(name)
            n = self.fields.size(spec.entity)
            if n is None:
                raise ValueError(f"prescribed {name}: the number of {spec.entity} entities is not known")
            shape = spec.shape if spec.entity == "global" else (n, *spec.shape)
            self.fields[name] = np.broadcast_to(np.asarray(value, dtype=spec.dtype), shape)

    def initialize(self) -> None:
        """The initial exchange: every component initialises, then every component publishes, then
        every component receives (the contract's "initial exchange first").

        The first receive sees every component's published initial values, so a reference taken
        there (the DEM's reference temperature) is the initial state, and it is taken before any
        macro step, hence before any snapshot that a rollback or an implicit iteration restores.
        A component whose initial state follows another's initial field (``initial_reads``: the pores
        fill at the thermal component's initial temperatures) is initialised after the writers of
        those fields (:func:`initialisation_order`), so that what it publishes in the exchange is
        already its settled initial state. A second call does nothing (an estimate may have
        initialised the coupler before the run).
        """
        if self._initialized:
            return
        self._apply_prescribed()
        if self.mesh is not None:
            self.fields["cell.volume_rate"] = np.zeros(self.mesh.n_cells)
        for comp in initialisation_order(self.components):
            comp.initialize(self.mesh, self.fields)
        for comp in self.components:
            comp.publish(self.fields)
        self._apply_prescribed(only_missing=True)
        for comp in self.components:
            comp.receive(self.fields)
        self.remesh_policy.start(self)
        self._initialized = True

    # --- one component over a (part of a) macro step -----------------------------------------

    def backend_name(self, comp) -> str:
        return self.backends.get(comp.name, comp.name)

    def substeps(self, comp, dt: float | None = None) -> int:
        """Sub-steps of ``comp`` over ``dt`` (default: the macro step): ``ceil(dt / (safety max_dt))``, at least 1.

        :class:`SubstepLimitError` if that exceeds ``max_substeps``.
        """
        dt = self.dt if dt is None else dt
        limit = comp.max_dt()
        if not limit > 0:
            raise StepFailed(f"{self.backend_name(comp)}: max_dt() = {limit}; a component must allow a positive step")
        if math.isinf(limit):
            return 1
        need = dt / (self.safety * limit)
        if need > self.max_substeps:
            alternative = self.alternatives.get(comp.name)
            advice = (f"use the implicit backend {alternative} or a smaller coupling.dt" if alternative
                      else "use a smaller coupling.dt")
            raise SubstepLimitError(
                f"{self.backend_name(comp)} would need {need:.3g} sub-steps of its max_dt {limit:.3g} s for a macro step "
                f"of {dt:.4g} s, more than coupling.max_substeps = {self.max_substeps:.3g}: {advice}")
        return max(1, math.ceil(need - 1e-12))

    def _component_step(self, comp, dt: float, record: StepRecord, source: FieldStore | None = None) -> None:
        """``comp`` receives (from ``source``, default the live store), sub-cycles over ``dt``,
        publishes into the live store; its fields are checked and the mesh follows the particles."""
        start = clock.perf_counter()
        n = self.substeps(comp, dt)  # refused before the component changes anything
        comp.receive(self.fields if source is None else source)
        h = dt / n
        for _ in range(n):
            comp.step(h)
        comp.publish(self.fields)
        self._check_finite(comp)
        if self.mesh is not None and "particle.position" in comp.writes:
            self._move_mesh(dt)
            if self.remesh_after_motion:  # the next components see a sound mesh
                self._maybe_remesh(record, dt)
        record.substeps[comp.name] = record.substeps.get(comp.name, 0) + n
        record.wall[comp.name] = record.wall.get(comp.name, 0.0) + clock.perf_counter() - start

    def _check_finite(self, comp) -> None:
        """:class:`NonFiniteError` naming the first field of ``comp`` (by name) with a non-finite value and its
        first such entity; the store counted them when it copied the field in (:meth:`FieldStore.has_non_finite`)."""
        fields = self.fields
        for name in sorted(comp.writes):
            if name not in fields or not fields.has_non_finite(name):
                continue
            bad = first_non_finite(fields[name])
            if bad is not None:
                entity = field_spec(name).entity
                raise NonFiniteError(f"{self.backend_name(comp)} published a non-finite {name} at {entity} {bad} "
                                     f"(t = {self.time:.6g} s)")

    # --- the whole coupled state ------------------------------------------------------------

    def _snapshot(self) -> dict:
        """Everything a macro step changes: clock, mesh (object and node positions), fields, states."""
        mesh = self.mesh
        snap = {"time": self.time, "fields": self.fields.copy(), "mesh": mesh,
                "states": [c.save_state() for c in self.components],
                "scheme_state": copy.deepcopy(self.scheme_state)}
        if mesh is not None:
            snap["nodes"] = mesh.nodes.copy()
            if mesh.sphere_centres is not None:
                snap["spheres"] = (mesh.sphere_centres.copy(), mesh.sphere_radii.copy())
        return snap

    def _restore(self, snap: dict) -> None:
        """Back to a :meth:`_snapshot`: the old mesh (if a remesh happened) with its old nodes, the
        fields, every component's state and the scheme's state."""
        self.time = snap["time"]
        self.mesh = snap["mesh"]
        if self.mesh is not None:
            self.mesh.move_nodes(snap["nodes"].copy(), 1.0, spheres=snap.get("spheres"))  # the rate is discarded
        self.fields = snap["fields"].copy()
        for comp, state in zip(self.components, snap["states"]):
            self._rebind(comp, snap)
            comp.restore_state(state)
        self.scheme_state = copy.deepcopy(snap["scheme_state"])

    def _rebind(self, comp, snap: dict) -> None:
        """A component still on a mesh built since ``snap`` (a remesh in the rolled-back step) goes back to
        the snapshot's mesh: it is initialised there on a scratch copy of the snapshot's fields (what it
        publishes is discarded), so that its saved state, restored next, meets the topology it was saved on."""
        held = getattr(comp, "mesh", None)
        if held is None or self.mesh is None or held is self.mesh:
            return
        comp.initialize(self.mesh, snap["fields"].copy())

    # --- time -------------------------------------------------------------------------------

    @abstractmethod
    def _macro_step(self, dt: float, record: StepRecord) -> None:
        """Advance every component over one macro step of ``dt`` [s] (the scheme)."""

    def advance(self, dt: float | None = None) -> StepRecord:
        """One macro step of ``dt`` (default :attr:`dt`); with ``adaptive`` a failed step is
        rolled back and retried with half the step, below ``dt_min`` the failure is raised."""
        if not self._initialized:
            self.initialize()
        h = self.dt if dt is None else float(dt)
        nominal = h == self.dt
        retries = 0
        while True:
            snap = self._snapshot() if self.adaptive else None
            if snap is not None and "nodes" in snap:  # the mesh at the step's start (see _maybe_remesh)
                self._step_start = (snap["mesh"], snap["nodes"], snap.get("spheres"))
            record = StepRecord(self.time + h, h)
            try:
                self._macro_step(h, record)
                if not self.remesh_after_motion:
                    self._maybe_remesh(record, h)
                break
            except StepFailed as err:
                if not self.adaptive:
                    raise
                remeshed_for = self.scheme_state.get("remesh.reason", "") if record.remeshed else ""
                self._restore(snap)
                if remeshed_for and not record.accepted_inversion:  # the retry remeshes too (remesh_policy)
                    self.remesh_policy.keep(self, remeshed_for)
                if isinstance(err, MeshInverted):  # kept across the rollback (see _maybe_remesh)
                    self.scheme_state["remesh.inverted"] = np.array([err.volume, h])
                if h / 2 < self.dt_min:
                    raise StepFailed(f"coupling: the macro step at t = {self.time:.6g} s failed down to "
                                     f"{h:.3g} s (coupling.dt_min = {self.dt_min:.3g} s): {err}") from err
                h, retries, nominal = h / 2, retries + 1, True
        self.time = record.time
        record.retries = retries
        if self.adaptive and nominal and not record.accepted_inversion:  # a shortened last step (run's stop
            self.dt = h if retries else min(self.dt_max, h * self.growth)  # times) does not set the step size
        # an accepted jump: the halvings that led to it did not help, so the step size stays
        self.records.append(record)
        return record

    def run(self, end: float, on_step=None, stop_times=()):
        """Advance until ``end`` [s], hitting ``end`` and every time in ``stop_times`` exactly;
        ``on_step(coupler, record)`` after every macro step."""
        if not self._initialized:
            self.initialize()
        stops = sorted(t for t in set(float(s) for s in stop_times) | {float(end)} if t > self.time)
        for stop in stops:
            if stop > end * (1 + TIME_EPS):
                break
            while stop - self.time > TIME_EPS * self.dt:
                h = self.dt
                if self.time + h * (1 + TIME_EPS) >= stop:
                    h = stop - self.time  # shortened (or stretched by round-off) to land on the stop
                record = self.advance(h)
                if abs(self.time - stop) <= TIME_EPS * max(self.dt, h):
                    self.time = record.time = stop  # exactly on the stop, free of summed round-off
                if on_step is not None:
                    on_step(self, record)
        return self.records
