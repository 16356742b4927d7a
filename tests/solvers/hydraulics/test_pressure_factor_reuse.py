"""The two-phase network's pressure solve with a reused factorisation
(solvers/hydraulics/vpn/implicit_two_phase_algebra.py: solve_pressure_system): GMRES on the
current matrix, preconditioned by the LU of an earlier one, must give the direct solve's answer, and
must fall back to a fresh factorisation when the earlier matrix is too different."""

import numpy as np
from scipy import sparse

from solvers.hydraulics.vpn.implicit_two_phase_algebra import (PressureFactor, PressurePattern, pressure_matrix,
                                                               solve_pressure_system)


def _matrix(rng, n=400, scale=1.0):
    """A pressure matrix of a random network: capacitances plus weighted Laplacians of 2 phases,
    conductances spread over 8 decades (contact channels beside face channels)."""
    i = rng.integers(0, n, 3 * n)
    j = (i + rng.integers(1, n, 3 * n)) % n
    g = scale * 10.0 ** rng.uniform(-8, 0, (2, 3 * n))
    w = np.stack([np.full(n, 1e-3), rng.uniform(0.5, 1.5, n)])
    dmass = np.zeros((2, 2, n))
    dmass[0, 0], dmass[1, 0] = 1e-6 * rng.uniform(1, 2, n), 1e-5 * rng.uniform(1, 2, n)
    return pressure_matrix(1.0, n, w, dmass, i, j, g, np.array([0]), np.ones((2, 1))), (n, i, j, w, dmass, g)


def test_the_pattern_assembles_the_coo_sum():
    rng = np.random.default_rng(1)
    A, (n, i, j, w, dmass, g) = _matrix(rng)
    # the same matrix assembled by scipy from triplets (duplicates summed)
    gk = [1.0 * g[k] for k in (0, 1)]
    rows = np.concatenate([i, j, i, j, np.arange(n)])
    cols = np.concatenate([j, i, j, i, np.arange(n)])
    diag = A.diagonal()
    vals = np.concatenate([-w[0][i] * gk[0], -w[0][j] * gk[0], -w[1][i] * gk[1], -w[1][j] * gk[1], diag])
    B = sparse.coo_matrix((vals, (rows, cols)), shape=(n, n)).tocsc()
    assert abs(A - B).max() <= 1e-15 * abs(B).max()  # summation order only
    assert PressurePattern(n, i, j).nnz == A.nnz


def test_reused_factorisation_gives_the_direct_solution():
    rng = np.random.default_rng(2)
    A, _ = _matrix(rng)
    # the next step's matrix: every entry changed by up to 1e-5 relative (a slowly varying state)
    A_next = A.copy()
    A_next.data = A.data * (1.0 + 1e-5 * rng.uniform(-1, 1, A.nnz))
    b = rng.standard_normal(A.shape[0])
    old = PressureFactor(A)
    x, used = solve_pressure_system(A_next, b, reuse=old)
    assert used is old  # no new factorisation
    direct = PressureFactor(A_next, exact=True).lu.solve(b)  # the double-precision LU's direct solve
    d = 1.0 / np.sqrt(A_next.diagonal())
    # the scaled residual the GMRES stops at (REUSE_RTOL 1e-12), against the direct solve's
    scaled = lambda v: np.linalg.norm(d * (b - A_next @ v)) / np.linalg.norm(d * b)  # noqa: E731
    assert scaled(x) <= 1e-12 and scaled(direct) <= 1e-12


def test_a_very_different_matrix_gets_a_fresh_factorisation():
    rng = np.random.default_rng(3)
    A, _ = _matrix(rng)
    B, _ = _matrix(np.random.default_rng(4))  # another network of the same size
    b = rng.standard_normal(A.shape[0])
    old = PressureFactor(A)
    x, used = solve_pressure_system(B, b, reuse=old)
    assert used is not old
    np.testing.assert_allclose(B @ x, b, rtol=0, atol=1e-9 * np.abs(b).max())  # a direct LU solve's residual
