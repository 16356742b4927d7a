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
