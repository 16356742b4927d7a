"""The implicit two-phase network's reused pressure factorisation on a closed network at long steps
(solvers/hydraulics/vpn/implicit_two_phase_pressure.py: solve_pressure_system with the parts' coarse
correction). A closed all-fluid box with the paper's §4 state (80% water, 20% air, 0.1 MPa), its
ends cooled, at 1 s steps: the pressure matrix is a Laplacian regularised only by the pores'
capacitances, so without the coarse correction the last step's LU misses the mean pressure and the
matrix is refactorised every step. Expected: one factorisation for three steps, and the same
pressures as a run that factorises afresh at every step (the direct solve)."""

import numpy as np

from cosim.fields import FieldStore
from cosim.mesh import SharedMesh
from solvers.hydraulics import create_vpn_implicit

T0 = 323.16


def _box_run(refactorise_every_step: bool):
    mesh = SharedMesh.structured_box([[0, 0, 0], [6e-3] * 3], (6, 6, 6), solid=False)  # 1,296 pores
    comp = create_vpn_implicit({"initial_liquid_fraction": 0.8, "initial_pressure": 1e5, "initial_temperature": T0,
                                "read_temperature": True})
    fields = FieldStore(mesh.entity_sizes())
    z = (mesh.centroids[:, 2] - mesh.box[0][2]) / (mesh.box[1][2] - mesh.box[0][2])
    fields["cell.temperature"] = np.full(len(z), T0)
    comp.initialize(mesh, fields)
    for step in range(3):
        fields["cell.temperature"] = T0 - 2.4 * (step + 1) * (2.0 * z - 1.0) ** 2  # ends 2.4 K colder per step
        comp.receive(fields)
        if refactorise_every_step:
            comp._pressure_factor = None
        comp.step(1.0)
    return comp


def test_a_closed_box_at_long_steps_keeps_its_pressure_factorisation():
    reused, fresh = _box_run(False), _box_run(True)
    assert reused.pressure_factorisations == 1
    assert fresh.pressure_factorisations == 3
    # the same pressures to 1e-6 relative: both stop at the Newton tolerance, whose flux-form
    # round-off leaves ~1e-7 relative pressure noise in these liquid-rich pores at 1 s steps
    # (module docstring of implicit_two_phase; measured 1.5e-7 here)
    np.testing.assert_allclose(reused.pressure, fresh.pressure, rtol=1e-6)
    np.testing.assert_allclose(reused.liquid_fraction, fresh.liquid_fraction, rtol=1e-6)
