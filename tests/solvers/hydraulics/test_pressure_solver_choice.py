"""The two-phase network's pressure preconditioners (solvers/hydraulics/vpn/pressure_factors.py) and
``hydraulics.pressure_solver``: the nested-dissection LU is an exact solve of its matrix (a wrong
permutation would not be), the AMG path is taken when asked and gives the LU path's step to the
Newton tolerance, and a bad value is one line naming the key and the allowed values."""

import numpy as np
import pytest

from cosim.fields import FieldStore
from cosim.mesh import SharedMesh
from solvers.hydraulics import create_vpn_implicit
from solvers.hydraulics.vpn import pressure_factors
from solvers.hydraulics.vpn.implicit_two_phase_algebra import pressure_matrix
from solvers.hydraulics.vpn.pressure_factors import AmgHierarchy, OrderedLU, choose_solver

T0 = 323.16


def _matrix(rng, n=300):
    """A pressure matrix of a random network (capacitances plus two weighted phase Laplacians, one held pore)."""
    i = rng.integers(0, n, 3 * n)
    j = (i + rng.integers(1, n, 3 * n)) % n
    g = 10.0 ** rng.uniform(-8, 0, (2, 3 * n))
    w = np.stack([np.full(n, 1e-3), rng.uniform(0.5, 1.5, n)])
    dmass = np.zeros((2, 2, n))
    dmass[0, 0], dmass[1, 0] = 1e-6 * rng.uniform(1, 2, n), 1e-5 * rng.uniform(1, 2, n)
    return pressure_matrix(1.0, n, w, dmass, i, j, g, np.array([0]), np.ones((2, 1)))


@pytest.mark.parametrize("metis", [True, False])
def test_the_ordered_lu_solves_its_matrix(monkeypatch, metis):
    if not metis:  # pymetis absent: SuperLU's own ordering
        monkeypatch.setattr(pressure_factors, "nested_dissection_order", lambda matrix: None)
    rng = np.random.default_rng(5)
    A = _matrix(rng)
    b = rng.standard_normal(A.shape[0])
    x = OrderedLU(A).solve(b)
    d = 1.0 / np.sqrt(A.diagonal())
    # the Jacobi-scaled residual of a backward-stable direct solve: ~eps times the scaled
    # matrix's condition (~1e4 here), so 1e-10 leaves two decades of margin
    assert np.linalg.norm(d * (b - A @ x)) <= 1e-10 * np.linalg.norm(d * b)


def test_auto_takes_the_lu_below_the_threshold_and_amg_above():
    assert choose_solver("auto", 55_566) == "lu"
    assert choose_solver("auto", pressure_factors.AMG_AUTO_PORES) == "amg"
    assert choose_solver("amg", 10) == "amg" and choose_solver("lu", 10**7) == "lu"
    with pytest.raises(ValueError, match="hydraulics.pressure_solver"):
        choose_solver("cholesky", 10)


def _box_run(solver, steps=3, dt=1e-3):
    """A closed all-fluid box, the §4 state (80% water, 20% air, 0.1 MPa), ends cooled 2.4 K per step."""
    mesh = SharedMesh.structured_box([[0, 0, 0], [6e-3] * 3], (6, 6, 6), solid=False)  # 1,296 pores
    comp = create_vpn_implicit({"initial_liquid_fraction": 0.8, "initial_pressure": 1e5, "initial_temperature": T0,
                                "read_temperature": True, "pressure_solver": solver})
    fields = FieldStore(mesh.entity_sizes())
    z = (mesh.centroids[:, 2] - mesh.box[0][2]) / (mesh.box[1][2] - mesh.box[0][2])
    fields["cell.temperature"] = np.full(len(z), T0)
    comp.initialize(mesh, fields)
    masses = [comp.total_masses()]
    for step in range(steps):
        fields["cell.temperature"] = T0 - 2.4 * (step + 1) * (2.0 * z - 1.0) ** 2
        comp.receive(fields)
        comp.step(dt)
        masses.append(comp.total_masses())
    return comp, np.array(masses)


@pytest.mark.parametrize("dt", [1e-3, 1.0])
def test_the_amg_path_is_taken_and_agrees_with_the_lu_path(dt):
    amg, amg_masses = _box_run("amg", dt=dt)
    lu, _ = _box_run("lu", dt=dt)
    assert isinstance(amg._pressure_factor.lu, AmgHierarchy)
    assert isinstance(lu._pressure_factor.lu, OrderedLU)
    assert amg.pressure_solves > 0
    # both stop at the Newton tolerance 1e-10 of the pores' masses; the flux-form round-off leaves
    # ~1e-7 relative pressure noise in these liquid-rich pores at 1 s steps (module docstring of
    # implicit_two_phase), far less at 1e-3 s
    np.testing.assert_allclose(amg.pressure, lu.pressure, rtol=1e-6)
    np.testing.assert_allclose(amg.liquid_fraction, lu.liquid_fraction, rtol=1e-6)
    # a closed box: each phase's mass per step to 1e-12 relative (the flux form is exact)
    assert np.max(np.abs(np.diff(amg_masses, axis=0)) / amg_masses[:-1]) <= 1e-12


def test_a_bad_pressure_solver_is_one_line_naming_the_key():
    with pytest.raises(ValueError) as err:
        create_vpn_implicit({"initial_liquid_fraction": 0.8, "pressure_solver": "cholesky"})
    message = str(err.value)
    assert "\n" not in message and "pressure_solver" in message and "cholesky" in message
    assert "'lu'" in message and "'amg'" in message and "'auto'" in message
