"""The field vocabulary and the FieldStore through which components exchange data.

Every quantity that crosses a component boundary has one name in the vocabulary
(:func:`vocabulary`: the framework's :data:`FRAMEWORK_FIELDS` and the fields every registered
backend declares, :class:`cosim.declaration.Declaration`), which fixes its entity (what it is one value per), dtype, per-entity shape and SI unit. A misspelt or
unknown name is an error at the moment it is used, never a silently created new field.

Entities and their sizes:

``particle``  one row per sphere of the specimen (P)
``bond``      one row per bond of the initial specimen (B)
``cell``      one row per tetrahedron of the shared mesh, solid and fluid (M)
``vp``        one row per virtual pore = fluid cell, in the order of ``SharedMesh.fluid_cells`` (V)
``channel``   one row per channel = face between two fluid cells (C)
``contact_channel``  one row per contact channel of the pore network: a channel through a contact
              disc between two spheres, joining two fluid cells (K, in the order of
              ``SharedMesh.contact_channel_vp``; 0 rows on a mesh that has none)
``boundary``  one row per boundary face of the shared mesh, in the order of
              ``SharedMesh.boundary_cell`` (solid and fluid faces alike)
``global``    a single value for the whole specimen
"""

from __future__ import annotations

import difflib
from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np

from cosim.finite import any_non_finite, copy_and_count

ENTITIES = ("particle", "bond", "cell", "vp", "channel", "contact_channel", "boundary", "global")


@dataclass(frozen=True)
class FieldSpec:
    """What a field is: its entity, dtype, trailing shape (per entity row) and SI unit."""

    name: str
    entity: str
    dtype: type
    shape: tuple[int, ...]
    unit: str
    description: str


def field(name: str, dtype, shape: tuple[int, ...], unit: str, description: str) -> FieldSpec:
    """The spec of field ``name`` (``"<entity>.<quantity>"``; ``assembly.*`` is a ``global`` field)."""
    entity = name.split(".", 1)[0]
    if entity == "assembly":
        entity = "global"
    if entity not in ENTITIES:
        raise ValueError(f"field {name!r}: unknown entity {entity!r}; known: {', '.join(ENTITIES)} (or assembly)")
    return FieldSpec(name, entity, np.dtype(dtype).type, tuple(shape), unit, description)


#: the framework's own fields: the particles the mesh rides on, and the mesh motion the coupler publishes.
#: Every other field is declared by the backend that introduces it (:class:`cosim.declaration.Declaration`).
FRAMEWORK_FIELDS: tuple[FieldSpec, ...] = (
    field("particle.position", np.float64, (3,), "m", "sphere centre"),
    field("particle.orientation", np.float64, (4,), "1", "unit quaternion (w, x, y, z), body to world"),
    field("particle.radius", np.float64, (), "m", "current radius (thermal expansion included)"),
    field("cell.volume_rate", np.float64, (), "m^3/s", "rate of change of the cell volume from mesh motion"),
)


class FieldConflictError(ValueError):
    """Two packages declare the same field name with different specs."""


def _differs(a: FieldSpec, b: FieldSpec) -> bool:
    return (a.entity, np.dtype(a.dtype), a.shape, a.unit) != (b.entity, np.dtype(b.dtype), b.shape, b.unit)


def assemble(declared) -> dict[str, FieldSpec]:
    """The vocabulary from the framework's fields and ``declared`` ``(package, FieldSpec)`` pairs;
    :class:`FieldConflictError` naming both packages when one name comes with two specs."""
    vocabulary: dict[str, FieldSpec] = {s.name: s for s in FRAMEWORK_FIELDS}
    owner = {s.name: "cosim" for s in FRAMEWORK_FIELDS}
    for package, spec in declared:
        old = vocabulary.get(spec.name)
        if old is not None and _differs(old, spec):
            raise FieldConflictError(
                f"field {spec.name!r} is declared twice with different specs: by {owner[spec.name]} "
                f"({old.entity}, {np.dtype(old.dtype).name}, shape {old.shape}, {old.unit}) and by {package} "
                f"({spec.entity}, {np.dtype(spec.dtype).name}, shape {spec.shape}, {spec.unit})")
        if old is None:
            vocabulary[spec.name] = spec
            owner[spec.name] = package
    return vocabulary


