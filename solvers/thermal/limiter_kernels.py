"""Compiled (numba) passes of the monotone limiter of :mod:`solvers.thermal.limited_correction`.

The same arithmetic as the array functions there (:func:`~solvers.thermal.limited_correction.zalesak_weights`
applied pass after pass, and the vertex-neighbourhood bounds), in the same order of summation, so the
results are identical bit for bit (tested); one call runs all passes without the temporary arrays of
the vectorised form (measured on the §3 bar, 28,484 cells, 57k faces: 20 passes in ~6 ms against
~170 ms vectorised). The passes after the first run over the faces with something left, and the faces
with zero increments are kept out of the sums (:func:`iterative_zalesak`): on the coupled benchmark's
107k faces (56k of them zero) its 4 passes took 5.6 ms, now 2.4 ms, standalone (BENCHMARKS.md).
"""

from __future__ import annotations

import numpy as np
from numba import njit


@njit(cache=True, error_model="numpy")
def iterative_zalesak(cells_a, cells_b, d_a, d_b, x0, lower, upper, passes):
    """``(x, taken, passes_run)``: up to ``passes`` passes of Zalesak's limiter, each applying to ``x`` the
    admissible part of what the last left of the face increments (face f adds ``-d_a[f]`` to ``cells_a[f]``
    and ``+d_b[f]`` to ``cells_b[f]``; ``cells_b[f] < 0``: a boundary face); ``taken`` (F,) the total
    weight of each face in [0, 1]. Stops when no face was limited (every face's weight of the pass is 1)
    or every face's step of the pass is < 1e-3.

    The same sums in the same order as every pass over every face, bit for bit, with less work: a face
    with nothing left (``taken == 1`` exactly: after its first unlimited pass, most faces) adds exact
    zeros to every sum, and so does a face whose increments are zero (a stored zero of the advection
    operator: half its entries, where a channel's other direction would be); the passes run over the
    others, and a zero face's weight, the smaller ``r_minus`` of its cells (what the formula gives for a
    zero increment), is formed alone. A face with nothing left cannot change the stop test either: its
    weight is that ``r_minus`` too, and a cell's ``r_minus`` is below 1 only when a face with something
    left takes heat out of it, whose weight is then at most that ``r_minus``."""
    n = x0.shape[0]
    nf = cells_a.shape[0]
    x = x0.copy()
    taken = np.zeros(nf)
    p_plus_a = np.zeros(n)
    p_plus_b = np.zeros(n)
    p_minus_a = np.zeros(n)
    p_minus_b = np.zeros(n)
    r_plus = np.empty(n)
    r_minus = np.empty(n)
    out_a = np.zeros(n)
    in_b = np.zeros(n)
    moving = np.empty(nf, dtype=np.int64)  # the faces with something left, ascending: with increments
    zero = np.empty(nf, dtype=np.int64)  # and with zero increments
    n_moving = 0
    n_zero = 0
    for f in range(nf):  # without a branch (the zeros alternate with the other faces)
        is_zero = (d_a[f] == 0.0) & ((cells_b[f] < 0) | (d_b[f] == 0.0))
        zero[n_zero] = f
        moving[n_moving] = f
        n_zero += is_zero
        n_moving += 1 - is_zero
    run = 0
    for _ in range(passes):
        run += 1
        p_plus_a[:] = 0.0
        p_plus_b[:] = 0.0
        p_minus_a[:] = 0.0
        p_minus_b[:] = 0.0
        for m in range(n_moving):
            f = moving[m]
            remaining = 1.0 - taken[f]
            inc = -(remaining * d_a[f])
            a = cells_a[f]
            p_plus_a[a] += max(inc, 0.0)
            p_minus_a[a] += min(inc, 0.0)
            b = cells_b[f]
            if b >= 0:
                inc_b = remaining * d_b[f]
                p_plus_b[b] += max(inc_b, 0.0)
                p_minus_b[b] += min(inc_b, 0.0)
        for i in range(n):
            pp = p_plus_a[i] + p_plus_b[i]
            pm = p_minus_a[i] + p_minus_b[i]
            room_up = max(upper[i] - x[i], 0.0)
            room_down = min(lower[i] - x[i], 0.0)
            r_plus[i] = min(1.0, room_up / pp) if pp > 0 else 1.0
            r_minus[i] = min(1.0, room_down / pm) if pm < 0 else 1.0
        all_full = True
        largest = 0.0
        out_a[:] = 0.0
        in_b[:] = 0.0
        for m in range(n_moving):
            f = moving[m]
            remaining = 1.0 - taken[f]
            a = cells_a[f]
            side_a = r_plus[a] if -(remaining * d_a[f]) > 0 else r_minus[a]
            b = cells_b[f]
            side_b = 1.0
            if b >= 0:
                side_b = r_plus[b] if remaining * d_b[f] > 0 else r_minus[b]
            alpha = min(side_a, side_b)
            if alpha < 1.0:
                all_full = False
            s = alpha * remaining
            largest = max(largest, s)
            out_a[a] += s * d_a[f]
            if b >= 0:
                in_b[b] += s * d_b[f]
            taken[f] = taken[f] + s
        for m in range(n_zero):  # no increment: r_minus on both sides, nothing added to out_a, in_b
            f = zero[m]
            side_b = 1.0
            if cells_b[f] >= 0:
                side_b = r_minus[cells_b[f]]
            alpha = min(r_minus[cells_a[f]], side_b)
            if alpha < 1.0:
                all_full = False
            s = alpha * (1.0 - taken[f])
            largest = max(largest, s)
            taken[f] = taken[f] + s
        for i in range(n):
            x[i] = x[i] - out_a[i] + in_b[i]
        if all_full or largest < 1e-3:
            break
        n_moving = _unfinished(moving, n_moving, taken)
        n_zero = _unfinished(zero, n_zero, taken)
    return x, taken, run


