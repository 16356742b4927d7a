r"""The triangular solves of a symmetric matrix's SuperLU factors as :math:`L D L^T`: one factor read twice.

SuperLU factorises :math:`P_r A P_c = L U`. For a symmetric matrix permuted symmetrically
(:math:`P_c = P_r^T`: SuperLU's symmetric mode with diagonal pivots, as the network's Newton matrix in
:mod:`.newton_lu`, whether in its nested-dissection order or SuperLU's minimum degree), the permuted
matrix is symmetric and :math:`U = D L^T` with :math:`D = \mathrm{diag}(U)` (the same elimination
seen by rows and by columns), so :math:`A^{-1} b = L^{-T} D^{-1} L^{-1} b` needs only the strictly
lower part of L: forward by its columns (each one's entries scattered into the solution), backward
by the same columns read as the rows of :math:`L^T` (each one's entries gathered). The solve then
streams one factor's entries twice instead of L's and U's once each, half the memory the factors
take in cache. In floating point SuperLU's U equals :math:`D L^T` up to round-off only, so the two
solves agree to round-off (the refinement of :mod:`.newton_lu` corrects both to its tolerance alike).

Measured on the coupled benchmark's networks (``benchmarks/bench_coupled.py``; best of 21, wall, one
process alternating): 0.44-0.47 against SuperLU's 0.66-0.70 ms per pair at 6,450 pores (factors 8.2e5
entries, in cache), 8.5-8.9 against 9.0-9.7 ms at 30,778 pores (7.5e6 entries, streamed from memory);
BENCHMARKS.md, "The YADE-like step's floor, kernel by kernel". A refinement step of :mod:`.newton_lu` (the
solve, the update and the residual) is one compiled pass here too, :func:`_ldlt_refine_step`.
"""

from __future__ import annotations

import numpy as np
from numba import njit
from scipy import sparse


class LDLTSolve:
    """:math:`x = A^{-1} b` from the SuperLU factors of a symmetric matrix A permuted symmetrically
    (:func:`from_superlu`)."""

    def __init__(self, lower, diagonal, perm):
        self._perm = np.ascontiguousarray(perm, dtype=np.int64)  # SuperLU's perm_r = perm_c
        self._indptr = lower.indptr.astype(np.uint64)  # unsigned: no negative-index wrap in the kernel
        # (32-bit row indices: a quarter less of the factor to stream per pass, 0.67-0.69 against 0.77 ms
        # per pair at 6,450 pores with the factors evicted from the caches, as between coupled steps)
        self._indices = lower.indices.astype(np.uint32 if len(diagonal) < 2**32 else np.uint64)
        self._data = np.ascontiguousarray(lower.data, dtype=np.float64)
        self._diagonal = np.ascontiguousarray(diagonal, dtype=np.float64)

    def solve(self, b):
        w = np.empty(len(b))
        w[self._perm] = b  # P_r b
        _ldlt_solve(self._indptr, self._indices, self._data, self._diagonal, w)
        return w[self._perm]  # P_c z, P_c = P_r^T


def from_superlu(lu):
    """An :class:`LDLTSolve` of SuperLU's factors ``lu`` of a symmetric matrix when it permuted it
    symmetrically (``perm_r == perm_c``: no row exchange off the diagonal) and U's diagonal is finite and
    nonzero; otherwise None (the caller keeps SuperLU's own solve)."""
    if not np.array_equal(lu.perm_r, lu.perm_c):
        return None
    diagonal = lu.U.diagonal()
    if not np.all(np.isfinite(diagonal) & (diagonal != 0.0)):
        return None
    lower = sparse.tril(lu.L, k=-1, format="csc")
    lower.sort_indices()
    return LDLTSolve(lower, diagonal, lu.perm_r)


@njit(cache=True)
def _ldlt_solve(indptr, indices, data, diagonal, x):
    """``x <- L^{-T} D^{-1} L^{-1} x`` in place, L unit lower triangular given by its strictly lower part (CSC)."""
    n = x.shape[0]
    for j in range(n):  # L y = x, by columns
        xj = x[j]
        if xj != 0.0:
            for k in range(indptr[j], indptr[j + 1]):
                x[indices[k]] -= data[k] * xj
    for j in range(n):
        x[j] /= diagonal[j]
    for j in range(n - 1, -1, -1):  # L^T z = y, the columns of L as the rows of L^T
        s = x[j]
        for k in range(indptr[j], indptr[j + 1]):
            s -= data[k] * x[indices[k]]
        x[j] = s


@njit(cache=True)
def _csr_residual(indptr, indices, data, c, y, out):
    """``out = c - A y`` for the CSR matrix ``(data, indices, indptr)``: each row's products summed from
    0 in the order of its entries, as scipy's ``csr_matvec`` sums them (bit-identical to ``c - A @ y``)."""
    for i in range(c.shape[0]):
        s = 0.0
        for k in range(indptr[i], indptr[i + 1]):
            s += data[k] * y[indices[k]]
        out[i] = c[i] - s


@njit(cache=True)
def _ldlt_refine_step(l_indptr, l_indices, l_data, l_diagonal, perm, order, indptr, indices, data, c, y, r,
                      correction, y_new, r_new):
    """One refinement step with L D L^T factors in one pass: ``correction = B^{-1} r`` (the factors of the
    matrix permuted by ``order`` then by SuperLU's ``perm``, as :meth:`.newton_lu._Factors.solve` moves the entries),
    ``y_new = y + correction``, ``r_new = c - B y_new`` (B the CSR ``(data, indices, indptr)``): the same
    operations in the same order as those calls (bit-identical), without their temporaries."""
    n = r.shape[0]
    w = np.empty(n)
    for k in range(n):
        w[perm[k]] = r[order[k]]
    _ldlt_solve(l_indptr, l_indices, l_data, l_diagonal, w)
    for k in range(n):
        correction[order[k]] = w[perm[k]]
    for k in range(n):
        y_new[k] = y[k] + correction[k]
    _csr_residual(indptr, indices, data, c, y_new, r_new)
