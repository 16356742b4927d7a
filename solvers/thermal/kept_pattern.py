r"""A sparse matrix's pattern kept for sums that change only its values (:class:`KeptPattern`), so
that the time schemes' step matrices :math:`C/\Delta t + \theta K` and :math:`K - \mathrm{diag}(d)`
are filled in place instead of re-sorted by scipy's sparse sums at every step
(:mod:`solvers.thermal.time_scheme`)."""

from __future__ import annotations

import numpy as np
import scipy.sparse as sp
from numba import njit

__all__ = ["KeptPattern", "as_csr", "sum_in_places"]


def as_csr(matrix):
    """``matrix`` as a CSR matrix: itself when it is one (scipy's ``csr_matrix(m)`` of a CSR matrix makes
    a new object on the same arrays, after its format checks), else converted."""
    return matrix if getattr(matrix, "format", None) == "csr" else sp.csr_matrix(matrix)


@njit(cache=True)
def _diagonal_places(indptr, indices):
    """The place of each row's diagonal entry in a CSR matrix with sorted indices (-1: none)."""
    n = indptr.shape[0] - 1
    out = np.full(n, -1, dtype=np.int64)
    for i in range(n):
        for k in range(indptr[i], indptr[i + 1]):
            if indices[k] == i:
                out[i] = k
                break
            if indices[k] > i:
                break
    return out


@njit(cache=True)
def _without_zeros(indptr, indices, data):
    """``(indptr, indices, data)`` of the CSR matrix without its entries that are exactly zero (the
    arrays scipy's ``eliminate_zeros`` leaves, made in one pass into new arrays)."""
    n = indptr.shape[0] - 1
    kept = 0
    for k in range(data.shape[0]):
        if data[k] != 0.0:
            kept += 1
    out_ptr = np.empty(n + 1, dtype=indptr.dtype)
    out_ind = np.empty(kept, dtype=indices.dtype)
    out_data = np.empty(kept)
    m = 0
    out_ptr[0] = 0
    for i in range(n):
        for k in range(indptr[i], indptr[i + 1]):
            if data[k] != 0.0:
                out_ind[m] = indices[k]
                out_data[m] = data[k]
                m += 1
        out_ptr[i + 1] = m
    return out_ptr, out_ind, out_data


@njit(cache=True)
def _sum_in_places(n, first_places, first, second_places, second):
    out = np.zeros(n)
    for k in range(first_places.shape[0]):
        out[first_places[k]] = first[k]
    for k in range(second_places.shape[0]):
        out[second_places[k]] = out[second_places[k]] + second[k]
    return out


@njit(cache=True)
def _add_diagonal(values, scale, scaled, places, diagonal, add):
    """:meth:`KeptPattern.add_diagonal` in one pass: the same products and sums (``values * scale``, then
    ``diagonal + data`` or ``data - diagonal`` at the diagonal's places) without the gathered temporaries."""
    out = np.empty(values.shape[0])
    if scaled:
        for k in range(values.shape[0]):
            out[k] = values[k] * scale
    else:
        for k in range(values.shape[0]):
            out[k] = values[k]
    if add:
        for i in range(places.shape[0]):
            out[places[i]] = diagonal[i] + out[places[i]]
    else:
        for i in range(places.shape[0]):
            out[places[i]] = out[places[i]] - diagonal[i]
    return out


def sum_in_places(n: int, first_places, first, second_places, second) -> np.ndarray:
    """The values (n,) of a sum of two matrices in their union's pattern: ``first`` put at ``first_places``
    (distinct places), then ``second`` added at ``second_places`` (one addition per entry, as
    ``values[places] = values[places] + second``: the same values bit for bit), in one compiled pass."""
    return _sum_in_places(int(n), np.asarray(first_places), np.asarray(first, dtype=np.float64),
                          np.asarray(second_places), np.asarray(second, dtype=np.float64))


def _same_memory(a, b) -> bool:
    """Whether the arrays are views of the same memory (same address, shape, strides and type; scipy's
    conversion of a CSR matrix gives views of its index arrays, not the arrays). ``b`` is held by the
    pattern, so its memory cannot have been given to another array."""
    return a is b or (a.__array_interface__["data"][0] == b.__array_interface__["data"][0] and a.shape == b.shape
                      and a.strides == b.strides and a.dtype == b.dtype)


