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


@njit(cache=True, error_model="numpy")
def repair_bounds(x_high, weight, lower, upper, cells_a, cells_b, passes):
    """``(x, transfers)``: ``x_high`` with each cell outside ``[lower, upper]`` brought back by moving its
    excess heat through its interior faces to (or from) neighbours inside their bounds.

    A cell above its upper bound holds the excess :math:`E_i = w_i (x_i - upper_i) > 0` (``weight``
    w = C/Δt or any positive multiple of the heat capacities; below: :math:`E_i = w_i (x_i - lower_i) < 0`).
    A face neighbour j within its bounds can take :math:`R^+_j = w_j (upper_j - x_j)` or give
    :math:`R^-_j = w_j (x_j - lower_j)`; cell i asks each neighbour for its share
    :math:`q_{ij} = \\min(1, |E_i| / \\sum_k R_k) R_j`, and a neighbour asked by several cells scales
    the requests to its room. Each transfer t adds ``t / w`` to one cell and removes it from the other,
    so the energy is unchanged to round-off, no cell leaves its bounds (a neighbour takes at most
    its room up and gives at most its room down), and a violating cell moves towards its bound
    without passing it. ``passes`` rounds (a round resolves every violation whose neighbours have the
    room), fewer when a round moved nothing (the next would find the same state: the result is the
    same). ``transfers`` counts the faces that carried heat."""
    n = x_high.shape[0]
    nf = cells_a.shape[0]
    x = x_high.copy()
    excess = np.zeros(n)
    room_up = np.zeros(n)
    room_down = np.zeros(n)
    room_sum = np.zeros(n)
    asked_up = np.zeros(n)
    asked_down = np.zeros(n)
    moved = np.zeros(nf, dtype=np.bool_)
    # The first round runs over every cell and face; a later one over the cells whose state can have
    # changed (the violators and the cells a transfer moved: the others keep their x, so their excess and
    # rooms) and the faces of a violator (ascending: the sums in the same order; a face with no violator
    # adds nothing), bit for bit the same as every round over everything.
    check = np.arange(n)  # the cells to classify this round
    faces = np.arange(nf)  # the faces of this round
    pending = np.empty(n, dtype=np.int64)  # the next round's cells to classify
    face_buffer = np.empty(nf, dtype=np.int64)
    violators = np.empty(n, dtype=np.int64)
    listed = np.zeros(n, dtype=np.bool_)  # a cell in the next round's check list
    face_on = np.zeros(nf, dtype=np.bool_)
    adjacency_start = np.zeros(0, dtype=np.int64)  # the interior faces of each cell, built for a second round
    adjacency = np.zeros(0, dtype=np.int64)
    for round_ in range(passes):
        n_violators = 0
        for m in range(check.shape[0]):
            i = check[m]
            excess[i] = 0.0
            room_up[i] = 0.0
            room_down[i] = 0.0
            if x[i] > upper[i]:
                excess[i] = weight[i] * (x[i] - upper[i])
                violators[n_violators] = i
                n_violators += 1
            elif x[i] < lower[i]:
                excess[i] = weight[i] * (x[i] - lower[i])
                violators[n_violators] = i
                n_violators += 1
            else:
                room_up[i] = weight[i] * (upper[i] - x[i])
                room_down[i] = weight[i] * (x[i] - lower[i])
        if n_violators == 0:
            break
        if round_ > 0:
            if adjacency_start.shape[0] == 0:
                adjacency_start, adjacency = _cell_faces(cells_a, cells_b, n)
            n_faces = 0
            for m in range(n_violators):
                i = violators[m]
                for k in range(adjacency_start[i], adjacency_start[i + 1]):
                    f = adjacency[k]
                    if not face_on[f]:
                        face_on[f] = True
                        face_buffer[n_faces] = f
                        n_faces += 1
            faces = np.sort(face_buffer[:n_faces])
            for m in range(n_faces):
                face_on[faces[m]] = False
        for m in range(faces.shape[0]):
            f = faces[m]
            a = cells_a[f]
            b = cells_b[f]
            if b < 0:
                continue
            if excess[a] > 0:
                room_sum[a] += room_up[b]
            elif excess[a] < 0:
                room_sum[a] += room_down[b]
            if excess[b] > 0:
                room_sum[b] += room_up[a]
            elif excess[b] < 0:
                room_sum[b] += room_down[a]
        for m in range(faces.shape[0]):  # what each violator asks of each neighbour
            f = faces[m]
            a = cells_a[f]
            b = cells_b[f]
            if b < 0:
                continue
            for i, j in ((a, b), (b, a)):
                if excess[i] > 0 and room_sum[i] > 0:
                    asked_up[j] += min(1.0, excess[i] / room_sum[i]) * room_up[j]
                elif excess[i] < 0 and room_sum[i] > 0:
                    asked_down[j] += min(1.0, -excess[i] / room_sum[i]) * room_down[j]
        moved_now = False
        for m in range(n_violators):
            listed[violators[m]] = True
            pending[m] = violators[m]
        n_check = n_violators
        for m in range(faces.shape[0]):  # the transfers, each neighbour's requests scaled to its room
            f = faces[m]
            a = cells_a[f]
            b = cells_b[f]
            if b < 0:
                continue
            for i, j in ((a, b), (b, a)):
                if excess[i] > 0 and room_sum[i] > 0 and room_up[j] > 0:
                    t = min(1.0, excess[i] / room_sum[i]) * room_up[j] * min(1.0, room_up[j] / asked_up[j])
                    x[i] -= t / weight[i]
                    x[j] += t / weight[j]
                    moved[f] = True
                    moved_now = True
                elif excess[i] < 0 and room_sum[i] > 0 and room_down[j] > 0:
                    t = min(1.0, -excess[i] / room_sum[i]) * room_down[j] * min(1.0, room_down[j] / asked_down[j])
                    x[i] += t / weight[i]
                    x[j] -= t / weight[j]
                    moved[f] = True
                    moved_now = True
                else:
                    continue
                if not listed[j]:
                    listed[j] = True
                    pending[n_check] = j
                    n_check += 1
        if not moved_now:  # nothing moved: x is unchanged, so would every further round be
            break
        for m in range(faces.shape[0]):  # the sums back to zero (set only at the cells of these faces)
            f = faces[m]
            for c in (cells_a[f], cells_b[f]):
                if c >= 0:
                    room_sum[c] = 0.0
                    asked_up[c] = 0.0
                    asked_down[c] = 0.0
        check = pending[:n_check].copy()
        for m in range(n_check):
            listed[check[m]] = False
    transfers = 0
    for f in range(nf):
        if moved[f]:
            transfers += 1
    return x, transfers


