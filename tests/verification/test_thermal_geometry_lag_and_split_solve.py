"""The heat operator kept through small moves of the mesh (``thermal.geometry_tolerance``), and the
split solve (Jacobi rows + an exact stiff block) of strongly diagonal step matrices.

Expected values: the altitude of the unit right tetrahedron, 1/sqrt(3) (3 V / A of its slanted face,
V = 1/6, A = sqrt(3)/2); the energy balance of an adiabatic box (each face flux leaves one cell and
enters the other whatever geometry the conductances were taken at, and the capacities follow the
moved volumes); the solution of the linear system from scipy's sparse LU.
"""

import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as spla
from test_thermal_conservation import SOLID, porous_box
from thermal_helpers import fields_for

from cosim.component import BuildContext
from solvers.thermal import create_fvm
from solvers.thermal.finite_volume_operator import cell_heights, geometry_lag
from solvers.thermal.linear_solvers import REFINE_RTOL, SparseSolver, relative_residual, row_contraction


def test_cell_height_is_the_smallest_altitude():
    nodes = np.array([[0.0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1]])
    cells = np.array([[0, 1, 2, 3]])
    # 1e-15: round-off of the cross products
    assert abs(cell_heights(nodes, cells)[0] - 1.0 / np.sqrt(3.0)) < 1e-15
    moved = nodes.copy()
    moved[3, 2] += 0.01  # the apex moved 0.01: lag 0.01 sqrt(3)
    assert abs(geometry_lag(moved, nodes, cells, cell_heights(nodes, cells)) - 0.01 * np.sqrt(3.0)) < 1e-15


def moved_box(tolerance, shifts):
    """The porous box (adiabatic walls), its interior nodes shifted by ``shifts[k]`` (fraction of the
    cell size, in a fixed random direction) before step k; ``(component, e0, builds)``."""
    mesh, t0 = porous_box()
    comp = create_fvm({"scheme": "implicit", "geometry_tolerance": tolerance}, BuildContext(None, [SOLID]))
    store = fields_for(mesh)
    store["cell.temperature"] = t0
    comp.initialize(mesh, store)
    e0 = comp.energy()
    x0 = mesh.nodes.copy()
    lo, hi = mesh.box
    inner = np.all((x0 > lo + 1e-9) & (x0 < hi - 1e-9), axis=1)
    direction = np.random.default_rng(5).normal(size=x0.shape) * inner[:, None]
    h = float(cell_heights(x0, mesh.cells).min())
    for shift in shifts:
        mesh.move_nodes(x0 + shift * h * direction / np.abs(direction).max(), 1.0)
        comp.receive(store)
        comp.step(0.05)
    return comp, e0, comp.operator_builds


def test_the_operator_is_kept_within_the_tolerance_and_the_energy_balance_holds():
    shifts = [1e-4, 2e-4, 3e-4, 5e-3, 5.1e-3]
    lagged, e0, builds = moved_box(1e-3, shifts)
    # built at the start, kept for the three moves within 1e-3 of a cell's altitude, rebuilt at the
    # fourth (5e-3 > 1e-3 since the build), kept at the fifth (1e-4 since the fourth)
    assert builds == 2
    # 1e-12 relative: adiabatic walls, 5 steps of round-off (~1e-16 each); the lag does not touch it
    assert abs(lagged.energy() - e0) < 1e-12 * e0
    exact, e0_exact, builds_exact = moved_box(0.0, shifts)
    assert builds_exact == 6 and abs(exact.energy() - e0_exact) < 1e-12 * e0_exact
    # the lag changes the conductances by ~1e-3: the temperatures by far less than their 40 K range
    # (a lag error of order tolerance x the step's change; 1e-3 K bounds it with margin)
    diff = np.abs(lagged.cell_temperature() - exact.cell_temperature()).max()
    assert 0 < diff < 1e-3


