"""The L D L^T solve of SuperLU's factors (solvers/hydraulics/vpn/ldlt_solve.py) against a second solver."""

import numpy as np
import pytest
from scipy import sparse
from scipy.sparse.linalg import spsolve, splu

from solvers.hydraulics.vpn.ldlt_solve import from_superlu
from solvers.hydraulics.vpn.newton_lu import PIVOT_THRESHOLD, _Factors


def network_matrix(n=400, seed=3):
    """A pore-network-like Newton matrix: diag(compliance) + a weighted graph Laplacian whose weights span
    12 decades (contact against face channels), symmetric positive definite."""
    rng = np.random.default_rng(seed)
    i = rng.integers(0, n, 4 * n)
    j = rng.integers(0, n, 4 * n)
    keep = i != j
    i, j = i[keep], j[keep]
    g = 10.0 ** rng.uniform(-12, 0, len(i))
    off = sparse.coo_matrix((-g, (i, j)), shape=(n, n))
    L = off + off.T
    L = L - sparse.diags(np.asarray(L.sum(axis=1)).ravel())
    return sparse.csr_matrix(L + sparse.diags(10.0 ** rng.uniform(-3, 0, n)))


@pytest.mark.parametrize("permc", ["NATURAL", "MMD_AT_PLUS_A"])
def test_against_scipy_spsolve(permc):
    # expected: scipy's spsolve (SuperLU, its own factorisation) on the same system
    A = network_matrix()
    b = np.random.default_rng(1).normal(size=A.shape[0])
    lu = splu(sparse.csc_matrix(A), permc_spec=permc, options={"SymmetricMode": True, "DiagPivotThresh": PIVOT_THRESHOLD})
    solver = from_superlu(lu)
    assert solver is not None  # symmetric mode with diagonal pivots: perm_r == perm_c
    x = solver.solve(b)
    ref = spsolve(sparse.csc_matrix(A), b)
    # round-off of two backward-stable solves of a matrix of condition ~1e12 (weights over 12 decades)
    assert np.max(np.abs(x - ref)) <= 1e-9 * np.max(np.abs(ref))
    # and the residual at the round-off of the factorisation itself (64 ulps of |A||x|, as newton_lu's floor)
    assert np.linalg.norm(A @ x - b) <= 64 * np.finfo(float).eps * (abs(A).sum(axis=0).max() * np.linalg.norm(x) + np.linalg.norm(b))


def test_row_exchanges_keep_superlu():
    # a matrix whose diagonal is tiny against its column: SuperLU exchanges rows, U is no longer D L^T
    A = sparse.csc_matrix(np.array([[1e-12, 1.0, 0.0], [1.0, 1.0, 1.0], [0.0, 1.0, 3.0]]))
    lu = splu(A, permc_spec="NATURAL", options={"DiagPivotThresh": 1.0})
    assert not np.array_equal(lu.perm_r, lu.perm_c)
    assert from_superlu(lu) is None


def test_newton_factors_use_it_and_agree():
    # the Newton LU's kept factors (nested-dissection order) solve with it; expected: their SuperLU solve
    A = network_matrix(600, seed=7)
    d = 1.0 / np.sqrt(A.diagonal())
    B = sparse.csr_matrix(sparse.diags(d) @ A @ sparse.diags(d))
    f = _Factors(B, d)
    assert f._ldlt is not None
    c = np.random.default_rng(2).normal(size=B.shape[0])
    ref = np.empty_like(c)
    if f.order is None:
        ref = f.lu.solve(c)
    else:
        ref[f.order] = f.lu.solve(np.ascontiguousarray(c[f.order]))
    # round-off: U = D L^T holds to round-off only (module docstring)
    assert np.max(np.abs(f.solve(c) - ref)) <= 1e-9 * np.max(np.abs(ref))


@pytest.mark.parametrize("superlu", [False, True])
def test_a_fused_refinement_step_is_the_separate_calls_bit_identically(superlu):
    # newton_lu's refinement step in one compiled pass (_Factors.refine_step): expected, the calls it replaces,
    # f.solve(r), y + correction and c - B' @ y_new with scipy's CSR product, to the last bit (same operations in
    # the same order); with SuperLU's own solve (no L D L^T) the same through the fallback
    A = network_matrix(600, seed=7)
    d = 1.0 / np.sqrt(A.diagonal())
    B = sparse.csr_matrix(sparse.diags(d) @ A @ sparse.diags(d))
    B.sort_indices()
    f = _Factors(B, d)
    if superlu:
        f._ldlt = None
    rng = np.random.default_rng(4)
    data = B.data * (1.0 + 1e-3 * rng.uniform(-1.0, 1.0, B.nnz))  # a later matrix of the same pattern
    data = 0.5 * (data + sparse.csr_matrix((data, B.indices, B.indptr)).T.tocsr().data)  # kept symmetric
    changed = sparse.csr_matrix((data, B.indices, B.indptr), shape=B.shape)
    c, y = rng.normal(size=B.shape[0]), rng.normal(size=B.shape[0])
    r = c - changed @ y
    correction, y_new, r_new = f.refine_step(data, c, y, r)
    expected = f.solve(r)
    np.testing.assert_array_equal(correction, expected)
    np.testing.assert_array_equal(y_new, y + expected)
    np.testing.assert_array_equal(r_new, c - changed @ (y + expected))


def test_the_compiled_residual_is_scipys_bit_identically():
    # ldlt_solve's _csr_residual against scipy's CSR product (expected: c - A @ y)
    from solvers.hydraulics.vpn.ldlt_solve import _csr_residual

    A = network_matrix(500, seed=9)
    rng = np.random.default_rng(5)
    c, y = rng.normal(size=500), rng.normal(size=500)
    out = np.empty(500)
    _csr_residual(A.indptr, A.indices, A.data, c, y, out)
    np.testing.assert_array_equal(out, c - A @ y)