@njit(cache=True)
def _cell_faces(cells_a, cells_b, n):
    """``(start, faces)``: the interior faces (``cells_b >= 0``) of each cell i, ``faces[start[i]:start[i + 1]]``."""
    start = np.zeros(n + 1, dtype=np.int64)
    for f in range(cells_a.shape[0]):
        if cells_b[f] >= 0:
            start[cells_a[f] + 1] += 1
            start[cells_b[f] + 1] += 1
    for i in range(n):
        start[i + 1] += start[i]
    fill = start[:-1].copy()
    faces = np.empty(start[n], dtype=np.int64)
    for f in range(cells_a.shape[0]):
        if cells_b[f] >= 0:
            for c in (cells_a[f], cells_b[f]):
                faces[fill[c]] = f
                fill[c] += 1
    return start, faces


@njit(cache=True)
def repair_must_fail(x_high, weight, lower, upper, cells_a, cells_b, slack, margin):
    """Whether :func:`repair_bounds` is certain to leave a cell outside ``[lower - slack, upper + slack]``
    (then the caller goes to flux-corrected transport without running it; the result is the same).

    A cell i above its bound gives heat only to face neighbours within their bounds, each at most its
    room up :math:`w_j (upper_j - x_j)`, which can only shrink unless j gives heat to a cell below its
    bound (j is next to one, or is one); a neighbour above its bound ends at it, so with no room but
    round-off. So when no neighbour of i is, or is next to, a cell below its bound, i ends at least at
    :math:`x_i - \\sum_j R^+_j / w_i`; if that is above ``upper_i + slack`` (with ``margin`` [K] for the
    round-off of the transfers, in i and each neighbour), the repair fails. The same below a bound."""
    n = x_high.shape[0]
    nf = cells_a.shape[0]
    state = np.zeros(n, dtype=np.int8)
    for i in range(n):
        if x_high[i] > upper[i] + slack:
            state[i] = 1
        elif x_high[i] < lower[i] - slack:
            state[i] = -1
        elif x_high[i] > upper[i]:
            state[i] = 2  # a violator within the slack: it gives heat too (its room is zero)
        elif x_high[i] < lower[i]:
            state[i] = -2
    # near_below[j]: j is below its bound or next to such a cell (its room up may grow); near_above alike
    near_below = np.zeros(n, dtype=np.bool_)
    near_above = np.zeros(n, dtype=np.bool_)
    for i in range(n):
        if state[i] < 0:
            near_below[i] = True
        elif state[i] > 0:
            near_above[i] = True
    for f in range(nf):
        a = cells_a[f]
        b = cells_b[f]
        if b < 0:
            continue
        if state[a] < 0:
            near_below[b] = True
        elif state[a] > 0:
            near_above[b] = True
        if state[b] < 0:
            near_below[a] = True
        elif state[b] > 0:
            near_above[a] = True
    room = np.zeros(n)  # for a violator beyond the slack: what its neighbours can take (give) at most [J]
    open_ = np.zeros(n, dtype=np.bool_)  # a neighbour whose room may grow: no certainty
    for f in range(nf):
        a = cells_a[f]
        b = cells_b[f]
        if b < 0:
            continue
        for i, j in ((a, b), (b, a)):
            if state[i] == 1:
                if near_below[j]:
                    open_[i] = True
                elif state[j] == 0:
                    room[i] += weight[j] * (upper[j] - x_high[j] + margin)
                else:  # above its bound: ends at it
                    room[i] += weight[j] * margin
            elif state[i] == -1:
                if near_above[j]:
                    open_[i] = True
                elif state[j] == 0:
                    room[i] += weight[j] * (x_high[j] - lower[j] + margin)
                else:
                    room[i] += weight[j] * margin
    for i in range(n):
        if open_[i]:
            continue
        if state[i] == 1 and x_high[i] - room[i] / weight[i] - margin > upper[i] + slack:
            return True
        if state[i] == -1 and x_high[i] + room[i] / weight[i] + margin < lower[i] - slack:
            return True
    return False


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
