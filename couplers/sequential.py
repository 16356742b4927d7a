"""Sequential (Lie) operator splitting over macro steps, through the Component contract only.

Over one macro step Δt each component, in order, takes what it reads, sub-cycles
``n = ceil(Δt / (safety · max_dt))`` steps of ``Δt / n`` and publishes what it writes, so that the
next component sees the new values. After a component that writes ``particle.position`` the
shared mesh (if any) follows the particles and ``cell.volume_rate`` is published. Per macro step
the coupler records each component's sub-steps and wall time.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field

import numpy as np

from cosim.fields import FieldStore, check_field_names, field_spec


def macro_steps(span: float, dt: float) -> int:
    """Number of macro steps of ``dt`` in ``span`` [s]; ValueError unless it is a whole number."""
    n = max(0, round(span / dt))
    if abs(n * dt - span) > 1e-9 * max(span, dt):
        raise ValueError(f"time.end = {span} is not a whole number of macro steps coupling.dt = {dt}")
    return n


class WiringError(ValueError):
    """A component reads a field that no component writes and the scene does not prescribe."""


def check_wiring(components, prescribed=(), provided=()) -> None:
    """Refuse, with one sentence, a set of components where a read field has no source.

    ``provided`` are fields the coupler itself publishes (``cell.volume_rate`` with a mesh).
    """
    written = {}
    for comp in components:
        check_field_names(comp.reads, comp.name)
        check_field_names(comp.writes, comp.name)
        for name in comp.writes:
            if name in written:
                raise WiringError(f"{name} is written by both {written[name]} and {comp.name}; only one component may write a field")
            written[name] = comp.name
    for comp in components:
        for name in sorted(comp.reads):
            if name not in written and name not in prescribed and name not in provided:
                hint = getattr(comp, "wiring_hints", {}).get(name)
                advice = hint or f"enable the component that writes it or set it under [prescribed]"
                raise WiringError(f"{comp.name} reads {name}, which no component writes and the scene does not prescribe: {advice}")


@dataclass
class StepRecord:
    """What one macro step cost: per component sub-steps and wall time [s]."""

    time: float
    substeps: dict[str, int] = field(default_factory=dict)
    wall: dict[str, float] = field(default_factory=dict)
    remeshed: bool = False


class SequentialCoupler:
    """Run components through the contract over macro steps of ``dt`` [s] (Lie splitting).

    ``prescribed`` maps field names to values set once into the store before initialisation (for
    fields no component writes). ``order`` lists component names; default: the given order.
    """

    def __init__(self, components, *, dt: float, mesh=None, fields: FieldStore | None = None, safety: float = 0.9,
                 order=None, prescribed=None, particle_count: int | None = None, remesher=None,
                 remesh_threshold: float = 0.2):
        if dt <= 0:
            raise ValueError(f"coupling.dt = {dt}: must be positive")
        if not 0 < safety <= 1:
            raise ValueError(f"coupling.safety = {safety}: must lie in (0, 1]")
        by_name = {c.name: c for c in components}
        if order is not None:
            missing = [n for n in order if n not in by_name]
            if missing:
                raise ValueError(f"coupling.order names {missing}; components are {list(by_name)}")
            components = [by_name[n] for n in order] + [c for c in components if c.name not in order]
        self.components = list(components)
        self.prescribed = dict(prescribed or {})
        check_wiring(self.components, self.prescribed, provided={"cell.volume_rate"} if mesh is not None else ())
        self.dt = float(dt)
        self.safety = float(safety)
        self.mesh = mesh
        self.fields = fields if fields is not None else FieldStore()
        if mesh is not None:
            for entity, n in mesh.entity_sizes().items():
                self.fields.set_size(entity, n)
        if particle_count is not None:
            self.fields.set_size("particle", particle_count)
        self.remesher = remesher  # (mesh, fields) -> (new mesh, Remap); None: the mesh is never rebuilt
        self.remesh_threshold = remesh_threshold
        self.time = 0.0
        self.records: list[StepRecord] = []
        self._initialized = False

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
        self._apply_prescribed()
        if self.mesh is not None:
            self.fields["cell.volume_rate"] = np.zeros(self.mesh.n_cells)
        for comp in self.components:
            comp.initialize(self.mesh, self.fields)
        for comp in self.components:
            comp.publish(self.fields)
        self._initialized = True

    def substeps(self, comp) -> int:
        """Sub-steps of ``comp`` over one macro step: ``ceil(dt / (safety max_dt))``, at least 1."""
        limit = comp.max_dt()
        if not limit > 0:
            raise RuntimeError(f"{comp.name}: max_dt() = {limit}; a component must allow a positive step")
        if math.isinf(limit):
            return 1
        return max(1, math.ceil(self.dt / (self.safety * limit) - 1e-12))

    def advance(self) -> StepRecord:
        """One macro step of every component, in order."""
        if not self._initialized:
            self.initialize()
        record = StepRecord(self.time + self.dt)
        for comp in self.components:
            start = time.perf_counter()
            comp.receive(self.fields)
            n = self.substeps(comp)
            h = self.dt / n
            for _ in range(n):
                comp.step(h)
            comp.publish(self.fields)
            if self.mesh is not None and "particle.position" in comp.writes:
                self._move_mesh()
                if self.remesher is not None and self.mesh.quality().needs_remesh(self.remesh_threshold):
                    self._remesh()
                    record.remeshed = True
            record.substeps[comp.name] = n
            record.wall[comp.name] = time.perf_counter() - start
        self.time += self.dt
        self.records.append(record)
        return record

    def _move_mesh(self) -> None:
        f = self.fields
        nodes = self.mesh.node_positions(
            f["particle.position"],
            f.get("particle.orientation"),
            f.get("particle.radius"),
            getattr(self.mesh, "particle_radii_built", None),
        )
        spheres = None
        if self.mesh.sphere_centres is not None:
            radii = f.get("particle.radius")
            spheres = (f["particle.position"], self.mesh.sphere_radii if radii is None else radii)
        rate = self.mesh.move_nodes(nodes, self.dt, spheres=spheres)
        self.fields["cell.volume_rate"] = rate

    def _remesh(self) -> None:
        """Rebuild the mesh from the current packing; every component moves its cell data."""
        new_mesh, remap = self.remesher(self.mesh, self.fields)
        for entity, n in new_mesh.entity_sizes().items():
            self.fields.set_size(entity, n)  # drops the old cell, pore and channel fields
        self.mesh = new_mesh
        self._apply_prescribed(only_missing=True)  # prescribed cell/pore values on the new rows
        for comp in self.components:
            comp.on_remesh(remap)
        for comp in self.components:
            comp.publish(self.fields)
        self.fields["cell.volume_rate"] = np.zeros(new_mesh.n_cells)

    def run(self, end: float, on_step=None):
        """Advance until ``end`` [s]; ``on_step(coupler, record)`` after every macro step."""
        for _ in range(macro_steps(end - self.time, self.dt)):
            record = self.advance()
            if on_step is not None:
                on_step(self, record)
        return self.records


def create_lie(components, *, scene, mesh=None, prescribed=None, particle_count=None, remesher=None):
    """Sequential (Lie) splitting in ``coupling.order``: each component sees the others' new values."""
    c = scene.coupling
    return SequentialCoupler(components, dt=c.dt, mesh=mesh, safety=c.safety, order=c.order, prescribed=prescribed,
                             particle_count=particle_count, remesher=remesher)
