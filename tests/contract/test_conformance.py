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
