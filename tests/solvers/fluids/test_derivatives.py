"""EOS derivatives (solvers.fluids.derivatives) and the rigid sealed pore.

Expected values: the linear model's closed form (dP/dT)_rho = K beta_T and K_T = K; CoolProp's
analytic HEOS derivatives (IAPWS-95: 0.4506 MPa/K, 2.18 GPa at 293.15 K, 0.1 MPa); the issue's
Peng-Robinson + Peneloux figures (7.25 GPa, 5.5 MPa/K there); and a rigid sealed pore heated by
dT, whose pressure must rise by (dP/dT)_rho dT of its own model (constant mass and volume).
"""

import numpy as np
import pytest

from cosim.fields import FieldStore
from cosim.mesh import SharedMesh
from solvers.fluids import fluid_model
from solvers.fluids.derivatives import coolprop_reference_derivatives, eos_derivatives, thermal_pressure_coefficient
from solvers.hydraulics import create_vpn_implicit

LIQUIDS = {"linear": {}, "peng_robinson": {"root": "liquid"}, "coolprop": {}}


def test_linear_water_derivatives_are_its_closed_form():
    m = fluid_model("linear", "water")
    rho, bulk, dpdt = eos_derivatives(m, 1e5, 293.15)
    c = m.constants
    np.testing.assert_allclose(dpdt, c.bulk_modulus * c.thermal_expansion, rtol=1e-9)  # round-off of the difference
    np.testing.assert_allclose(bulk, c.bulk_modulus * rho / c.reference_density, rtol=1e-12)


def test_derivatives_against_iapws95_and_the_issue_figures():
    ref = coolprop_reference_derivatives(1e5, 293.15)
    np.testing.assert_allclose(ref[2], 0.4506e6, rtol=1e-3)  # IAPWS-95 (issue 11: 0.45 MPa/K)
    np.testing.assert_allclose(ref[1], 2.18e9, rtol=5e-3)  # issue 11: 2.18 GPa
    cp = eos_derivatives(fluid_model("coolprop", "water"), 1e5, 293.15)
    for got, want in zip(cp, ref):
        np.testing.assert_allclose(got, want, rtol=1e-6)  # central difference (delta 1e-3 K) vs analytic
    pr = eos_derivatives(fluid_model("peng_robinson", "water", root="liquid"), 1e5, 293.15)
    np.testing.assert_allclose(pr[1], 7.25e9, rtol=1e-2)  # issue 11's figures, given to 3 digits
    np.testing.assert_allclose(pr[2], 5.5e6, rtol=1e-2)


@pytest.mark.parametrize("backend", list(LIQUIDS))
def test_rigid_sealed_pore_gains_dP_dT_times_dT(backend):
    mesh = SharedMesh.structured_box([[0, 0, 0], [1e-3, 1e-3, 1e-3]], (1, 1, 1), solid=False)
    fields = FieldStore(mesh.entity_sizes())
    fields.set_size("particle", 1)
    T0, dT = 293.15, 1e-2
    fields["cell.temperature"] = np.full(mesh.n_cells, T0)
    comp = create_vpn_implicit({"liquid": {"backend": backend, "fluid": "water", **LIQUIDS[backend]},
                                "initial_pressure": 1e5, "read_temperature": True})
    comp.initialize(mesh, fields)
    P0, rho0 = comp.pressure.copy(), comp.liquid_density.copy()
    mass = comp.total_masses()[0]
    fields["cell.temperature"] = np.full(mesh.n_cells, T0 + dT)
    comp.receive(fields)
    comp.step(1.0)
    dpdt = thermal_pressure_coefficient(comp.liquid, rho0, np.full_like(P0, T0 + 0.5 * dT))
    # 1e-6: dP/dT taken at the midpoint temperature makes the Taylor error third order,
    # (dT^2 / 24) d3P/dT3 / (dP/dT) < 1e-7 for these models
    np.testing.assert_allclose(comp.pressure - P0, dpdt * dT, rtol=1e-6)
    assert comp.total_masses()[0] == pytest.approx(mass, rel=1e-14)  # sealed: the mass stays (round-off)
