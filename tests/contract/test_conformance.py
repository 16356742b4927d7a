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
