"""Every shipped backend passes the Component contract's conformance checks (cosim.testing).

Each case builds a small problem of its own (a structured box) with the initial values the
component reads, as a coupler's initial exchange would.
"""

import numpy as np
import pytest

from cosim.component import BuildContext
from cosim.fields import FieldStore
from cosim.materials import Material
from cosim.mesh import SharedMesh
from cosim.testing import check_component
from solvers.thermal import create_fem, create_fvm

BAR = [[0, 0, 0], [2e-3, 2e-3, 1e-2]]
COOLED = {"zmin": {"kind": "temperature", "value": 293.16}}


def _thermal(factory):
    def make():
        mesh = SharedMesh.structured_box(BAR, (1, 1, 6))
        fields = FieldStore(mesh.entity_sizes())
        fields.set_size("particle", 1)
        comp = factory({"initial_temperature": 323.16, "boundary": COOLED, "scheme": "implicit"},
                       BuildContext(None, [Material()]))
        comp.initialize(mesh, fields)
        comp.publish(fields)
        return comp, fields
    return make


@pytest.mark.parametrize("factory", [create_fvm, create_fem], ids=["thermal.fvm", "thermal.fem"])
def test_thermal_backends_conform(factory):
    check_component(_thermal(factory), dt=0.5)


def test_dem_conforms():
    """mechanics.dem, dynamic, on a small bonded packing pulled at one end and warmed (it reads
    particle.temperature; T_ref is taken at the first receive, inside the check)."""
    from cosim.specimen import random_packing
    from solvers.mechanics.dem import create

    spec = random_packing([3e-3, 3e-3, 4e-3], (0.4e-3, 0.6e-3), n=30, overlap=0.3, seed=5)

    def make():
        fields = FieldStore()
        comp = create({"thermal_expansion": True, "boundaries": [
            {"region": "zmin", "kind": "fixed"}, {"region": "zmax", "kind": "velocity", "velocity": [0, 0, 0.5]}]},
            BuildContext(spec, [Material()]))
        comp.initialize(None, fields)
        fields["particle.temperature"] = np.full(spec.n_particles, 333.16)  # thermal's initial publish
        return comp, fields

    dem_dt = create({}, BuildContext(spec, [Material()])).max_dt()
    check_component(make, dt=20 * dem_dt)


def _hydraulics(factory, dt_scale):
    """A 10-pore liquid bar, pressure held at xmin, a mass outflow at xmax; pores read the
    temperature the thermal component published at the initial exchange."""
    from solvers.hydraulics import create_vpn, create_vpn_implicit  # noqa: F401

    def make():
        mesh = SharedMesh.structured_box([[0, 0, 0], [0.01, 0.0005, 0.0005]], (10, 1, 1), solid=False)
        fields = FieldStore(mesh.entity_sizes())
        fields.set_size("particle", 1)
        fields["cell.temperature"] = np.linspace(293.15, 313.15, mesh.n_cells)
        comp = factory({"liquid": {"backend": "linear", "fluid": "water"}, "read_temperature": True,
                        "initial_pressure": 1e5,
                        "boundary": {"xmin": {"kind": "pressure", "value": 2e5},
                                     "xmax": {"kind": "mass_flow", "value": -1e-9}}})
        comp.initialize(mesh, fields)
        comp.publish(fields)
        return comp, fields
    return make


def _thermal_fvm_advected(scheme):
    def make():
        mesh = SharedMesh.structured_box(BAR, (1, 1, 6), solid=False)
        fields = FieldStore(mesh.entity_sizes())
        fields.set_size("particle", 1)
        comp = create_fvm({"initial_temperature": 323.16, "boundary": COOLED, "scheme": scheme, "advection": True},
                          BuildContext(None, []))
        rng = np.random.default_rng(0)
        fields["channel.mass_flux"] = rng.normal(size=mesh.n_channels) * 1e-7
        fields["boundary.mass_flux"] = rng.normal(size=len(mesh.boundary_cell)) * 1e-7
        fields["contact_channel.mass_flux"] = np.zeros(0)
        comp.initialize(mesh, fields)
        comp.publish(fields)
        return comp, fields
    return make


def test_explicit_pore_network_conforms():
    from solvers.hydraulics import create_vpn

    check_component(_hydraulics(create_vpn, 1.0), dt=1e-12)


def test_implicit_pore_network_conforms():
    from solvers.hydraulics import create_vpn_implicit

    check_component(_hydraulics(create_vpn_implicit, 1.0), dt=1e-9)


def test_pore_temperatures_come_from_the_published_field():
    from solvers.hydraulics import create_vpn_implicit

    comp, fields = _hydraulics(create_vpn_implicit, 1.0)()
    np.testing.assert_array_equal(comp.temperature, fields["cell.temperature"][comp.mesh.fluid_cells])


def test_pore_temperatures_published_after_initialize_set_the_initial_state():
    # thermal initialised after hydraulics: its field arrives at the first receive, and the pores
    # start at the initial pressure at those temperatures (not at initial_temperature's density)
    from solvers.hydraulics import create_vpn_implicit

    mesh = SharedMesh.structured_box([[0, 0, 0], [0.01, 0.0005, 0.0005]], (10, 1, 1), solid=False)
    fields = FieldStore(mesh.entity_sizes())
    fields.set_size("particle", 1)
    comp = create_vpn_implicit({"liquid": {"backend": "linear", "fluid": "water"}, "read_temperature": True,
                                "initial_pressure": 1e5, "initial_temperature": 293.15})
    comp.initialize(mesh, fields)
    fields["cell.temperature"] = np.full(mesh.n_cells, 333.15)
    comp.receive(fields)
    np.testing.assert_array_equal(comp.temperature, 333.15)
    # 1e-11: P(rho(P)) to one ulp of rho times K/rho0, 2.2e6 * 1.1e-13 = 2.5e-7 Pa (without the
    # re-imposed state the pores would be ~18 MPa: 293 K water sealed and heated to 333 K)
    np.testing.assert_allclose(comp.pressure, 1e5, rtol=1e-11)
    mass = comp.total_masses()[0]
    fields["cell.temperature"] = np.full(mesh.n_cells, 334.15)  # later receives keep the masses
    comp.receive(fields)
    assert comp.total_masses()[0] == mass and comp.pressure.min() > 1e5 + 1e5  # sealed, heated by 1 K


@pytest.mark.parametrize("scheme", ["tr_bdf2", "explicit"])
def test_thermal_fvm_with_advection_and_the_monotone_correction_conforms(scheme):
    check_component(_thermal_fvm_advected(scheme), dt=0.5)


def _two_phase_network():
    from solvers.hydraulics import create_vpn_implicit

    def make():
        mesh = SharedMesh.structured_box(BAR, (1, 1, 6), solid=False)
        fields = FieldStore(mesh.entity_sizes())
        fields.set_size("particle", 1)
        fields["cell.temperature"] = np.linspace(283.15, 293.15, mesh.n_cells)
        comp = create_vpn_implicit({"initial_liquid_fraction": 0.8, "gamma": 0.05, "read_temperature": True,
                                    "boundary": {"zmin": {"kind": "pressure", "value": 2e5, "liquid_fraction": 1.0}}},
                                   BuildContext(None, [Material()]))
        comp.initialize(mesh, fields)
        comp.publish(fields)
        return comp, fields
    return make


def test_implicit_two_phase_network_conforms():
    check_component(_two_phase_network(), dt=1e-3)