def stiff_system(n=400, n_stiff=12, seed=0):
    """A step-like matrix C/dt + K: a random graph Laplacian K plus a dominant diagonal, with
    ``n_stiff`` rows whose coupling is ~the diagonal (slivers at a large Fourier number)."""
    rng = np.random.default_rng(seed)
    rows = rng.integers(0, n, 6 * n)
    cols = rng.integers(0, n, 6 * n)
    keep = rows != cols
    g = sp.coo_matrix((rng.random(keep.sum()), (rows[keep], cols[keep])), shape=(n, n)).tocsr()
    g = g + g.T
    lap = sp.diags(np.asarray(g.sum(axis=1)).ravel()) - g
    cap = np.full(n, 1e3)
    cap[rng.choice(n, n_stiff, replace=False)] = 2.0  # small cells: row contraction ~1
    return (sp.diags(cap) + lap).tocsr(), rng.normal(size=n) * cap


def test_the_split_solve_reaches_the_refined_residual_without_a_factorisation():
    a_mat, b = stiff_system()
    rho = row_contraction(a_mat)
    assert rho.max() > 0.5 and np.count_nonzero(rho > 0.02) == 12  # the stiff rows are there
    solver = SparseSolver("direct")
    solver.jacobi_below = 0.02
    x = solver.solve(a_mat, b, np.zeros(len(b)))
    assert solver.split_solves == 1 and solver.factorizations == 0
    assert relative_residual(a_mat, x, b) <= REFINE_RTOL
    # 1e-10: the 1e-13 residual times the matrix's condition (~1e3)
    np.testing.assert_allclose(x, spla.spsolve(a_mat.tocsc(), b), rtol=1e-10)


def test_the_split_solve_leaves_large_steps_to_the_lu():
    a_mat, b = stiff_system(n_stiff=200)  # half the rows stiff: a large step
    solver = SparseSolver("direct")
    solver.jacobi_below = 0.02
    solver.solve(a_mat, b, np.zeros(len(b)))
    assert solver.split_solves == 0 and solver.factorizations == 1
    off = SparseSolver("direct")  # the callers' default: never split
    off.solve(*stiff_system(), np.zeros(400))
    assert off.split_solves == 0 and off.factorizations == 1


def test_a_restored_run_steps_with_the_saved_runs_kept_operator():
    """The contract's bit-identical restore, through lagged moves: the operator the saved run kept
    (built at older nodes) is rebuilt there after a restore into a component that has another."""
    mesh, t0 = porous_box()
    comp = create_fvm({"scheme": "implicit", "geometry_tolerance": 1e-2}, BuildContext(None, [SOLID]))
    store = fields_for(mesh)
    store["cell.temperature"] = t0
    comp.initialize(mesh, store)
    x0 = mesh.nodes.copy()
    h = float(cell_heights(x0, mesh.cells).min())
    lo, hi = mesh.box
    inner = np.all((x0 > lo + 1e-9) & (x0 < hi - 1e-9), axis=1)

    def moved(shift):
        x = x0.copy()
        x[inner, 2] += shift * h
        return x

    mesh.move_nodes(moved(1e-3), 1.0)
    comp.step(0.05)  # the operator of x0 kept
    saved, nodes = comp.save_state(), mesh.nodes.copy()
    mesh.move_nodes(moved(1.5e-3), 1.0)
    comp.step(0.05)  # still that of x0
    first = comp.cell_temperature()
    mesh.move_nodes(moved(5e-2), 1.0)
    comp.step(0.05)  # rebuilt at the new nodes
    mesh.move_nodes(nodes, 1.0)  # back to the saved state, as a coupler restores
    comp.restore_state(saved)
    mesh.move_nodes(moved(1.5e-3), 1.0)
    comp.step(0.05)  # with the operator of x0 again, not one built at these nodes
    np.testing.assert_array_equal(comp.cell_temperature(), first)


