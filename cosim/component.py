"""The Component contract: the one interface through which a coupler drives a solver.

A component owns its state and its time stepping inside :meth:`Component.step`; the coupler owns
time, order, sub-cycling, exchange and remeshing. Exchange goes through a
:class:`~cosim.fields.FieldStore`, by field names of the vocabulary in :mod:`cosim.fields`.

One macro step of a sequential coupler, for each component in order::

    comp.receive(fields)            # take what it reads
    for _ in range(n):              # n = ceil(dt / (safety * comp.max_dt()))
        comp.step(dt / n)
    comp.publish(fields)            # give what it writes
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Protocol, runtime_checkable

if TYPE_CHECKING:  # imports for annotations only; the contract itself depends on nothing
    from cosim.fields import FieldStore
    from cosim.mesh import Remap, SharedMesh


@runtime_checkable
class Component(Protocol):
    name: str  #: "mechanics", "hydraulics", "thermal", ...
    reads: frozenset[str]  #: field names it consumes
    writes: frozenset[str]  #: field names it publishes

    def initialize(self, mesh: SharedMesh, fields: FieldStore) -> None:
        """Build state on the mesh; ``fields`` holds the initial and prescribed values."""

    def max_dt(self) -> float:
        """Largest stable (and accurate) sub-step now [s]; ``inf`` if unlimited."""

    def step(self, dt: float) -> None:
        """Advance own state by ``dt`` [s]; refuse (raise) a step it cannot take stably."""

    def receive(self, fields: FieldStore) -> None:
        """Exchange: take what it reads."""

    def publish(self, fields: FieldStore) -> None:
        """Exchange: give what it writes."""

    def save_state(self) -> object:
        """An opaque copy of the state, for fixed-point iteration and checkpoints."""

    def restore_state(self, state: object) -> None:
        """Return to a state from :meth:`save_state`."""

    def on_remesh(self, remap: Remap) -> None:
        """Move own cell data to the new mesh."""


class StepTooLargeError(ValueError):
    """A component was asked for a step beyond its stability limit."""


class BuildContext:
    """What a component factory gets besides its own options: the specimen, materials and scene.

    ``materials[k]`` is the :class:`cosim.scene.Material` of the spheres with
    ``specimen.material == k`` (the order of ``[materials.*]`` tables in the scene).
    ``prescribed`` holds field values fixed by the scene (for fields no component writes).
    """

    def __init__(self, specimen, materials, scene=None, prescribed=None):
        self.specimen = specimen
        self.materials = list(materials)
        self.scene = scene
        self.prescribed = dict(prescribed or {})
