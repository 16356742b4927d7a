"""The field vocabulary and the FieldStore through which components exchange data.

Every quantity that crosses a component boundary has one name in :data:`VOCABULARY`, which
fixes its entity (what it is one value per), dtype, per-entity shape and SI unit. A misspelt or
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
from dataclasses import dataclass

import numpy as np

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


def _spec(name, dtype, shape, unit, description):
    entity = name.split(".", 1)[0]
    if entity == "assembly":
        entity = "global"
    return FieldSpec(name, entity, dtype, shape, unit, description)


VOCABULARY: dict[str, FieldSpec] = {
    s.name: s
    for s in (
        _spec("particle.position", np.float64, (3,), "m", "sphere centre"),
        _spec("particle.velocity", np.float64, (3,), "m/s", "translational velocity"),
        _spec("particle.angular_velocity", np.float64, (3,), "rad/s", "angular velocity"),
        _spec("particle.orientation", np.float64, (4,), "1", "unit quaternion (w, x, y, z), body to world"),
        _spec("particle.radius", np.float64, (), "m", "current radius (thermal expansion included)"),
        _spec("particle.temperature", np.float64, (), "K", "volume mean temperature of the particle's solid cells"),
        _spec("particle.fluid_force", np.float64, (3,), "N", "pressure and wall-shear force of the fluid on the particle"),
        _spec("bond.state", np.int8, (), "1", "0 intact, 1 broken in tension, 2 broken in shear"),
        _spec("cell.temperature", np.float64, (), "K", "cell temperature"),
        _spec("cell.volume_rate", np.float64, (), "m^3/s", "rate of change of the cell volume from mesh motion"),
        _spec("vp.pressure", np.float64, (), "Pa", "pore pressure shared by both phases"),
        _spec("vp.liquid_fraction", np.float64, (), "1", "liquid volume fraction of the pore"),
        _spec("vp.liquid_density", np.float64, (), "kg/m^3", "liquid phase density"),
        _spec("vp.gas_density", np.float64, (), "kg/m^3", "gas phase density"),
        _spec("channel.mass_flux", np.float64, (), "kg/s", "total mass flow rate, positive from first to second cell"),
        _spec("channel.liquid_mass_flux", np.float64, (), "kg/s", "liquid mass flow rate, first to second cell"),
        _spec("channel.gas_mass_flux", np.float64, (), "kg/s", "gas mass flow rate, first to second cell"),
        _spec("contact_channel.mass_flux", np.float64, (), "kg/s",
              "total mass flow rate through a contact channel, positive from its first to its second pore"),
        _spec("contact_channel.liquid_mass_flux", np.float64, (), "kg/s", "liquid mass flow rate, first to second pore"),
        _spec("contact_channel.gas_mass_flux", np.float64, (), "kg/s", "gas mass flow rate, first to second pore"),
        _spec("contact_channel.aperture", np.float64, (), "m", "hydraulic aperture h0 + opening of the contact channel"),
        _spec("boundary.mass_flux", np.float64, (), "kg/s",
              "fluid mass flow rate through a boundary face, positive out of the specimen (0 on solid faces)"),
        _spec("boundary.liquid_mass_flux", np.float64, (), "kg/s", "liquid mass flow rate out through a boundary face"),
        _spec("boundary.gas_mass_flux", np.float64, (), "kg/s", "gas mass flow rate out through a boundary face"),
        _spec("assembly.stress", np.float64, (3, 3), "Pa", "Love-Weber average stress of the assembly"),
        _spec("assembly.broken_bonds_tension", np.int64, (), "1", "bonds broken in tension so far"),
        _spec("assembly.broken_bonds_shear", np.int64, (), "1", "bonds broken in shear so far"),
    )
}


class UnknownFieldError(KeyError):
    """A field name that is not in the vocabulary."""

    def __str__(self) -> str:  # KeyError quotes its message; keep it a plain sentence
        return str(self.args[0])


def field_spec(name: str) -> FieldSpec:
    """The spec of ``name``; an :class:`UnknownFieldError` naming the closest known names if absent."""
    try:
        return VOCABULARY[name]
    except KeyError:
        close = difflib.get_close_matches(name, VOCABULARY, n=3)
        hint = f"; did you mean {', '.join(close)}?" if close else f"; known fields: {', '.join(VOCABULARY)}"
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

    Entity sizes are declared with :meth:`set_size` (the mesh and the specimen do this); a write
    whose leading dimension disagrees with its entity's size is an error. Changing the size of an
    entity (after a remesh) drops that entity's fields, since their rows no longer mean anything.
    """

    def __init__(self, sizes: dict[str, int] | None = None):
        self._data: dict[str, np.ndarray] = {}
        self._sizes: dict[str, int] = {"global": 1}
        for entity, n in (sizes or {}).items():
            self.set_size(entity, n)

    def set_size(self, entity: str, n: int) -> None:
        if entity not in ENTITIES:
            raise ValueError(f"unknown entity {entity!r}; known: {', '.join(ENTITIES)}")
        n = int(n)
        if self._sizes.get(entity) != n:
            self._sizes[entity] = n
            for name in [k for k in self._data if VOCABULARY[k].entity == entity]:
                del self._data[name]

    def size(self, entity: str) -> int | None:
        return self._sizes.get(entity)

    def __setitem__(self, name: str, value) -> None:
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
        self._data[name] = arr

    def __getitem__(self, name: str) -> np.ndarray:
        field_spec(name)
        try:
            return self._data[name]
        except KeyError:
            raise KeyError(f"field {name!r} has not been published yet") from None

    def __contains__(self, name: str) -> bool:
        field_spec(name)
        return name in self._data

    def get(self, name: str, default=None):
        return self._data.get(name, default) if name in self else default

    def copy(self) -> "FieldStore":
        """An independent copy: the same entity sizes and a copy of every array."""
        other = FieldStore()
        other._sizes = dict(self._sizes)
        other._data = {k: v.copy() for k, v in self._data.items()}
        return other

    def names(self) -> list[str]:
        return sorted(self._data)

    def unit(self, name: str) -> str:
        return field_spec(name).unit