def test_the_stiff_blocks_lu_is_kept_for_a_moved_matrix_and_restored():
    """A later matrix with the same stiff rows (every entry moved by 1e-5, as over a DEM step) is solved
    with the first block's LU (no second block factorisation) to the same residual, against scipy's
    direct solve; one moved by 30% in the stiff block takes its own LU (the kept one would not refine in
    6 iterations); a solver restored from the reference state solves bit for bit as the first one."""
    a_mat, b = stiff_system()
    solver = SparseSolver("direct")
    solver.jacobi_below = 0.02
    solver.solve(a_mat, b, np.zeros(len(b)))
    assert solver.block_factorizations == 1
    state = solver.reference_state()
    moved = a_mat.copy()
    moved.data *= 1.0 + 1e-5 * np.random.default_rng(1).standard_normal(len(moved.data))
    moved = ((moved + moved.T) * 0.5).tocsr()
    x = solver.solve(moved, b, np.zeros(len(b)))
    assert solver.split_solves == 2 and solver.block_factorizations == 1  # the kept LU served
    assert relative_residual(moved, x, b) <= REFINE_RTOL
    # 1e-10: the 1e-13 residual times the matrix's condition (~1e3)
    np.testing.assert_allclose(x, spla.spsolve(moved.tocsc(), b), rtol=1e-10)
    restored = SparseSolver("direct")
    restored.jacobi_below = 0.02
    restored.restore_reference(state)
    np.testing.assert_array_equal(restored.solve(moved, b, np.zeros(len(b))), x)
    far = moved.copy()
    stiff = np.flatnonzero(row_contraction(moved) > 0.02)
    d = far.diagonal()
    d[stiff] *= 1.3  # the stiff block's diagonal 30% larger: still stiff, but the kept LU is far off
    far.setdiag(d)
    y = solver.solve(far, b, np.zeros(len(b)))
    assert solver.block_factorizations == 2
    np.testing.assert_allclose(y, spla.spsolve(far.tocsc(), b), rtol=1e-10)


def test_the_kept_block_serves_while_its_rows_hold_the_stiff_ones_and_grows_to_new_ones():
    """At a DEM step a few rows cross ``jacobi_below`` as the mesh moves and the capacities change: when
    the stiff rows are among the kept block's (one of them no longer stiff: the threshold moved past it)
    the kept LU serves, that row solved exactly too; a new stiff row (a cell's capacity 500 times smaller)
    factorises the block of the union with the kept rows, the row no longer stiff included, which then
    serves the new matrix at either threshold. Every solution against scipy's direct solve."""
    a_mat, b = stiff_system()
    rho = row_contraction(a_mat)
    stiff = np.flatnonzero(rho > 0.02)
    weakest = stiff[np.argmin(rho[stiff])]
    fewer = 0.5 * (rho[weakest] + np.sort(rho[stiff])[1])  # a threshold past the weakest stiff row
    new = np.setdiff1d(np.arange(len(b)), stiff)[0]
    moved = a_mat.tolil()
    moved[new, new] = a_mat[new, new] - 1e3 + 2.0  # its capacity 1e3 -> 2 (stiff_system's small cells)
    moved = moved.tocsr()
    solver = SparseSolver("direct")

    def check(m, jacobi_below, stiff_rows):
        solver.jacobi_below = jacobi_below
        assert np.array_equal(np.flatnonzero(row_contraction(m) > jacobi_below), stiff_rows)
        x = solver.solve(m, b, np.zeros(len(b)))
        # 1e-10: the 1e-13 residual times the matrix's condition (~1e3)
        np.testing.assert_allclose(x, spla.spsolve(m.tocsc(), b), rtol=1e-10)

    check(a_mat, 0.02, stiff)
    assert solver.block_factorizations == 1 and np.array_equal(solver._split_block.rows, stiff)
    check(a_mat, fewer, np.setdiff1d(stiff, [weakest]))
    assert solver.block_factorizations == 1  # the kept block served
    check(moved, fewer, np.union1d(np.setdiff1d(stiff, [weakest]), [new]))
    assert solver.block_factorizations == 2
    assert np.array_equal(solver._split_block.rows, np.union1d(stiff, [new]))  # the union's block
    check(moved, 0.02, np.union1d(stiff, [new]))
    check(moved, fewer, np.union1d(np.setdiff1d(stiff, [weakest]), [new]))
    assert solver.block_factorizations == 2 and solver.split_solves == 5 and solver.factorizations == 0
