"""Speed without a change of result: the nested-dissection LU order, factorisations and hierarchies
reused for changed matrices (solvers.thermal.linear_solvers), the compiled limiter passes
(solvers.thermal.limiter_kernels) and the conduction operator kept while only the heat capacity and
the fluxes change (solvers.thermal.fvm)."""

import numpy as np
import pytest
import scipy.sparse as sp
import scipy.sparse.linalg as spla

import solvers.thermal.linear_solvers as ls
from cosim.component import BuildContext
from cosim.fields import FieldStore
from cosim.materials import Material
from cosim.mesh import FLUID, SharedMesh
from solvers.thermal import create_fvm
from solvers.thermal.limited_correction import iterative_zalesak_arrays
from solvers.thermal.limiter_kernels import iterative_zalesak, vertex_bounds
from solvers.thermal.ordering import OrderedLU, nested_dissection

SOLID = Material(density=2600.0, thermal_conductivity=3.0, heat_capacity=800.0)
ENDS = {"zmin": {"kind": "temperature", "value": 293.16}, "zmax": {"kind": "temperature", "value": 293.16}}


def box_matrix(n=10, dt=1.0):
    """The step matrix C/dt + K of the corrected operator on an n^3 Kuhn box, and the cell centroids."""
    mesh = SharedMesh.structured_box([[0, 0, 0], [0.01, 0.01, 0.01]], (n, n, n))
    comp = create_fvm({"initial_temperature": 323.16, "boundary": ENDS, "correction_limiter": "none"},
                      BuildContext(None, [SOLID]))
    store = FieldStore(mesh.entity_sizes())
    store.set_size("particle", 1)
    comp.initialize(mesh, store)
    scheme = comp._scheme
    return (sp.diags(scheme.capacity / dt) + scheme.k_mat).tocsr(), mesh.centroids, scheme.capacity


def test_nested_dissection_is_a_permutation_that_cuts_the_fill():
    a_mat, points, _ = box_matrix(10)  # 6,000 cells
    perm = nested_dissection(a_mat, points)
    assert np.array_equal(np.sort(perm), np.arange(a_mat.shape[0]))
    ordered = OrderedLU(a_mat, points)
    colamd = spla.splu(a_mat.tocsc())
    # George's nested dissection against COLAMD on a cube: measured 27.9 against 56.8 entries per matrix entry
    assert ordered.fill < 0.7 * (colamd.L.nnz + colamd.U.nnz)
    b = np.random.default_rng(1).random(a_mat.shape[0])
    x = ordered.solve(b)
    assert np.linalg.norm(a_mat @ x - b) <= 1e-13 * np.linalg.norm(b)  # a fresh LU: round-off (measured 3e-16)


def test_a_changed_matrix_reuses_the_lu_by_refinement_and_a_new_step_refactorises():
    a_mat, points, capacity = box_matrix(8)
    solver = ls.SparseSolver("direct")
    solver.set_points(points)
    b = capacity * 300.0
    solver.solve(a_mat, b, b * 0)
    assert solver.factorizations == 1
    changed = (a_mat + sp.diags(1e-3 * capacity)).tocsr()  # 1e-3 relative, as a new pore-water density
    x = solver.solve(changed, b, b / capacity)
    assert solver.factorizations == 1 and solver.reuses == 1
    # refined to REFINE_RTOL = 1e-13, the residual of a fresh LU
    assert np.linalg.norm(changed @ x - b) <= ls.REFINE_RTOL * np.linalg.norm(b)
    np.testing.assert_allclose(x, spla.spsolve(changed.tocsc(), b), rtol=1e-12, atol=0)
    doubled, _, _ = box_matrix(8, dt=2.0)
    solver.solve(doubled, b, b / capacity)  # dt doubled: C/dt halves, a change of ~50%: new factors
    assert solver.factorizations == 2


def test_a_changed_matrix_reuses_the_hierarchy():
    a_mat, _, capacity = box_matrix(8)
    solver = ls.SparseSolver("iterative")
    b = capacity * 300.0
    solver.solve(a_mat, b, b / capacity)
    changed = (a_mat + sp.diags(1e-3 * capacity)).tocsr()
    x = solver.solve(changed, b, b / capacity)
    assert solver.hierarchies == 1 and solver.reuses == 1
    assert np.linalg.norm(changed @ x - b) <= ls.ACCEPT_RTOL * np.linalg.norm(b)


