"""A solve of strongly diagonal sparse systems without a factorisation of the whole matrix: Jacobi
on the rows whose diagonal dominates, an exact block solve on the others.

An implicit heat step at a DEM time step, :math:`(C/\\Delta t + K)\\,x = b`, is diagonal to the
cell's Fourier number :math:`K_{ii}\\Delta t / C_i` in each row: ~5e-6 in most cells of a packing mesh
at 1e-7 s, up to ~0.8 in its slivers. Jacobi alone would converge at the slivers' rate; taking those
rows S as one block solved exactly (their LU: a few hundred rows, ~6,300 of 66,526 on the coupled benchmark's
9,915-sphere mesh) and the rest J by Jacobi, each iteration shrinks the error by the J rows' bound. Used by
:class:`~solvers.thermal.linear_solvers.SparseSolver` (``jacobi_below``) before its LU or AMG path.
"""

from __future__ import annotations

import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as spla
from numba import njit

from solvers.thermal.kept_pattern import as_csr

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


@njit(cache=True, error_model="numpy")
def _diagonal_and_contraction_kernel(indptr, indices, data):
    """``(diagonal, row_contraction)`` (N,) of a CSR matrix: the diagonal and the row sums of |A| each
    summed in the order of the entries from 0 (the arithmetic of scipy's ``diagonal()`` and of
    ``|A| @ ones``), the contraction :math:`(\\sum_j |A_{ij}| - |A_{ii}|) / |A_{ii}|` (inf with a zero diagonal)."""
    n = indptr.shape[0] - 1
    diag = np.zeros(n)
    contraction = np.empty(n)
    for i in range(n):
        d = 0.0
        r = 0.0
        for k in range(indptr[i], indptr[i + 1]):
            if indices[k] == i:
                d += data[k]
            r += abs(data[k])
        diag[i] = d
        a = abs(d)
        contraction[i] = (r - a) / a if a > 0 else np.inf
    return diag, contraction


def _diagonal_and_contraction(a):
    """``(diagonal, row_contraction)`` of the CSR matrix ``a`` in one pass over its entries."""
    return _diagonal_and_contraction_kernel(a.indptr, a.indices, np.asarray(a.data, dtype=np.float64))


@njit(cache=True, error_model="numpy")
def _jacobi_split(diagonal, contraction, jacobi_below):
    """``(stiff rows, inverse diagonal)``: the rows whose contraction exceeds ``jacobi_below`` (ascending),
    and 1 / A_ii on the others, 0 on them."""
    n = diagonal.shape[0]
    inv_diag = np.empty(n)
    count = 0
    for i in range(n):
        if contraction[i] > jacobi_below:
            count += 1
    rows = np.empty(count, dtype=np.int64)
    m = 0
    for i in range(n):
        if contraction[i] > jacobi_below:
            rows[m] = i
            m += 1
            inv_diag[i] = 0.0
        else:
            inv_diag[i] = 1.0 / diagonal[i]
    return rows, inv_diag


@njit(cache=True)
def _rows_product(indptr, indices, data, rows, z):
    """``(A z)[rows]`` of a CSR matrix, each row summed in the order of its entries from 0 (the
    arithmetic of scipy's product of the row slice ``A[rows] @ z``, without forming the slice)."""
    out = np.zeros(rows.shape[0])
    for m in range(rows.shape[0]):
        i = rows[m]
        acc = 0.0
        for k in range(indptr[i], indptr[i + 1]):
            acc += data[k] * z[indices[k]]
        out[m] = acc
    return out


#: the iteration with a kept block LU stops after this many iterations, and the solve is repeated with the
#: block's own LU (one ``splu`` of the block costs about as much as ten products with the whole matrix)
KEPT_BLOCK_MAX_ITERATIONS = 6


class StiffBlock:
    """The exactly solved rows S of a split solve and the LU of their block :math:`A_{SS}` (``matrix``, CSC),
    kept for the next systems of the same size while their stiff rows are among S: a later matrix's block,
    changed by a move or new capacities, is then solved by the block Gauss-Seidel iteration with the
    older LU (converging while the block changed little; the residual decides, as ever). A row of S that
    is no longer stiff is solved exactly too (it needs it no more, and costs nothing in accuracy); when
    new stiff rows appear, the block of the union is factorised, so that S grows and settles while the
    mesh moves (a few rows crossing :data:`jacobi_below` from step to step)."""

    def __init__(self, n: int, rows, matrix):
        self.n, self.rows, self.matrix = int(n), rows, matrix
        self.lu = spla.splu(matrix)  # RuntimeError when singular

    @classmethod
    def of(cls, a, rows):
        """The block of the CSR matrix ``a`` on ``rows``, or None when it is singular."""
        try:
            return cls(a.shape[0], rows, sp.csc_matrix(a[rows][:, rows]))
        except RuntimeError:  # a singular block: the caller's other path decides
            return None

    def fits(self, n: int, rows) -> bool:
        """Whether this block serves a matrix of size ``n`` with the stiff rows ``rows`` (ascending): its
        rows hold them all."""
        return self.n == n and _holds(self.rows, rows)


