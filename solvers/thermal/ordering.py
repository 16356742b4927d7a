"""Fill-reducing ordering of the thermal step matrices for sparse LU: geometric nested dissection.

A sparse LU of a 3D mesh operator fills in along the separators of its elimination order. Nested
dissection (George 1973) orders each part as [left half, right half, separator], recursively: the
left and right halves do not couple, so their factors fill in only within themselves, and the fill
is that of the separators (:math:`O(N^{4/3})` entries in 3D, against :math:`O(N^{5/3})` for a
banded order). The halves come from the unknowns' coordinates (cell centroids or nodes): each part is
cut at the median of its longest extent, and the separator is the set of left unknowns coupled to a
right one in the matrix graph. Measured with SuperLU (no column reordering, diagonal pivots) on the
§3 bar's corrected step matrix (28,484 cells): fill 34.6 and 1.2 s to factorise, against 44.0 and
1.9 s with SuperLU's COLAMD; on a 29,478-cell cube 50.9 and 2.5 s against 101 and 12.8 s.
"""

from __future__ import annotations

import numpy as np
import scipy.sparse as sp

#: parts of at most this many unknowns are not cut further
LEAF_SIZE = 64


def nested_dissection(a_mat, points, leaf: int = LEAF_SIZE) -> np.ndarray:
    """Permutation ``p`` (N,) (a new-to-old index map: ``A[p][:, p]`` is the reordered matrix) of the
    unknowns of the square sparse ``a_mat`` at ``points`` (N, 3) [m]; see the module docstring."""
    graph = sp.csr_matrix(abs(a_mat) + abs(a_mat.T))
    points = np.asarray(points, dtype=np.float64)
    n = graph.shape[0]
    if points.shape[0] != n:
        raise ValueError(f"nested_dissection: {points.shape[0]} points for a matrix of {n} unknowns")
    side = np.zeros(n, dtype=np.int8)

    def order(idx):
        if len(idx) <= leaf:
            return [idx]
        pts = points[idx]
        axis = int(np.argmax(np.ptp(pts, axis=0)))
        left = pts[:, axis] <= np.median(pts[:, axis])
        if left.all() or not left.any():  # coincident coordinates: no cut possible
            return [idx]
        side[idx[~left]] = 1
        rows = graph[idx[left]]
        coupled = np.zeros(rows.shape[0], dtype=bool)
        row_of = np.repeat(np.arange(rows.shape[0]), np.diff(rows.indptr))
        coupled[row_of[side[rows.indices] == 1]] = True
        side[idx[~left]] = 0
        return order(idx[left][~coupled]) + order(idx[~left]) + [idx[left][coupled]]

    return np.concatenate(order(np.arange(n)))


class OrderedLU:
    """Sparse LU (scipy SuperLU) of ``a_mat`` in a nested-dissection order, ``solve(b) -> x``.

    SuperLU keeps the given column order (``NATURAL``) and pivots on the diagonal unless it is below
    :data:`PIVOT_THRESHOLD` of its column's largest entry (the step matrices are diagonally dominant
    M-matrices or close to them, so it rarely does; the solves are residual-checked by the caller)."""

    PIVOT_THRESHOLD = 0.01

    def __init__(self, a_mat, points):
        import scipy.sparse.linalg as spla

        self.perm = nested_dissection(a_mat, points)
        a_csr = sp.csr_matrix(a_mat)
        self.lu = spla.splu(sp.csc_matrix(a_csr[self.perm][:, self.perm]), permc_spec="NATURAL",
                            options={"DiagPivotThresh": self.PIVOT_THRESHOLD})
        self.shape = a_csr.shape

    @property
    def fill(self) -> int:
        """Entries of the factors L + U."""
        return int(self.lu.L.nnz + self.lu.U.nnz)

    def solve(self, b):
        x = np.empty_like(np.asarray(b, dtype=np.float64))
        x[self.perm] = self.lu.solve(np.asarray(b, dtype=np.float64)[self.perm])
        return x