def random_faces(rng, n_cells=400, n_faces=1500, n_boundary=60):
    a = rng.integers(0, n_cells, n_faces + n_boundary)
    b = np.concatenate([rng.integers(0, n_cells, n_faces), np.full(n_boundary, -1)])
    flux = rng.normal(size=len(a))
    factor = rng.uniform(0.5, 2.0, n_cells)
    d_a = factor[a] * flux
    d_b = np.where(b >= 0, factor[np.maximum(b, 0)] * flux, 0.0)
    x = rng.uniform(290, 330, n_cells)
    return a, b, d_a, d_b, x, x - rng.uniform(0, 0.5, n_cells), x + rng.uniform(0, 0.5, n_cells)


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_the_compiled_limiter_passes_equal_the_array_formulas_bit_for_bit(seed):
    args = random_faces(np.random.default_rng(seed))
    x_arrays, taken_arrays, run_arrays = iterative_zalesak_arrays(*args, 20)
    x_kernel, taken_kernel, run_kernel = iterative_zalesak(*args, 20)
    assert np.array_equal(x_kernel, x_arrays) and np.array_equal(taken_kernel, taken_arrays)
    assert run_kernel == run_arrays > 1  # the same stop; and passes after the first (over the unfinished faces)
    assert 0 < taken_kernel.min() < 1  # the case limits (not a trivial all-accepted one)


@pytest.mark.parametrize("limiter", ["kernel", "arrays"])
def test_the_limiter_stops_only_when_no_face_of_a_pass_was_limited(limiter):
    # cell 0 (bounds +-0.5 about 0) gains 1 by face 0 and loses 1 by face 1: Zalesak's pass bounds the gains
    # and the losses apart (r+ = r- = 0.5), so both take half and x_0 stays 0; the second pass takes the rest
    # (its gains and losses 0.5 each: r = 1). Face 2, the last, gains cell 1 0.1 and is never limited: a stop
    # test on the last face's weight alone would end after the first pass with faces 0 and 1 at 0.5.
    cells_a, cells_b = np.array([0, 0, 1]), np.array([-1, -1, -1])
    d_a, d_b = np.array([-1.0, 1.0, -0.1]), np.zeros(3)
    x, lower, upper = np.zeros(2), np.array([-0.5, -10.0]), np.array([0.5, 10.0])
    run = iterative_zalesak if limiter == "kernel" else iterative_zalesak_arrays
    x_new, taken, passes = run(cells_a, cells_b, d_a, d_b, x, lower, upper, 20)
    assert passes == 2  # the hand count above
    assert np.array_equal(taken, np.ones(3))  # every face taken in full: x^H, within its bounds
    assert np.array_equal(x_new, [0.0, 0.1])  # x_0 = 0 - 1 + 1 (exact), x_1 = 0 + 0.1


