"""Mixed-precision refinement of the thermal LU (solvers.thermal.linear_solvers.SingleLU): float32
factors, float64 residuals; the solutions are those of float64 factors to the refinement tolerance."""

import numpy as np
import scipy.sparse as sp

from solvers.thermal.linear_solvers import REFINE_RTOL, SingleLU, SparseSolver


def grid_step_matrix(n=14, fourier=10.0):
    """An implicit heat step on an n^3 grid, C/dt + K (K the 7-point Laplacian times ``fourier``), and
    the grid points [m]: the kind of diagonally dominant M-matrix the thermal steps solve."""
    one = sp.diags([-np.ones(n - 1), 2 * np.ones(n), -np.ones(n - 1)], [-1, 0, 1])
    eye = sp.eye(n)
    lap = sp.kron(sp.kron(one, eye), eye) + sp.kron(sp.kron(eye, one), eye) + sp.kron(sp.kron(eye, eye), one)
    g = np.arange(n) * 1e-3
    points = np.stack(np.meshgrid(g, g, g, indexing="ij"), axis=-1).reshape(-1, 3)
    return (sp.eye(n**3) + fourier * lap).tocsr(), points


def solver(single: bool):
    s = SparseSolver("direct")
    s.single_precision = single
    return s


def test_single_factors_refine_to_the_double_solution():
    a, points = grid_step_matrix()
    b = np.random.default_rng(0).random(a.shape[0]) * 300.0
    results = {}
    for single in (True, False):
        s = solver(single)
        s.set_points(points)
        x = s.solve(a, b, np.zeros_like(b))
        assert isinstance(s._lu, SingleLU) == single
        results[single] = x
        # REFINE_RTOL for the refined solve; float64 factors' direct solve is at round-off (1e-15 here)
        assert np.linalg.norm(b - a @ x) <= REFINE_RTOL * np.linalg.norm(b)
    # both at a relative residual <= 1e-13 of a matrix of condition ~1e2: the same x to ~1e-11
    assert np.max(np.abs(results[True] - results[False])) <= 1e-11 * np.max(np.abs(results[False]))


def test_a_changed_matrix_refines_with_the_kept_single_factors():
    a, points = grid_step_matrix()
    s = solver(True)
    s.set_points(points)
    b = np.full(a.shape[0], 300.0)
    x = s.solve(a, b, np.zeros_like(b))
    a2 = (a + sp.diags(1e-3 * np.ones(a.shape[0]))).tocsr()  # a relative change of ~1e-4 (a later step)
    x2 = s.solve(a2, b, x)
    assert s.factorizations == 1 and s.reuses == 1
    assert np.linalg.norm(b - a2 @ x2) <= REFINE_RTOL * np.linalg.norm(b)


def test_a_matrix_singular_in_float32_is_factorised_in_float64():
    # rows 2k, 2k+1 of [[1, 1], [1, 1 + 1e-9]]: 1 + 1e-9 rounds to 1 in float32 (a singular factor)
    n = 50
    block = np.array([[1.0, 1.0], [1.0, 1.0 + 1e-9]])
    a = sp.block_diag([block] * n).tocsr()
    points = np.repeat(np.arange(n, dtype=float)[:, None] * 1e-3, 2, axis=0) * np.ones((1, 3))
    points[1::2, 0] += 1e-4
    s = solver(True)
    s.set_points(points)
    x_true = np.random.default_rng(1).random(2 * n)
    b = a @ x_true
    x = s.solve(a, b, np.zeros(2 * n))
    assert s.single_failures == 1 and not s.single_precision
    assert np.linalg.norm(b - a @ x) <= 1e-9 * np.linalg.norm(b)  # ACCEPT_RTOL of a fresh float64 LU
