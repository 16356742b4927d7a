"""Compiled (numba) passes of the monotone limiter of :mod:`solvers.thermal.limited_correction`.

The same arithmetic as the array functions there (:func:`~solvers.thermal.limited_correction.zalesak_weights`
applied pass after pass, and the vertex-neighbourhood bounds), in the same order of summation, so the
results are identical bit for bit (tested); one call runs all passes without the temporary arrays of
the vectorised form (measured on the §3 bar, 28,484 cells, 57k faces: 20 passes in ~6 ms against
~170 ms vectorised).
"""

from __future__ import annotations

import numpy as np
from numba import njit


@njit(cache=True, error_model="numpy")
def iterative_zalesak(cells_a, cells_b, d_a, d_b, x0, lower, upper, passes):
    """``(x, taken)``: up to ``passes`` passes of Zalesak's limiter, each applying to ``x`` the admissible
    part of what the last left of the face increments (face f adds ``-d_a[f]`` to ``cells_a[f]`` and
    ``+d_b[f]`` to ``cells_b[f]``; ``cells_b[f] < 0``: a boundary face); ``taken`` (F,) the total
    weight of each face in [0, 1]. Stops when no face was limited or every weight of a pass is < 1e-3."""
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
    step = np.empty(nf)
    for _ in range(passes):
        p_plus_a[:] = 0.0
        p_plus_b[:] = 0.0
        p_minus_a[:] = 0.0
        p_minus_b[:] = 0.0
        for f in range(nf):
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
        for f in range(nf):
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
            step[f] = s
            largest = max(largest, s)
        out_a[:] = 0.0
        in_b[:] = 0.0
        for f in range(nf):
            out_a[cells_a[f]] += step[f] * d_a[f]
            b = cells_b[f]
            if b >= 0:
                in_b[b] += step[f] * d_b[f]
        for i in range(n):
            x[i] = x[i] - out_a[i] + in_b[i]
        for f in range(nf):
            taken[f] = taken[f] + step[f]
        if all_full or largest < 1e-3:
            break
    return x, taken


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