class KeptPattern:
    """A sparse matrix's pattern with every diagonal entry stored, kept for sums that change only its
    values: :math:`M \\pm \\mathrm{diag}(v)`, a scalar multiple, a sum with another kept pattern, filled
    into fixed places instead of scipy's sum (which merges and sorts the two patterns, each time).

    The same arithmetic as scipy's sparse sums: every entry of a sum of two matrices is one addition
    of its two values (a stored value plus 0 is that value), so the values are equal bit for bit; and
    the same pattern: scipy drops the entries that are exactly zero, and so does :meth:`matrix`.
    ``base`` is taken canonical (duplicates summed, indices sorted); the rows without a diagonal entry
    get an explicit zero one."""

    def __init__(self, base):
        source = sp.csr_matrix(base)
        n = source.shape[0]
        canonical = bool(source.has_canonical_format)
        diagonal = _diagonal_places(source.indptr, source.indices) if canonical else None
        if diagonal is not None and diagonal.min(initial=0) >= 0:  # canonical with every diagonal: as it is
            self.shape, self.indices, self.indptr = source.shape, source.indices.copy(), source.indptr.copy()
            self.values = np.array(source.data, dtype=np.float64)  #: the base's values in this pattern
            self.diagonal = diagonal  #: the places of the diagonal entries, row by row
            self._refillable, self._source, self._source_places = True, (source.shape, self.indptr, self.indices), None
            self._source_arrays = (source.indptr, source.indices)  # the source's own index arrays (see refill)
            return
        m = sp.csr_matrix(source, dtype=np.float64, copy=True)
        m.sum_duplicates()
        rows = np.repeat(np.arange(n), np.diff(m.indptr))
        if np.count_nonzero(m.indices == rows) < n:  # the missing diagonal entries, as stored zeros
            ones = sp.csr_matrix((np.ones(len(m.indices)), m.indices, m.indptr), shape=m.shape)
            pattern = (ones + sp.identity(n, format="csr")).tocsr()
            p_rows = np.repeat(np.arange(n), np.diff(pattern.indptr))
            values = np.zeros(len(pattern.indices))
            values[np.searchsorted(p_rows * n + pattern.indices, rows * n + m.indices)] = m.data
            m, rows = sp.csr_matrix((values, pattern.indices, pattern.indptr), shape=m.shape), p_rows
        self.shape, self.indices, self.indptr = m.shape, m.indices, m.indptr
        self.values = m.data
        self.diagonal = np.flatnonzero(m.indices == rows)
        # the places of the source's entries, for :meth:`refill` (a canonical source only: no duplicates)
        self._refillable = canonical
        self._source = (source.shape, source.indptr.copy(), source.indices.copy())
        self._source_arrays = (source.indptr, source.indices)
        self._source_places = self.places_of(np.repeat(np.arange(n), np.diff(source.indptr)), source.indices)

    @property
    def rows(self) -> np.ndarray:
        """The row of every entry."""
        return np.repeat(np.arange(self.shape[0]), np.diff(self.indptr))

    def places_of(self, rows, cols) -> np.ndarray:
        """The places of the entries (rows, cols), all in this pattern."""
        n = self.shape[1]
        return np.searchsorted(self.rows * n + self.indices, np.asarray(rows, dtype=np.int64) * n + cols)

    def refill(self, base) -> bool:
        """Take the values of ``base`` if it has the pattern this was built from (as stored: the same
        indptr and indices), as a new pattern of it would; False (nothing changed) otherwise."""
        source = as_csr(base)
        shape, indptr, indices = self._source
        # the same index arrays as the source's (a matrix made on a fixed pattern, e.g. the upwind advection's,
        # shares them; scipy's matrices never change them in place once canonical): the same pattern
        shared = _same_memory(source.indptr, self._source_arrays[0]) and _same_memory(source.indices, self._source_arrays[1])
        if not (self._refillable and source.shape == shape and (shared or (np.array_equal(source.indptr, indptr)
                                                                          and np.array_equal(source.indices, indices)))):
            return False
        if self._source_places is None:  # the pattern is the source's
            self.values = np.array(source.data, dtype=np.float64)
            return True
        values = np.zeros(len(self.indices))
        values[self._source_places] = source.data
        self.values = values
        return True

    def places_in(self, other: "KeptPattern") -> np.ndarray:
        """The places of this pattern's entries in ``other``'s, which holds them all."""
        return other.places_of(self.rows, self.indices)

    def union(self, other: "KeptPattern") -> "KeptPattern":
        """The pattern of both (values zero)."""
        ones = lambda k: sp.csr_matrix((np.ones(len(k.indices)), k.indices, k.indptr), shape=k.shape)  # noqa: E731
        union = KeptPattern(ones(self) + ones(other))
        union.values = np.zeros(len(union.indices))
        return union

    def add_diagonal(self, diagonal, values=None, scale: float = 1.0, sign: float = 1.0) -> np.ndarray:
        """The values of :math:`\\mathrm{diag}(v) + s M` (``sign`` -1: :math:`s M - \\mathrm{diag}(v)`)
        for M this pattern's ``values`` (default the base's) and v ``diagonal``."""
        values = self.values if values is None else values
        diagonal = np.asarray(diagonal)
        if values.dtype == np.float64 and diagonal.dtype == np.float64 and diagonal.shape == self.diagonal.shape:
            return _add_diagonal(values, float(scale), scale != 1.0, self.diagonal, diagonal, sign > 0)
        data = values * scale if scale != 1.0 else values.copy()
        if sign > 0:
            data[self.diagonal] = diagonal + data[self.diagonal]
        else:
            data[self.diagonal] = data[self.diagonal] - diagonal
        return data

    def matrix(self, data, zeros: bool = False) -> sp.csr_matrix:
        """The CSR matrix of ``data`` in this pattern: its exact zeros dropped, as scipy's sums drop them,
        or (``zeros``) kept as stored entries (a matrix only multiplied or solved with: the same products
        bit for bit, and no pass over the entries; it shares this pattern's index arrays)."""
        if zeros or data.all():
            out = sp.csr_matrix((data, self.indices, self.indptr), shape=self.shape)
            out.has_sorted_indices = True
            return out
        indptr, indices, values = _without_zeros(self.indptr, self.indices, np.asarray(data, dtype=np.float64))
        out = sp.csr_matrix((values, indices, indptr), shape=self.shape)
        out.has_sorted_indices = True
        return out
