"""A solve of strongly diagonal sparse systems without a factorisation of the whole matrix: Jacobi
on the rows whose diagonal dominates, an exact block solve on the others.

An implicit heat step at a DEM time step, :math:`(C/\\Delta t + K)\\,x = b`, is diagonal to the
cell's Fourier number :math:`K_{ii}\\Delta t / C_i` in each row: ~5e-6 in most cells of a packing mesh
at 1e-7 s, up to ~0.8 in its slivers. Jacobi alone would converge at the slivers' rate; taking those
rows S as one block solved exactly (their LU, a few hundred rows) and the rest J by Jacobi, each
iteration shrinks the error by the J rows' bound. Used by
:class:`~solvers.thermal.linear_solvers.SparseSolver` (``jacobi_below``) before its LU or AMG path.
"""

from __future__ import annotations

import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as spla
from numba import njit

#: the split iteration is tried while the exactly solved block holds at most this share of the rows (a
#: larger one is a large step: the kept LU serves it)
SPLIT_MAX_SHARE = 0.25
#: split iterations at most (each one product with A and a solve with the block's LU)
JACOBI_MAX_ITERATIONS = 20


def row_contraction(a_mat) -> np.ndarray:
    """:math:`\\rho_i = \\sum_{j \\ne i} |A_{ij}| / |A_{ii}|` (N,) [-] (inf with a zero diagonal): row i's
    Gershgorin bound on the factor by which a Jacobi iteration :math:`x \\leftarrow x + D^{-1}(b - A x)`
    shrinks the error (in the max norm, over the rows). An implicit heat step :math:`C/\\Delta t + K` has
    :math:`\\rho_i \\approx 2 K_{ii} \\Delta t / C_i`: at a DEM step (1e-7 s) ~5e-6 in most cells of a packing
    mesh, up to 0.76 in its slivers."""
    return _diagonal_and_contraction(sp.csr_matrix(a_mat))[1]


@njit(cache=True)
def _diagonal_and_abs_row_sums(indptr, indices, data):
    """``(diagonal, row sums of |A|)`` (N,) of a CSR matrix, each summed in the order of the entries
    from 0 (the arithmetic of scipy's ``diagonal()`` and of ``|A| @ ones``)."""
    n = indptr.shape[0] - 1
    diag = np.zeros(n)
    row = np.zeros(n)
    for i in range(n):
        d = 0.0
        r = 0.0
        for k in range(indptr[i], indptr[i + 1]):
            if indices[k] == i:
                d += data[k]
            r += abs(data[k])
        diag[i] = d
        row[i] = r
    return diag, row


def _diagonal_and_contraction(a):
    """``(diagonal, row_contraction)`` of the CSR matrix ``a`` in one pass over its entries."""
    diagonal, row = _diagonal_and_abs_row_sums(a.indptr, a.indices, np.asarray(a.data, dtype=np.float64))
    diag = np.abs(diagonal)
    off = row - diag
    with np.errstate(divide="ignore", invalid="ignore"):
        return diagonal, np.where(diag > 0, off / np.where(diag > 0, diag, 1.0), np.inf)


def split_solve(a_mat, b, x0, jacobi_below: float, rtol: float):
    """``(x, iterations)``: x from ``x0`` with :math:`|b - A x| \\le` ``rtol`` :math:`|b|`, or None.

    The rows J whose :func:`row_contraction` is at most ``jacobi_below`` are relaxed by Jacobi, the
    others S solved exactly with the LU of their block (block Gauss-Seidel, J first):
    :math:`z_J = r_J / A_{ii}`, :math:`z_S = A_{SS}^{-1}(r_S - A_{SJ} z_J)`, :math:`x \\leftarrow x + z`,
    :math:`r = b - A x`. The error of the J rows shrinks by their bound (<= ``jacobi_below``) per
    iteration and that of S follows them (:math:`e_S = -A_{SS}^{-1} A_{SJ} e_J`, a weighted mean of
    neighbours' errors for a diagonally dominant A), so two to four iterations reach 1e-13. x is None
    when S holds more than :data:`SPLIT_MAX_SHARE` of the rows or its block is singular, after
    :data:`JACOBI_MAX_ITERATIONS`, or when an iteration does not halve the residual.
    """
    a = sp.csr_matrix(a_mat)
    n = a.shape[0]
    diagonal, contraction = _diagonal_and_contraction(a)
    stiff = contraction > jacobi_below
    n_s = int(np.count_nonzero(stiff))
    if n_s > SPLIT_MAX_SHARE * n:
        return None, 0
    s_idx = np.flatnonzero(stiff)
    inv_diag = np.where(stiff, 0.0, 1.0 / np.where(stiff, 1.0, diagonal))  # Jacobi on J, none on S
    block_lu = a_s = None
    if n_s:
        a_s = a[s_idx]  # the S rows (a row slice); A_SJ z_J is a_s @ z, z zero on S
        try:
            block_lu = spla.splu(sp.csc_matrix(a_s[:, s_idx]))
        except RuntimeError:  # a singular block: the caller's other path decides
            return None, 0
    x = np.array(x0, dtype=np.float64)
    norm_b = float(np.linalg.norm(b)) or 1.0
    r = b - a @ x
    norm_r, last = float(np.linalg.norm(r)), np.inf
    for count in range(JACOBI_MAX_ITERATIONS + 1):
        if norm_r <= rtol * norm_b:
            return x, count
        if not np.isfinite(norm_r) or norm_r > 0.5 * last:  # stagnating at round-off or diverging
            break
        last = norm_r
        z = inv_diag * r  # the J rows' Jacobi update, zero on S
        if n_s:
            z[s_idx] = block_lu.solve(r[s_idx] - a_s @ z)
        x += z
        r = b - a @ x
        norm_r = float(np.linalg.norm(r))
    return None, count