def test_the_limiter_passes_over_unfinished_faces_equal_passes_over_all_faces():
    # the reference: the kernel as it was (every pass over every face), written out here
    def all_faces(cells_a, cells_b, d_a, d_b, x, lower, upper, passes):
        x, taken, n = x.copy(), np.zeros(len(d_a)), len(x)
        for run in range(1, passes + 1):
            p_plus, p_minus = np.zeros(n), np.zeros(n)
            p_plus_b, p_minus_b = np.zeros(n), np.zeros(n)
            for f in range(len(d_a)):
                inc = -((1.0 - taken[f]) * d_a[f])
                p_plus[cells_a[f]] += max(inc, 0.0)
                p_minus[cells_a[f]] += min(inc, 0.0)
                if cells_b[f] >= 0:
                    inc_b = (1.0 - taken[f]) * d_b[f]
                    p_plus_b[cells_b[f]] += max(inc_b, 0.0)
                    p_minus_b[cells_b[f]] += min(inc_b, 0.0)
            pp, pm = p_plus + p_plus_b, p_minus + p_minus_b
            r_plus = [min(1.0, max(upper[i] - x[i], 0.0) / pp[i]) if pp[i] > 0 else 1.0 for i in range(n)]
            r_minus = [min(1.0, min(lower[i] - x[i], 0.0) / pm[i]) if pm[i] < 0 else 1.0 for i in range(n)]
            step = np.zeros(len(d_a))
            full = True
            for f in range(len(d_a)):
                remaining = 1.0 - taken[f]
                a, b = cells_a[f], cells_b[f]
                side_a = r_plus[a] if -(remaining * d_a[f]) > 0 else r_minus[a]
                side_b = (r_plus[b] if remaining * d_b[f] > 0 else r_minus[b]) if b >= 0 else 1.0
                full = full and min(side_a, side_b) >= 1.0
                step[f] = min(side_a, side_b) * remaining
            out_a, in_b = np.zeros(n), np.zeros(n)
            for f in range(len(d_a)):
                out_a[cells_a[f]] += step[f] * d_a[f]
                if cells_b[f] >= 0:
                    in_b[cells_b[f]] += step[f] * d_b[f]
            x = x - out_a + in_b
            taken = taken + step
            if full or step.max(initial=0.0) < 1e-3:
                break
        return x, taken, run

    for seed, zeros in ((5, 0.0), (6, 0.0), (7, 0.5), (8, 0.5)):
        rng = np.random.default_rng(seed)
        cells_a, cells_b, d_a, d_b, x0, lower, upper = random_faces(rng, n_cells=60, n_faces=200, n_boundary=10)
        zero = rng.random(len(d_a)) < zeros  # faces with zero increments (the advection's stored zeros), +-0
        d_a[zero], d_b[zero] = np.where(rng.random(zero.sum()) < 0.5, 0.0, -0.0), 0.0
        args = (cells_a, cells_b, d_a, d_b, x0, lower, upper)
        x_ref, taken_ref, run_ref = all_faces(*args, 20)
        x, taken, run = iterative_zalesak(*args, 20)
        assert np.array_equal(x, x_ref) and np.array_equal(taken, taken_ref) and run == run_ref  # bit for bit
        assert np.count_nonzero(taken == 1.0) > 0 and run > 1  # finished faces skipped in later passes
        if zeros:  # zero faces limited (their cells' r_minus < 1): they count in the limited faces
            assert np.count_nonzero(taken[zero] < 1.0) > 0


def test_vertex_bounds_are_the_range_over_the_cells_sharing_a_node():
    rng = np.random.default_rng(4)
    cells = rng.integers(0, 50, (200, 4))
    x = rng.normal(size=200)
    lower, upper = vertex_bounds(cells, x, 50)
    for i in range(20):  # the definition, cell by cell
        shares = np.array([np.intersect1d(cells[i], cells[j]).size > 0 for j in range(200)])
        assert lower[i] == x[shares].min() and upper[i] == x[shares].max()


def test_the_conduction_operator_is_kept_while_only_the_heat_capacity_changes():
    box = SharedMesh.structured_box([[0, 0, 0], [0.004, 0.004, 0.008]], (3, 3, 6))
    kind, particle = box.cell_kind.copy(), box.cell_particle.copy()
    pore = np.random.default_rng(3).random(box.n_cells) < 0.3
    kind[pore], particle[pore] = FLUID, -1
    mesh = SharedMesh(box.nodes, box.cells, kind, particle, box.box)
    options = {"initial_temperature": 323.16, "boundary": ENDS, "fluid_from_hydraulics": True}
    comp = create_fvm(options, BuildContext(None, [SOLID]))
    store = FieldStore(mesh.entity_sizes())
    store.set_size("particle", 1)
    for name, value in (("vp.liquid_fraction", 1.0), ("vp.liquid_density", 998.0), ("vp.gas_density", 1.2)):
        store[name] = np.full(mesh.n_vp, value)
    comp.initialize(mesh, store)
    comp.step(1.0)
    parts = comp._conduction_cache[3][0]
    store["vp.liquid_density"] = np.full(mesh.n_vp, 990.0)  # the heat capacity changes, not the conductivity
    comp.receive(store)
    comp.step(1.0)
    assert comp._conduction_cache[3][0] is parts
    store["vp.liquid_fraction"] = np.full(mesh.n_vp, 0.5)  # gas in the pores: the conductivity changes
    comp.receive(store)
    comp.step(1.0)
    assert comp._conduction_cache[3][0] is not parts