#: the vocabulary once assembled (:func:`vocabulary`); :func:`cosim.registry.refresh` forgets it
_known: dict[str, FieldSpec] | None = None


def vocabulary() -> dict[str, FieldSpec]:
    """Every field of this installation: the framework's and those the registered backends declare.

    Assembled by :func:`cosim.registry.vocabulary` on first use and kept here, so that the field
    store's per-call checks cost one dict lookup; :func:`cosim.registry.refresh` (after a package was
    installed in this process) forgets it, and the next call assembles it again."""
    global _known
    known = _known
    if known is None:
        from cosim import registry

        known = _known = registry.vocabulary()
    return known


def forget_vocabulary() -> None:
    """Drop the kept vocabulary (:func:`cosim.registry.refresh` calls this)."""
    global _known
    _known = None


class _Vocabulary(Mapping):
    """:func:`vocabulary` read like a dict, assembled on first use (entry points are loaded then)."""

    def __getitem__(self, name):
        return vocabulary()[name]

    def __iter__(self):
        return iter(vocabulary())

    def __len__(self):
        return len(vocabulary())


VOCABULARY: Mapping[str, FieldSpec] = _Vocabulary()


class UnknownFieldError(KeyError):
    """A field name that is not in the vocabulary."""

    def __str__(self) -> str:  # KeyError quotes its message; keep it a plain sentence
        return str(self.args[0])


def field_spec(name: str) -> FieldSpec:
    """The spec of ``name``; an :class:`UnknownFieldError` naming the closest known names if absent."""
    known = vocabulary()
    try:
        return known[name]
    except KeyError:
        close = difflib.get_close_matches(name, known, n=3)
        hint = f"; did you mean {', '.join(close)}?" if close else f"; known fields: {', '.join(known)}"
        raise UnknownFieldError(f"unknown field {name!r}{hint}") from None


def check_field_names(names, who: str = "") -> None:
    """Raise :class:`UnknownFieldError` for the first name not in the vocabulary."""
    for name in names:
        try:
            field_spec(name)
        except UnknownFieldError as err:
            raise UnknownFieldError(f"{who + ': ' if who else ''}{err}") from None


