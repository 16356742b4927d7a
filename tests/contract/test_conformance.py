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


@pytest.mark.parametrize("scheme", ["tr_bdf2", "explicit"])
def test_thermal_fvm_with_advection_and_the_monotone_correction_conforms(scheme):
    check_component(_thermal_fvm_advected(scheme), dt=0.5)
