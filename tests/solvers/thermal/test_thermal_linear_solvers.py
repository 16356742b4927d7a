"""The residual-checked linear solves of the implicit thermal steps (solvers.thermal.linear_solvers):
AMG-preconditioned Krylov agrees with LU, a failed solve falls back to LU or raises StepFailed
leaving the component as it was, never a diverged field."""

import numpy as np
import pytest
import scipy.sparse as sp

import solvers.thermal.linear_solvers as ls
from cosim.component import BuildContext, StepFailed
from cosim.fields import FieldStore
from cosim.materials import Material
from cosim.mesh import FLUID, SharedMesh
from solvers.thermal import create_fvm

SOLID = Material(density=2600.0, thermal_conductivity=420.0, heat_capacity=800.0)
WATER = {"density": 1000.0, "thermal_conductivity": 6.0, "heat_capacity": 4180.0}
ENDS = {"zmin": {"kind": "temperature", "value": 293.16}, "zmax": {"kind": "temperature", "value": 293.16}}


def porous_bar():
    """A skewed 4 x 4 x 16 box (1,536 tetrahedra), 30% of the cells water: contrast 70."""
    mesh = SharedMesh.structured_box([[0, 0, 0], [0.004, 0.004, 0.016]], (4, 4, 16))
    rng = np.random.default_rng(3)
    x = mesh.nodes.copy()
    for a in range(3):
        inside = (x[:, a] > mesh.box[0, a] + 1e-12) & (x[:, a] < mesh.box[1, a] - 1e-12)
        x[inside, a] += rng.uniform(-0.25, 0.25, inside.sum()) * 1e-3
    kind, particle = mesh.cell_kind.copy(), mesh.cell_particle.copy()
    pore = rng.random(mesh.n_cells) < 0.3
    kind[pore], particle[pore] = FLUID, -1
    return SharedMesh(x, mesh.cells, kind, particle, mesh.box)


def component(mesh, solver, **extra):
    comp = create_fvm({"initial_temperature": 333.16, "boundary": ENDS, "advection": False, "fluid": WATER,
                       "linear_solver": solver, **extra}, BuildContext(None, [SOLID]))
    store = FieldStore(mesh.entity_sizes())
    store.set_size("particle", 1)
    comp.initialize(mesh, store)
    return comp


@pytest.mark.parametrize("scheme", ["implicit", "tr_bdf2"])
@pytest.mark.parametrize("limiter", ["none", "monotone"])
def test_multigrid_krylov_agrees_with_lu(scheme, limiter):
    mesh = porous_bar()
    direct = component(mesh, "direct", scheme=scheme, correction_limiter=limiter)
    iterative = component(mesh, "iterative", scheme=scheme, correction_limiter=limiter)
    for _ in range(3):
        direct.step(0.05)
        iterative.step(0.05)
    # the solves alone (linear correction): a relative residual of 1e-10 times the condition number
    # (~1e4 at contrast 70, dt = 0.05 s) of ~300 K; measured 2.5e-7 K (implicit), 9e-8 K (tr_bdf2).
    # With the limiter, its face weights depend on the solutions, and a 1e-7 K difference moves a
    # weight that was at a bound: measured 1.1e-5 K / 3.9e-6 K
    tolerance = 1e-6 if limiter == "none" else 1e-4
    np.testing.assert_allclose(iterative.cell_temperature(), direct.cell_temperature(), rtol=0, atol=tolerance)
    solver = iterative.solver
    assert solver.iterations > 0 and solver.hierarchies == 1 and solver.factorizations == 0
    assert iterative._scheme.high_order_failures == 0
    if limiter == "monotone":
        assert iterative._scheme.low_solver.hierarchies == 1  # one hierarchy per operator, reused over the steps


def test_symmetric_operators_use_conjugate_gradients():
    a = sp.diags([-1.0, 2.0, -1.0], [-1, 0, 1], shape=(5, 5)).tocsr()
    assert ls.is_symmetric(a) and not ls.is_symmetric(a + sp.csr_matrix(([0.1], ([0], [1])), shape=(5, 5)))


def test_a_failed_krylov_solve_falls_back_to_lu(monkeypatch):
    mesh = porous_bar()
    reference = component(mesh, "direct")
    reference.step(0.05)
    monkeypatch.setattr(ls, "MAX_ITERATIONS", 1)  # no Krylov solve can reach 1e-10 in one iteration
    comp = component(mesh, "iterative")
    comp.step(0.05)
    assert comp.solver.factorizations >= 1  # the LU fallback was taken
    np.testing.assert_allclose(comp.cell_temperature(), reference.cell_temperature(), rtol=0, atol=1e-9)


def test_a_solve_that_cannot_succeed_raises_step_failed_and_changes_nothing(monkeypatch):
    mesh = porous_bar()
    comp = component(mesh, "iterative")
    comp.step(0.05)
    before, time = comp.cell_temperature(), comp.time
    monkeypatch.setattr(ls, "MAX_ITERATIONS", 1)
    monkeypatch.setattr(ls, "FALLBACK_DIRECT_LIMIT", 0)  # no LU fallback for this size
    with pytest.raises(StepFailed, match=r"thermal\.fvm: the linear solve did not converge"):
        comp.step(0.1)
    np.testing.assert_array_equal(comp.cell_temperature(), before)
    assert comp.time == time


def test_relative_residual_flags_non_finite_solutions():
    a = sp.identity(3, format="csr")
    assert ls.relative_residual(a, np.array([1.0, np.nan, 0.0]), np.ones(3)) == np.inf
    assert ls.relative_residual(a, np.ones(3), np.ones(3)) == 0.0