class FieldStore:
    """Named arrays of the vocabulary, checked for name, dtype and shape on every write.

    A rewrite of a held field by an array of its dtype and shape skips the vocabulary lookup (the held
    array passed it, and the entity sizes do not change while it is held); a read or ``in`` of a held
    name likewise. An unknown name is still an :class:`UnknownFieldError` naming the close ones.

    The store holds its own copies, read-only: a field changes only by a write. The copy of a float
    field counts its non-finite entries in the same pass, so that the coupler's check after a
    component's publish (:meth:`has_non_finite`) reads no array again.

    Entity sizes are declared with :meth:`set_size` (the coupler does this from the mesh and the
    specimen; a component may declare an entity the coupler does not know, such as ``bond``); a
    write whose leading dimension disagrees with its entity's size is an error. Changing the size of
    an entity that holds fields is refused unless the caller drops them (``drop=True``: the coupler
    after a remesh, since their rows no longer mean anything).
    """

    def __init__(self, sizes: dict[str, int] | None = None):
        self._data: dict[str, np.ndarray] = {}
        self._non_finite: dict[str, int | None] = {}  # per held field, its non-finite entries (None: not counted)
        self._sizes: dict[str, int] = {"global": 1}
        for entity, n in (sizes or {}).items():
            self.set_size(entity, n)

    def set_size(self, entity: str, n: int, *, drop: bool = False) -> None:
        """Declare that ``entity`` has ``n`` rows. Setting the size it already has does nothing; a new
        size would leave that entity's fields meaningless, so it is refused while the store holds any,
        unless ``drop`` (the coupler after a remesh, or restoring a checkpoint): then they are dropped."""
        if entity not in ENTITIES:
            raise ValueError(f"unknown entity {entity!r}; known: {', '.join(ENTITIES)}")
        n = int(n)
        old = self._sizes.get(entity)
        if old == n:
            return
        held = [k for k in self._data if vocabulary()[k].entity == entity]
        if held and not drop:
            raise ValueError(f"the {entity} entity has {old} rows and holds {', '.join(sorted(held))}; resizing it "
                             f"to {n} would drop them: only the coupler resizes an entity (after a remesh)")
        self._sizes[entity] = n
        for name in held:
            del self._data[name]
            self._non_finite.pop(name, None)

    def size(self, entity: str) -> int | None:
        return self._sizes.get(entity)

    def __setitem__(self, name: str, value) -> None:
        old = self._data.get(name)
        if (old is not None and type(value) is np.ndarray and value.dtype == old.dtype
                and value.shape == old.shape):
            # a rewrite of a held field with its dtype and shape: the checks below passed for the held array
            # and the entity sizes cannot change while it is held (set_size), so they would pass again
            self._hold(name, *copy_and_count(value))
            return
        spec = field_spec(name)
        arr = np.array(value, dtype=spec.dtype, copy=True)
        if spec.entity == "global":
            expected = spec.shape
        else:
            n = self._sizes.get(spec.entity)
            if n is None:
                raise ValueError(f"field {name!r}: the size of entity {spec.entity!r} is not set yet")
            expected = (n, *spec.shape)
        if arr.shape != expected:
            raise ValueError(f"field {name!r}: shape {arr.shape} given, {expected} expected")
        self._hold(name, arr, 0 if arr.dtype.kind in "biu" else None)

    def _hold(self, name: str, arr: np.ndarray, non_finite: int | None) -> None:
        """Keep the store's own array ``arr`` of ``name``, read-only (a write goes through ``[]=``, so the
        count of its non-finite entries, ``non_finite``, None if not known yet, stays true)."""
        arr.flags.writeable = False
        self._data[name] = arr
        self._non_finite[name] = non_finite

    def has_non_finite(self, name: str) -> bool:
        """Whether the held field ``name`` has a NaN or infinite entry: counted in the copy of its write
        (:func:`cosim.finite.copy_and_count`), else by one pass here, kept (the array is read-only)."""
        count = self._non_finite.get(name)
        if count is None:
            arr = self[name]
            count = int(any_non_finite(arr)) if arr.dtype.kind in "fc" else 0
            self._non_finite[name] = count
        return count > 0

    def __getitem__(self, name: str) -> np.ndarray:
        try:
            return self._data[name]  # a held name was checked when it was written
        except KeyError:
            field_spec(name)  # an unknown name: its own error
            raise KeyError(f"field {name!r} has not been published yet") from None

    def __contains__(self, name: str) -> bool:
        if name in self._data:  # checked when it was written
            return True
        field_spec(name)
        return False

    def get(self, name: str, default=None):
        return self._data.get(name, default) if name in self else default

    def copy(self) -> "FieldStore":
        """An independent copy: the same entity sizes and the same arrays, which are read-only, so that a
        write to either store replaces its own entry and leaves the other's (no array is copied: a
        coupler's snapshot of the fields for a rollback costs a dict)."""
        other = FieldStore()
        other._sizes = dict(self._sizes)
        other._data = dict(self._data)
        other._non_finite = dict(self._non_finite)
        return other

    def names(self) -> list[str]:
        return sorted(self._data)

    def unit(self, name: str) -> str:
        return field_spec(name).unit
