"""The Component contract: the one interface through which a coupler drives a solver.

A component owns its state and its time stepping inside :meth:`Component.step`; the coupler owns
time, order, sub-cycling, exchange and remeshing. Exchange goes through a
:class:`~cosim.fields.FieldStore`, by field names of the vocabulary in :mod:`cosim.fields`.

One macro step of a sequential coupler, for each component in order::

    comp.receive(fields)            # take what it reads
    for _ in range(n):              # n = ceil(dt / (safety * comp.max_dt()))
        comp.step(dt / n)
    comp.publish(fields)            # give what it writes

What every coupling scheme relies on (:mod:`cosim.testing` checks it for any backend):

- **Initial exchange first.** Every component is initialised, then every component publishes its
  initial values, before any component reads. A component that takes a reference from another's
  field (the DEM's reference temperature, the pores' temperature) takes it in its first
  :meth:`~Component.receive` from that published initial value, never from a default of its own.
- **Exchange is pure.** ``publish`` and ``receive`` change no state: publishing twice gives the same
  fields. Averages over sub-steps are reset at the start of the next macro step (the first ``step``
  after a ``receive``), not by ``publish``.
- **State is data.** ``save_state`` returns arrays and scalars only (nested in dicts, lists or
  tuples), so that it can go into the run file as a checkpoint; ``restore_state`` then ``step``
  gives bit-identical results to ``step``.
- **A step that cannot be taken says so.** A component that cannot take a step (beyond its limit,
  Newton not converged, a non-finite value) raises :class:`StepFailed` (or its subclass
  :class:`StepTooLargeError`) with one sentence, leaving its state as before the step; the coupler
  can then retry smaller.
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
        """Advance own state by ``dt`` [s]; raise :class:`StepFailed`, state unchanged, if it cannot."""

    def receive(self, fields: FieldStore) -> None:
        """Exchange: take what it reads."""

    def publish(self, fields: FieldStore) -> None:
        """Exchange: give what it writes."""

    def save_state(self) -> object:
        """A copy of the state made of arrays and scalars only, for fixed-point iteration and checkpoints."""

    def restore_state(self, state: object) -> None:
        """Return to a state from :meth:`save_state`."""

    def on_remesh(self, remap: Remap) -> None:
        """Move own cell data to the new mesh."""


class StepFailed(RuntimeError):
    """A component could not take the step it was asked for; its state is as before the step.

    The message is one sentence naming the component and the reason (Newton not converged after k
    iterations, a non-finite value in field X at entity i, ...). An adaptive coupler rolls the macro
    step back and retries it smaller.
    """


class StepTooLargeError(StepFailed, ValueError):
    """A component was asked for a step beyond its stability limit (a :class:`StepFailed`)."""


class BuildContext:
    """What a component factory gets besides its own options: the specimen, materials and scene.

    ``materials[k]`` is the :class:`cosim.scene.Material` of the spheres with
    ``specimen.material == k`` (the order of ``[materials.*]`` tables in the scene).
    ``prescribed`` holds field values fixed by the scene (for fields no component writes).
    ``fluids`` are the scene's pore fluids ``{"water": FluidModel, "air": FluidModel}``, each chosen
    once in ``[fluids]`` and shared by every backend (None: the backend's default fluids), and
    ``fluids_given`` whether the scene chose them (a backend then refuses a second choice of its own).
    """

    def __init__(self, specimen, materials, scene=None, prescribed=None, fluids=None, fluids_given=False):
        self.specimen = specimen
        self.materials = list(materials)
        self.scene = scene
        self.prescribed = dict(prescribed or {})
        self.fluids = None if fluids is None else dict(fluids)
        self.fluids_given = bool(fluids_given)
