r"""Gershgorin's explicit stability limit in compiled passes (:mod:`solvers.thermal.time_scheme`):

.. math:: \Delta t \le \min_i \frac{2 C_i}{\sum_j |K_{ij}|}

over a CSR matrix's stored values (or a kept pattern's values, its exact zeros skipped as the
matrix made from them drops them). The row sums are those of scipy's ``abs(K).sum(axis=1)`` bit for
bit: scipy reduces each row by ``np.add.reduceat``, the row's first value plus numpy's pairwise sum
of the rest (sequential below 8 values, eight accumulators up to 128, halves above), and so do these
(tests/solvers/thermal/test_explicit_limit.py pins them against the scipy form).
"""

from __future__ import annotations

import numpy as np
from numba import njit

__all__ = ["absolute_row_sums", "gershgorin_limit"]

#: numpy's block of its pairwise summation (numpy/_core/src/umath/loops_utils.h.src, PW_BLOCKSIZE)
PAIRWISE_BLOCK = 128


@njit(cache=True)
def _block_sum(a, start, n):
    """numpy's pairwise sum of ``a[start:start + n]`` for ``n`` up to :data:`PAIRWISE_BLOCK`."""
    if n < 8:
        res = -0.0
        for i in range(n):
            res += a[start + i]
        return res
    r0, r1, r2, r3 = a[start], a[start + 1], a[start + 2], a[start + 3]
    r4, r5, r6, r7 = a[start + 4], a[start + 5], a[start + 6], a[start + 7]
    i = 8
    while i < n - (n % 8):
        r0 += a[start + i]
        r1 += a[start + i + 1]
        r2 += a[start + i + 2]
        r3 += a[start + i + 3]
        r4 += a[start + i + 4]
        r5 += a[start + i + 5]
        r6 += a[start + i + 6]
        r7 += a[start + i + 7]
        i += 8
    res = ((r0 + r1) + (r2 + r3)) + ((r4 + r5) + (r6 + r7))
    while i < n:
        res += a[start + i]
        i += 1
    return res


@njit(cache=True)
def _pairwise_sum(a, start, n):
    """numpy's pairwise sum of ``a[start:start + n]`` (its order of additions, so the same value): blocks
    of up to :data:`PAIRWISE_BLOCK` values, longer runs split in halves (a multiple of 8 first) and the
    halves' sums added, taken here by an explicit stack (a compiled function cached by numba must not
    call itself)."""
    if n <= PAIRWISE_BLOCK:
        return _block_sum(a, start, n)
    depth = 64
    starts = np.empty(depth, dtype=np.int64)
    sizes = np.empty(depth, dtype=np.int64)
    stage = np.zeros(depth, dtype=np.int64)  # 0: left half to do, 1: right half to do, 2: both done
    left = np.zeros(depth)
    starts[0], sizes[0], stage[0] = start, n, 0
    top = 0
    result = 0.0
    while top >= 0:
        s, m = starts[top], sizes[top]
        n2 = m // 2
        n2 -= n2 % 8
        if stage[top] == 0:
            stage[top] = 1
            if n2 <= PAIRWISE_BLOCK:
                left[top] = _block_sum(a, s, n2)
            else:
                top += 1
                starts[top], sizes[top], stage[top] = s, n2, 0
                continue
        if stage[top] == 1:
            stage[top] = 2
            if m - n2 <= PAIRWISE_BLOCK:
                result = left[top] + _block_sum(a, s + n2, m - n2)
            else:
                top += 1
                starts[top], sizes[top], stage[top] = s + n2, m - n2, 0
                continue
        else:  # the right half's sum is in ``result``
            result = left[top] + result
        top -= 1
        if top >= 0:  # hand this node's sum to its parent
            if stage[top] == 1:
                left[top] = result
            # stage 2: the parent adds it as its right half (above)
    return result


@njit(cache=True)
def _absolute_row_sums(indptr, data, skip_zeros):
    n = indptr.shape[0] - 1
    rows = np.zeros(n)
    longest = 0
    for i in range(n):
        longest = max(longest, indptr[i + 1] - indptr[i])
    buffer = np.empty(longest + 1)
    for i in range(n):
        start, end = indptr[i], indptr[i + 1]
        m = end - start  # the values counted (without the zeros skipped)
        if m > 8 and skip_zeros:
            m = 0
            for k in range(start, end):
                m += 1 if data[k] != 0.0 else 0
        if m == 0:
            continue
        if m <= 8:
            # the first value, plus the sequential sum of the others (numpy's sum of fewer than 8); an exact
            # zero adds nothing to a sum of absolute values, so the zeros skipped are only not counted
            counted = 0
            first = 0.0
            rest = -0.0
            for k in range(start, end):
                a = abs(data[k])
                if counted == 0:
                    first = a
                else:
                    rest += a
                counted += 1 if (a != 0.0 or not skip_zeros) else 0
        else:  # the values after the first are 8 or more: numpy's pairwise sum of them (the zeros out)
            j = 0
            for k in range(start, end):
                a = abs(data[k])
                buffer[j] = a
                j += 1 if (a != 0.0 or not skip_zeros) else 0
            first = buffer[0]
            rest = _pairwise_sum(buffer, 1, m - 1)
        rows[i] = first + rest if m > 1 else first  # reduceat: the first value, plus the sum of the others
    return rows


def absolute_row_sums(indptr, data, skip_zeros: bool = False) -> np.ndarray:
    """:math:`\\sum_j |K_{ij}|` (M,) of the CSR arrays ``indptr``, ``data`` in scipy's order of additions
    (``skip_zeros``: without the exactly zero values, as a kept pattern's matrix drops them)."""
    return _absolute_row_sums(np.asarray(indptr, dtype=np.int64), np.asarray(data, dtype=np.float64), bool(skip_zeros))


@njit(cache=True)
def _gershgorin_limit(capacity, rows):
    best = np.inf
    for i in range(rows.shape[0]):
        if rows[i] > 0.0:
            best = min(best, 2.0 * capacity[i] / rows[i])
    return best


def gershgorin_limit(capacity, rows) -> float:
    """:math:`\\min_i 2 C_i / r_i` over the rows with :math:`r_i > 0` [s] (inf without one), for the heat
    capacities ``capacity`` (M,) [J/K] and the absolute row sums ``rows`` (M,) [W/K]."""
    return float(_gershgorin_limit(np.asarray(capacity, dtype=np.float64), np.asarray(rows, dtype=np.float64)))