def _holds(rows, subset) -> bool:
    """Whether the ascending int array ``rows`` holds every element of the ascending ``subset``."""
    if len(subset) > len(rows):
        return False
    if len(subset) == 0:
        return True
    at = np.searchsorted(rows, subset)
    return bool(at[-1] < len(rows) and np.array_equal(rows[at], subset))


def _block_rows(kept: StiffBlock | None, n: int, stiff):
    """The rows to factorise for the stiff rows ``stiff`` of a matrix of size ``n``: with those of ``kept``
    (the same size) too while the union holds at most :data:`SPLIT_MAX_SHARE` of the rows."""
    if kept is None or kept.n != n:
        return stiff
    union = np.union1d(kept.rows, stiff)
    return union if len(union) <= SPLIT_MAX_SHARE * n else stiff


def split_solve(a_mat, b, x0, jacobi_below: float, rtol: float, kept: StiffBlock | None = None):
    """``(x, iterations, block)``: x from ``x0`` with :math:`|b - A x| \\le` ``rtol`` :math:`|b|`, or None;
    ``block`` the :class:`StiffBlock` to keep for the next solve (``kept``: the last one, used when its
    rows hold this matrix's stiff rows, its LU of an older matrix's block; when they do not, the block of
    the union of its rows and the stiff ones is factorised).

    The rows J whose :func:`row_contraction` is at most ``jacobi_below`` are relaxed by Jacobi, the
    others S solved exactly with the LU of their block (block Gauss-Seidel, J first):
    :math:`z_J = r_J / A_{ii}`, :math:`z_S = A_{SS}^{-1}(r_S - A_{SJ} z_J)`, :math:`x \\leftarrow x + z`,
    :math:`r = b - A x`. The error of the J rows shrinks by their bound (<= ``jacobi_below``) per
    iteration and that of S follows them (:math:`e_S = -A_{SS}^{-1} A_{SJ} e_J`, a weighted mean of
    neighbours' errors for a diagonally dominant A), so two to four iterations reach 1e-13. With a
    kept LU of an older block :math:`\\tilde A_{SS}` the S rows' error also shrinks by
    :math:`\\|I - \\tilde A_{SS}^{-1} A_{SS}\\|` (the block's relative change, ~1e-5 over a DEM step);
    when that iteration fails or takes more than :data:`KEPT_BLOCK_MAX_ITERATIONS`, the solve is
    repeated with the block's own LU. x is None when S holds
    more than :data:`SPLIT_MAX_SHARE` of the rows or its block is singular, after
    :data:`JACOBI_MAX_ITERATIONS`, or when an iteration does not halve the residual.
    """
    a = as_csr(a_mat)
    n = a.shape[0]
    diagonal, contraction = _diagonal_and_contraction(a)
    s_idx, inv_diag = _jacobi_split(diagonal, contraction, float(jacobi_below))  # Jacobi on J, none on S
    n_s = len(s_idx)
    if n_s > SPLIT_MAX_SHARE * n:
        return None, 0, kept
    if n_s == 0:  # Jacobi alone (the kept block stays for the next matrices)
        x, count = _iterate(a, b, x0, inv_diag, None, rtol, JACOBI_MAX_ITERATIONS)
        return x, count, kept
    block = kept if kept is not None and kept.fits(n, s_idx) else None
    total = 0
    for fresh in ((False, True) if block is not None else (True,)):
        if fresh:
            block = StiffBlock.of(a, _block_rows(kept, n, s_idx))
            if block is None:
                return None, total, None
        if len(block.rows) > n_s:  # the rows of the block that are Jacobi rows now: solved exactly too
            inv_diag[block.rows] = 0.0
        x, count = _iterate(a, b, x0, inv_diag, block, rtol,
                            JACOBI_MAX_ITERATIONS if fresh else KEPT_BLOCK_MAX_ITERATIONS)
        total += count
        if x is not None:
            return x, total, block
    return None, total, block


def _iterate(a, b, x0, inv_diag, block, rtol, max_iterations):
    """``(x, iterations)`` of :func:`split_solve`'s iteration (``block``: the stiff rows and an LU of
    their block, None: no stiff rows), x None when it does not converge in ``max_iterations``."""
    x = np.array(x0, dtype=np.float64)
    norm_b = float(np.linalg.norm(b)) or 1.0
    r = b - a @ x
    norm_r, last = float(np.linalg.norm(r)), np.inf
    data = np.asarray(a.data, dtype=np.float64)
    for count in range(max_iterations + 1):
        if norm_r <= rtol * norm_b:
            return x, count
        if not np.isfinite(norm_r) or norm_r > 0.5 * last or count == max_iterations:  # stagnating or diverging
            break
        last = norm_r
        z = inv_diag * r  # the J rows' Jacobi update, zero on S
        if block is not None:  # A_SJ z_J is (A z)_S, z zero on S
            rows = block.rows
            z[rows] = block.lu.solve(r[rows] - _rows_product(a.indptr, a.indices, data, rows, z))
        x += z
        r = b - a @ x
        norm_r = float(np.linalg.norm(r))
    return None, count
