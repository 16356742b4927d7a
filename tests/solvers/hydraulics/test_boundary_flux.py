"""Boundary and contact-channel mass fluxes published by both network backends.

Expected values: mass balance of the network (eq. 3 summed over the pores: the channel fluxes
cancel pairwise), so the published boundary outflows, averaged over the steps since the last
receive, times the time stepped equal minus the change of the network's mass; zero on solid and
impervious faces; positive out of the specimen.
"""

import numpy as np
import pytest

from cosim.fields import FieldStore
from cosim.mesh import SharedMesh
from solvers.hydraulics import create_vpn, create_vpn_implicit

BAR = [[0, 0, 0], [0.01, 0.0005, 0.0005]]
BOUNDARY = {"xmin": {"kind": "pressure", "value": 2e5},
            "xmax": {"kind": "mass_flow", "value": -2e-9}}  # [kg/s] out of the specimen


def _run(factory, dt, n):
    mesh = SharedMesh.structured_box(BAR, (10, 1, 1), solid=False)
    fields = FieldStore(mesh.entity_sizes())
    fields.set_size("particle", 1)
    comp = factory({"liquid": {"backend": "linear", "fluid": "water"}, "gamma": 1.0, "initial_pressure": 1e5,
                    "boundary": BOUNDARY})
    comp.initialize(mesh, fields)
    m0 = sum(comp.total_masses())
    comp.receive(fields)
    for _ in range(n):
        comp.step(dt)
    comp.publish(fields)
    return mesh, comp, fields, m0


@pytest.mark.parametrize("factory, dt, n", [(create_vpn, 2e-13, 200), (create_vpn_implicit, 1e-10, 5)],
                         ids=["vpn", "vpn_implicit"])
def test_boundary_outflow_equals_the_loss_of_mass(factory, dt, n):
    mesh, comp, fields, m0 = _run(factory, dt, n)
    out = fields["boundary.mass_flux"]
    assert out.shape == (len(mesh.boundary_cell),)
    np.testing.assert_array_equal(out, fields["boundary.liquid_mass_flux"] + fields["boundary.gas_mass_flux"])
    lost = m0 - sum(comp.total_masses())
    assert abs(lost) > 1e-6 * m0  # something did flow (1e-5 of the content here)
    # 1e-14 of the content: the loss is the difference of two totals of the pore masses, each a
    # sum exact to a few ulps (measured 2e-16 explicit, 9e-16 implicit)
    assert abs(out.sum() * dt * n - lost) <= 1e-14 * m0
    held = mesh.boundary_faces("xmin")
    drawn = mesh.boundary_faces("xmax")
    assert np.all(out[held] < 0)  # flows in where the pressure is held higher
    np.testing.assert_allclose(out[drawn].sum(), 2e-9, rtol=1e-12)  # the prescribed outflow, by area
    others = np.setdiff1d(np.arange(len(out)), np.concatenate([held, drawn]))
    np.testing.assert_array_equal(out[others], 0.0)  # impervious faces carry nothing
    # no contact channels on this mesh: zero rows, published all the same
    for name in ("mass_flux", "liquid_mass_flux", "gas_mass_flux", "aperture"):
        assert fields[f"contact_channel.{name}"].shape == (0,)


@pytest.mark.parametrize("factory, dt, n", [(create_vpn, 2e-13, 20), (create_vpn_implicit, 1e-10, 3)],
                         ids=["vpn", "vpn_implicit"])
def test_publish_after_steps_is_pure_and_the_averages_restart_after_a_receive(factory, dt, n):
    from cosim.testing import fields_equal, published

    mesh, comp, fields, _ = _run(factory, dt, n)
    first, second = published(comp, fields), published(comp, fields)
    assert not fields_equal(first, second)  # a second publish gives the same averages
    comp.receive(fields)
    assert not fields_equal(first, published(comp, fields))  # a receive alone does not reset them
    comp.step(dt)
    one_step = published(comp, fields)["boundary.mass_flux"]
    # after the receive the average is that of the one new step: the outflow at the xmax faces is
    # the prescribed one exactly, at xmin the flux of this step alone (not the mean of n + 1)
    np.testing.assert_allclose(one_step[mesh.boundary_faces("xmax")].sum(), 2e-9, rtol=1e-12)
    assert not np.array_equal(one_step, first["boundary.mass_flux"])
