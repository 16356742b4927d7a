"""Compiled (numba) repair of the monotone limiter of :mod:`solvers.thermal.limited_correction`: the
corrected step's solution brought back within its local bounds by moving heat between face neighbours
(:func:`repair_bounds`, its later rounds over the cells whose state can have changed), and the cheap test
that tells a repair certain to fail (:func:`repair_must_fail`), when flux-corrected transport
(:func:`solvers.thermal.limiter_kernels.iterative_zalesak`) is taken at once.
"""

from __future__ import annotations

import numpy as np
from numba import njit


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