@njit(cache=True)
def _unfinished(faces, count, taken):
    """The first ``count`` of ``faces`` without those with nothing left (``1 - taken == 0`` exactly, i.e.
    ``taken == 1``), in place, in order; their number."""
    kept = 0
    for m in range(count):
        f = faces[m]
        if taken[f] != 1.0:
            faces[kept] = f
            kept += 1
    return kept


@njit(cache=True)
def vertex_bounds(cells, x, n_nodes):
    """``(lower, upper)`` (M,): the least and largest ``x`` over the cells sharing a node with each cell
    (``cells`` (M, k) node indices)."""
    m, k = cells.shape
    node_low = np.full(n_nodes, np.inf)
    node_high = np.full(n_nodes, -np.inf)
    for c in range(m):
        for j in range(k):
            v = cells[c, j]
            node_low[v] = min(node_low[v], x[c])
            node_high[v] = max(node_high[v], x[c])
    lower = np.empty(m)
    upper = np.empty(m)
    for c in range(m):
        lo = np.inf
        hi = -np.inf
        for j in range(k):
            lo = min(lo, node_low[cells[c, j]])
            hi = max(hi, node_high[cells[c, j]])
        lower[c] = lo
        upper[c] = hi
    return lower, upper


@njit(cache=True)
def face_increments(faces_a, faces_b, conduction, indptr, indices, data, v, factor):
    r"""``(cells_a, cells_b, flux, d_a, d_b)``: the faces of :func:`iterative_zalesak` and their increments
    [K], in one pass: the conduction faces (``faces_a``, ``faces_b``, flux ``conduction`` [W]), then the
    advection operator's product with ``v`` as face fluxes (the CSR matrix ``indptr, indices, data``; no rows:
    none), as :func:`solvers.thermal.limited_correction.advection_face_fluxes` defines them: each stored
    off-diagonal entry :math:`A_{ij}` a pair face j -> i with :math:`F = -A_{ij} v_j`, in the order of the
    entries, then each column with a non-zero sum :math:`\sum_i A_{ij}` a one-sided face of cell j with
    :math:`F = v_j \sum_i A_{ij}`, by ascending j (the column sums in the order of the entries: the arithmetic
    of ``np.bincount`` over the COO form). ``d_a = factor[cells_a] F``, ``d_b = factor[cells_b] F`` (0 for
    a one-sided face), ``factor`` = :math:`\Delta t / C`."""
    nc = faces_a.shape[0]
    n = factor.shape[0]
    n_rows = indptr.shape[0] - 1
    column = np.zeros(n)
    pairs = 0
    for i in range(n_rows):
        for k in range(indptr[i], indptr[i + 1]):
            column[indices[k]] += data[k]
            if indices[k] != i:
                pairs += 1
    one_sided = 0
    if n_rows > 0:
        for j in range(n):
            if column[j] != 0.0:
                one_sided += 1
    nf = nc + pairs + one_sided
    cells_a = np.empty(nf, dtype=np.int64)
    cells_b = np.empty(nf, dtype=np.int64)
    flux = np.empty(nf)
    for f in range(nc):
        cells_a[f] = faces_a[f]
        cells_b[f] = faces_b[f]
        flux[f] = conduction[f]
    f = nc
    for i in range(n_rows):
        for k in range(indptr[i], indptr[i + 1]):
            j = indices[k]
            if j != i:
                cells_a[f] = j
                cells_b[f] = i
                flux[f] = -data[k] * v[j]
                f += 1
    if n_rows > 0:
        for j in range(n):
            if column[j] != 0.0:
                cells_a[f] = j
                cells_b[f] = -1
                flux[f] = column[j] * v[j]
                f += 1
    d_a = np.empty(nf)
    d_b = np.empty(nf)
    for f in range(nf):
        d_a[f] = factor[cells_a[f]] * flux[f]
        b = cells_b[f]
        d_b[f] = factor[b] * flux[f] if b >= 0 else 0.0
    return cells_a, cells_b, flux, d_a, d_b
