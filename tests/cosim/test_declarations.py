"""Backends declare what they add; the vocabulary, the scene schema and the wiring come from the declarations."""

import numpy as np
import pytest

from cosim import registry
from cosim.component import BuildContext
from cosim.declaration import Declaration, MaterialConstant, Read
from cosim.fields import FRAMEWORK_FIELDS, FieldConflictError, assemble, field, vocabulary
from cosim.materials import Material, material_model
from cosim.mesh import SharedMesh
from cosim.scene import scene_model
from cosim.wiring import resolve_reads, unsourced_message


def test_the_framework_keeps_only_mesh_and_particle_fields_and_backends_declare_the_rest():
    own = {s.name for s in FRAMEWORK_FIELDS}
    assert own == {"particle.position", "particle.orientation", "particle.radius", "cell.volume_rate"}
    names = set(vocabulary())
    # one field of each built-in backend, assembled from the entry points
    assert {"bond.state", "cell.temperature", "vp.pressure", "contact_channel.aperture"} <= names
    owners = {}
    for backend, (_, decl) in registry.declarations().items():
        for spec in decl.fields:
            owners.setdefault(spec.name, set()).add(backend.split(".")[0])
    assert names == own | set(owners)
    assert all(len(physics) == 1 for physics in owners.values())  # no field is declared by two physics


def test_a_field_declared_twice_with_different_specs_names_both_packages():
    a = field("cell.concentration", np.float64, (), "mol/m^3", "solute")
    same = field("cell.concentration", np.float64, (), "mol/m^3", "another description, the same field")
    other = field("cell.concentration", np.float64, (), "kg/m^3", "solute by mass")
    assert assemble([("pkg_a", a), ("pkg_b", same)])["cell.concentration"].unit == "mol/m^3"
    with pytest.raises(FieldConflictError, match=r"'cell.concentration' is declared twice .* by pkg_a .* by pkg_b"):
        assemble([("pkg_a", a), ("pkg_b", other)])
    clash = field("particle.radius", np.float64, (3,), "m", "a vector radius")
    with pytest.raises(FieldConflictError, match=r"by cosim .* by pkg_c"):
        assemble([("pkg_c", clash)])


def test_declared_writes_are_what_the_components_write():
    from solvers.hydraulics.declaration import DECLARATION as HYDRAULICS
    from solvers.hydraulics.vpn.component import WRITES as VPN_WRITES
    from solvers.mechanics.dem.component import WRITES as DEM_WRITES
    from solvers.mechanics.dem.declaration import DECLARATION as MECHANICS
    from solvers.thermal import create_fvm
    from solvers.thermal.declaration import DECLARATION as THERMAL

    assert set(HYDRAULICS.writes) == VPN_WRITES and set(MECHANICS.writes) == DEM_WRITES
    comp = create_fvm({}, BuildContext(None, [Material()]))
    assert set(THERMAL.writes) == comp.writes
    assert comp.optional_reads == THERMAL.optional_reads  # every optional read is declared with its sentence
    assert all(THERMAL.why(name) for name in comp.optional_reads)


def test_built_in_material_constants_agree_with_the_material_table():
    constants = registry.material_constants()
    for name, const in constants.items():
        field_info = Material.model_fields[name]
        low = next(getattr(m, k) for m in field_info.metadata for k in ("ge", "gt") if hasattr(m, k))
        high = next(getattr(m, k) for m in field_info.metadata for k in ("le", "lt") if hasattr(m, k))
        assert (low, high, field_info.default) == (const.low, const.high, const.default), name
    assert material_model() is Material  # no built-in backend adds a constant the table lacks


def test_physics_sections_and_mesh_physics_come_from_the_registry():
    assert registry.physics_sections()[:3] == ("mechanics", "hydraulics", "thermal")
    assert set(registry.mesh_physics()) == {"hydraulics", "thermal"}
    assert {"mechanics", "hydraulics", "thermal"} <= set(scene_model().model_fields)


class _Reader:
    """A component with an optional read, as cosim.wiring describes it."""

    name = "reader"
    writes = frozenset()

    def __init__(self):
        self.reads, self.optional_reads, self.connected = frozenset(), frozenset({"cell.temperature"}), None

    def connect(self, connected):
        self.connected = frozenset(connected)
        self.reads = self.connected


class _Writer:
    name = "writer"
    reads = frozenset()
    writes = frozenset({"cell.temperature"})


def test_an_optional_read_is_connected_when_written_or_prescribed_and_not_otherwise():
    for others, prescribed, expected in (([_Writer()], (), {"cell.temperature"}), ([], ("cell.temperature",),
                                         {"cell.temperature"}), ([], (), set())):
        reader = _Reader()
        resolve_reads([reader, *others], prescribed)
        assert reader.connected == expected and reader.reads == expected


def test_the_wiring_sentence_comes_from_the_declaration():
    decl = Declaration(physics="reader", reads=(Read("cell.temperature", required=False, reader="reader (heating)",
                                                     fix="enable [thermal]"),))
    assert unsourced_message(_Reader(), "cell.temperature", decl) == (
        "reader (heating) reads cell.temperature, which no component writes and the scene does not prescribe: "
        "enable [thermal]")
    assert "enable the component that writes it" in unsourced_message(_Reader(), "cell.temperature", None)


def test_a_declared_material_constant_needs_sound_bounds():
    with pytest.raises(ValueError, match="default 2.0 outside"):
        MaterialConstant("emissivity", "1", 0.0, 1.0, 2.0)
    with pytest.raises(ValueError, match="must be finite"):
        MaterialConstant("emissivity", "1", 0.0, float("inf"))


def test_mesh_attributes_are_declared_with_the_defaults_of_a_mesh_not_built_from_a_packing():
    mesh = SharedMesh.structured_box([[0, 0, 0], [1, 1, 1]], (1, 1, 1))
    assert mesh.particle_radii_built is None and mesh.resolution is None and mesh.pore_points is True
