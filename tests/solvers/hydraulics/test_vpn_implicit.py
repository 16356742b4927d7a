"""The implicit single-phase VPN: conservation, agreement with the explicit one, refusals, reuse.

Expected values: exact conservation of each connected part's mass (the EOS masses at the Newton
pressures, corrected per part to the total that the boundary fluxes allow); the explicit backend's
solution of the same problem (both converge to the same network ODE as the step shrinks).
"""

import numpy as np
import pytest

from cosim.fields import FieldStore
from cosim.mesh import SharedMesh
from solvers.hydraulics import create_vpn, create_vpn_implicit

BAR = [[0, 0, 0], [1e-2, 1e-3, 1e-3]]


def test_closed_network_conserves_mass():
    mesh = SharedMesh.structured_box([[0, 0, 0], [4e-3, 2e-3, 2e-3]], (4, 2, 2), solid=False)
    comp = create_vpn_implicit({"gamma": 0.2})  # PR water, liquid root
    comp.initialize(mesh, FieldStore())
    comp.impose(pressure=np.random.default_rng(1).uniform(1e5, 1e7, mesh.n_vp))
    m0 = comp.total_masses()[0]
    for _ in range(200):
        comp.step(1e-9)
    assert abs(comp.total_masses()[0] - m0) <= 1e-12 * m0  # the per-part total is kept exactly: round-off only
    assert np.ptp(comp.pressure) < 1e-3 * 1e7  # and it equalises
    assert comp.factorisations <= 3  # one LU reused over steps at fixed dt and mesh


def test_gas_pressurised_to_70_MPa_agrees_with_explicit():
    # PR air from 0.1 MPa, 70 MPa held at xmin (supercritical); the explicit run at max_dt is the reference
    mesh = SharedMesh.structured_box(BAR, (10, 1, 1), solid=False)
    options = {"initial_liquid_fraction": 0.0, "gamma": 0.1, "boundary": {"xmin": {"kind": "pressure", "value": 70e6}}}
    results = []
    for factory, dt in ((create_vpn, None), (create_vpn_implicit, 5e-10)):
        comp = factory(options)
        comp.initialize(mesh, FieldStore())
        while comp.time < 2e-7 * (1 - 1e-12):
            comp.step(min(dt or comp.max_dt(), 2e-7 - comp.time))
        results.append(comp.pressure.copy())
        assert np.all(np.isfinite(comp.pressure))
    # first order in time, 400 implicit steps over the transient (measured 0.35 %; 1.4 % with 100 steps)
    assert np.max(np.abs(results[1] - results[0])) < 0.01 * 70e6


