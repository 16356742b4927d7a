"""The Newton matrix's fixed pattern of the single-phase implicit VPN (:class:`NewtonPattern`): where each
channel's and pore's entry lands in the CSR data, and the compiled passes that assemble and scale matrices
on it without scipy's constructors (:mod:`.newton_lu` solves with them)."""

from __future__ import annotations

import copy

import numpy as np
from numba import njit
from scipy import sparse


def csr_with_data(template, data):
    """The CSR matrix of ``template``'s pattern with ``data`` (float64, of its length): a shallow copy of
    ``template`` with its data replaced (the indices and index pointers shared, as scipy's constructor shares
    them), 0.12 ms less per matrix in the step than the constructor and its format checks."""
    if data.shape != template.data.shape or data.dtype != np.float64:
        raise ValueError(f"with_data: float64 data of {len(template.data)} entries needed, got {data.dtype} "
                         f"{data.shape}")
    matrix = copy.copy(template)
    matrix.data = data
    return matrix


class NewtonPattern:
    """The CSR pattern (= CSC: symmetric) of the Newton matrix of pores ``n`` and channels ``i -> j``:
    where each entry of the assembly order (channel i->j, j->i, then the diagonal) lands in the data
    (parallel channels between two pores are summed), so a matrix is one ``bincount``, no sort."""

    def __init__(self, n, i, j):
        i, j = np.asarray(i, np.int64), np.asarray(j, np.int64)
        diag = np.arange(n, dtype=np.int64)
        rows, cols = np.concatenate([i, j, diag]), np.concatenate([j, i, diag])
        unique, self.position = np.unique(rows * n + cols, return_inverse=True)
        self.n, self.nnz = n, len(unique)
        self.rows = unique // n  #: the row of every stored entry
        self.indices = (unique % n).astype(np.int32)
        self.indptr = np.searchsorted(self.rows, np.arange(n + 1)).astype(np.int32)
        self.key = (n, i.tobytes(), j.tobytes())
        self._channels = (i, j)  #: the channel arrays given (int64: the same objects as the caller's if they were)

    def serves(self, n, i, j) -> bool:
        """Whether this is the pattern of pores ``n`` and channels ``i -> j``: at once for the channel arrays it
        was built from (the network replaces them, never changes them in place), else by their bytes."""
        if self._channels[0] is i and self._channels[1] is j and self.n == n:
            return True
        return self.key == (n, np.asarray(i, np.int64).tobytes(), np.asarray(j, np.int64).tobytes())

    def matrix(self, off, diagonal):
        """The CSR matrix with ``off`` (C,) at (i, j) and (j, i) and ``diagonal`` (n,)."""
        data = _assemble(self.position, np.ascontiguousarray(off, dtype=np.float64),
                         np.ascontiguousarray(diagonal, dtype=np.float64), self.nnz)
        return self.with_data(data)

    def with_data(self, data):
        """The CSR matrix of this pattern with ``data`` (nnz,): :func:`csr_with_data` of one kept matrix of
        the pattern."""
        template = getattr(self, "_template", None)
        if template is None:
            template = self._template = sparse.csr_matrix((np.zeros(self.nnz), self.indices, self.indptr),
                                                          shape=(self.n, self.n))
        return csr_with_data(template, data)

    def laplacian_matrix(self, dt, g, diagonal):
        """:meth:`matrix` of ``off = dt * (-g)`` and ``diagonal``, without the temporaries (bit-identical:
        ``dt * (-g) == -(dt * g)`` in binary floating point)."""
        data = _assemble_scaled_off(self.position, float(dt), np.ascontiguousarray(g, dtype=np.float64),
                                    np.ascontiguousarray(diagonal, dtype=np.float64), self.nnz)
        return self.with_data(data)

    def scaled(self, matrix, d):
        """``D A D`` (D = diag(d)) of a matrix of this pattern, on the same pattern."""
        return self.with_data(self.scaled_data(matrix, d))

    def scaled_data(self, matrix, d):
        """The data of :meth:`scaled` alone (the refinement's products need no matrix object)."""
        return _scaled(matrix.data, np.ascontiguousarray(d, dtype=np.float64), self.rows, self.indices)

    def scaled_data_equal(self, matrix, d, other):
        """``(scaled_data(matrix, d), np.array_equal(that, other))`` in one pass (``other``: data of
        this pattern's length, e.g. the factorised matrix's)."""
        out = np.empty(len(matrix.data))
        equal = _scaled_equal(matrix.data, np.ascontiguousarray(d, dtype=np.float64), self.rows, self.indices,
                              np.ascontiguousarray(other, dtype=np.float64), out)
        return out, bool(equal)


@njit(cache=True)
def _assemble(position, off, diagonal, nnz):
    """``bincount(position, concatenate([off, off, diagonal]), nnz)`` without the temporaries (the same
    sums in the same order: bit-identical)."""
    data = np.zeros(nnz)
    c = off.shape[0]
    for k in range(c):
        data[position[k]] += off[k]
    for k in range(c):
        data[position[c + k]] += off[k]
    for k in range(diagonal.shape[0]):
        data[position[2 * c + k]] += diagonal[k]
    return data


@njit(cache=True)
def _assemble_scaled_off(position, dt, g, diagonal, nnz):
    """:func:`_assemble` of ``off = -(dt * g)``, formed entry by entry."""
    data = np.zeros(nnz)
    c = g.shape[0]
    for k in range(c):
        data[position[k]] += -(dt * g[k])
    for k in range(c):
        data[position[c + k]] += -(dt * g[k])
    for k in range(diagonal.shape[0]):
        data[position[2 * c + k]] += diagonal[k]
    return data


@njit(cache=True)
def _scaled(data, d, rows, indices):
    """``data * d[rows] * d[indices]`` in one pass (bit-identical)."""
    out = np.empty(data.shape[0])
    for k in range(data.shape[0]):
        out[k] = data[k] * d[rows[k]] * d[indices[k]]
    return out


@njit(cache=True)
def _scaled_equal(data, d, rows, indices, other, out):
    """``out = data * d[rows] * d[indices]`` (:func:`_scaled`'s products) and whether ``out`` equals
    ``other`` entry by entry (``np.array_equal``: NaN equals nothing), in one pass."""
    equal = other.shape[0] == data.shape[0]
    for k in range(data.shape[0]):
        out[k] = data[k] * d[rows[k]] * d[indices[k]]
    if equal:
        for k in range(data.shape[0]):
            if out[k] != other[k]:
                return False
    return equal
