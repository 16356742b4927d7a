"""Compiled (numba) passes of the monotone limiter of :mod:`solvers.thermal.limited_correction`.

The same arithmetic as the array functions there (:func:`~solvers.thermal.limited_correction.zalesak_weights`
applied pass after pass, and the vertex-neighbourhood bounds), in the same order of summation, so the
results are identical bit for bit (tested); one call runs all passes without the temporary arrays of
the vectorised form (measured on the §3 bar, 28,484 cells, 57k faces: 20 passes in ~6 ms against
~170 ms vectorised). The passes after the first run over a list of the faces with something left
(:func:`iterative_zalesak`), and the combination forms no array of all faces
(:func:`limited_combination`: its first pass reads the conduction fluxes and the advection operator
as they come; on the coupled benchmark at 9,915 spheres ~500k faces, of which a few thousand are left
after the first pass). The per-cell quantities of a pass are one record per cell (``cell`` (M, 8)), and
the loops over the faces are written out, not calls (numba's code of a call there was ~4x slower,
measured). BENCHMARKS.md, "The heat step's monotone combination at 9,915 spheres".
"""

from __future__ import annotations

import numpy as np
from numba import njit


#: the columns of a cell's record in the passes' (M, 8) work array: Zalesak's factors r+ and r-, the
#: pass's increments out of the cell (as cell a) and into it (as cell b), and the next pass's sums of the
#: positive and negative increments at the cell as cell a and as cell b (a face's side reads and writes
#: one record, one cache line, instead of eight arrays)
R_PLUS, R_MINUS, OUT_A, IN_B, PLUS_A, MINUS_A, PLUS_B, MINUS_B = range(8)


@njit(cache=True, error_model="numpy", inline="always")
def _add_sums(cell, a, b, remaining, d_a, d_b):
    """A face's increments with ``remaining`` of it left, added to the next pass's sums of its cells."""
    inc = -(remaining * d_a)
    cell[a, PLUS_A] += max(inc, 0.0)
    cell[a, MINUS_A] += min(inc, 0.0)
    if b >= 0:
        inc_b = remaining * d_b
        cell[b, PLUS_B] += max(inc_b, 0.0)
        cell[b, MINUS_B] += min(inc_b, 0.0)


@njit(cache=True, error_model="numpy", inline="always")
def _factors(cell, i, x, lower, upper):
    """Zalesak's r+ and r- of cell i at ``x`` from its sums, which are then set back to zero."""
    pp = cell[i, PLUS_A] + cell[i, PLUS_B]
    pm = cell[i, MINUS_A] + cell[i, MINUS_B]
    room_up = max(upper - x, 0.0)
    room_down = min(lower - x, 0.0)
    cell[i, R_PLUS] = min(1.0, room_up / pp) if pp > 0 else 1.0
    cell[i, R_MINUS] = min(1.0, room_down / pm) if pm < 0 else 1.0
    cell[i, PLUS_A] = 0.0
    cell[i, MINUS_A] = 0.0
    cell[i, PLUS_B] = 0.0
    cell[i, MINUS_B] = 0.0


@njit(cache=True, error_model="numpy")
def zalesak_passes(ints, floats, listed, cell, x, lower, upper, passes, run, stop):
    """Pass ``run`` of :func:`iterative_zalesak` ended (its step taken into ``x``, in place; the next
    factors formed unless ``stop``) and the passes after it, up to ``passes``, over the ``listed`` faces
    (``ints`` (3, F) int32 rows a, b, tag, ``floats`` (3, F) rows d_a, d_b, taken, the faces with something
    left in the order of the faces; ``cell`` with the pass's increments and the next pass's sums):
    ``(passes_run, listed)``, the lists shortened to the faces with something left, ``cell`` zero but
    for the factors. One pass over the faces per pass (a face's step and the next pass's sums together,
    the same sums in the same order as a pass of their own) and one over the cells."""
    n = x.shape[0]
    while True:
        for i in range(n):
            xi = x[i] - cell[i, OUT_A] + cell[i, IN_B]
            x[i] = xi
            cell[i, OUT_A] = 0.0
            cell[i, IN_B] = 0.0
            if not stop:
                _factors(cell, i, xi, lower[i], upper[i])
        if stop:
            return run, listed
        run += 1
        all_full = True
        largest = 0.0
        kept = 0
        for m in range(listed):  # (the steps written out: the compiled code of a call was ~4x slower)
            a, b, d_a, d_b, t = ints[0, m], ints[1, m], floats[0, m], floats[1, m], floats[2, m]
            remaining = 1.0 - t
            side_a = cell[a, R_PLUS] if -(remaining * d_a) > 0 else cell[a, R_MINUS]
            side_b = 1.0
            if b >= 0:
                side_b = cell[b, R_PLUS] if remaining * d_b > 0 else cell[b, R_MINUS]
            alpha = min(side_a, side_b)
            s = alpha * remaining
            cell[a, OUT_A] += s * d_a
            if b >= 0:
                cell[b, IN_B] += s * d_b
            t = t + s
            if t != 1.0:  # something left: in the next pass
                _add_sums(cell, a, b, 1.0 - t, d_a, d_b)
                ints[0, kept], ints[1, kept], ints[2, kept] = a, b, ints[2, m]
                floats[0, kept], floats[1, kept], floats[2, kept] = d_a, d_b, t
                kept += 1
            if alpha < 1.0:
                all_full = False
            largest = max(largest, s)
        listed = kept
        stop = all_full or largest < 1e-3 or run >= passes


@njit(cache=True, error_model="numpy")
def iterative_zalesak(cells_a, cells_b, d_a, d_b, x0, lower, upper, passes):
    """``(x, taken, passes_run)``: up to ``passes`` passes of Zalesak's limiter, each applying to ``x`` the
    admissible part of what the last left of the face increments (face f adds ``-d_a[f]`` to ``cells_a[f]``
    and ``+d_b[f]`` to ``cells_b[f]``; ``cells_b[f] < 0``: a boundary face); ``taken`` (F,) the total
    weight of each face in [0, 1]. Stops when no face was limited (every face's weight of the pass is 1)
    or every face's step of the pass is < 1e-3.

    The same sums in the same order as every pass over every face, bit for bit, with less work: a face
    with nothing left (``taken == 1`` exactly: after its first unlimited pass, most faces) adds exact
    zeros to every sum (a sum starting at +0 is never -0, so adding +-0 leaves it as it is), and cannot
    change the stop test either: its weight is the smaller ``r_minus`` of its cells (what the formula
    gives for a zero increment), and a cell's ``r_minus`` is below 1 only when a face with something left
    takes heat out of it, whose weight is then at most that ``r_minus``. So the passes after the first run
    over a list of the faces with something left (:func:`zalesak_passes`), formed by the first."""
    n = x0.shape[0]
    nf = cells_a.shape[0]
    x = x0.copy()
    if passes < 1:
        return x, np.zeros(nf), 0
    cell = np.zeros((n, 8))
    for f in range(nf):  # the first pass's sums
        _add_sums(cell, cells_a[f], cells_b[f], 1.0 - 0.0, d_a[f], d_b[f])
    for i in range(n):
        _factors(cell, i, x[i], lower[i], upper[i])
    ints = np.empty((3, nf), np.int32)
    floats = np.empty((3, nf))
    all_full = True
    largest = 0.0
    listed = 0
    for f in range(nf):  # its steps, the faces with something left listed
        a, b, da, db = cells_a[f], cells_b[f], d_a[f], d_b[f]
        side_a = cell[a, R_PLUS] if -((1.0 - 0.0) * da) > 0 else cell[a, R_MINUS]
        side_b = 1.0
        if b >= 0:
            side_b = cell[b, R_PLUS] if (1.0 - 0.0) * db > 0 else cell[b, R_MINUS]
        alpha = min(side_a, side_b)
        s = alpha * (1.0 - 0.0)
        cell[a, OUT_A] += s * da
        if b >= 0:
            cell[b, IN_B] += s * db
        t = 0.0 + s
        if t != 1.0:
            _add_sums(cell, a, b, 1.0 - t, da, db)
            ints[0, listed], ints[1, listed], ints[2, listed] = a, b, f
            floats[0, listed], floats[1, listed], floats[2, listed] = da, db, t
            listed += 1
        if alpha < 1.0:
            all_full = False
        largest = max(largest, s)
    stop = all_full or largest < 1e-3 or passes == 1
    run, listed = zalesak_passes(ints, floats, listed, cell, x, lower, upper, passes, 1, stop)
    taken = np.ones(nf)  # a face no longer listed has taken all of its increments
    for m in range(listed):
        taken[ints[2, m]] = floats[2, m]
    return x, taken, run


@njit(cache=True, error_model="numpy")
def limited_combination(faces_a, faces_b, conduction, n_interior, indptr, indices, data, v, factor, x_low, lower,
                        upper, passes, cell, column):
    """:func:`face_increments` and :func:`iterative_zalesak` on its faces in one: ``(x, passes_run,
    weights_min, limited_faces, taken_boundary, flux_boundary)``, the least weight and the number of faces
    with weight < 1 - 1e-12, and the weights and fluxes of the one-sided faces (the conduction faces from
    ``n_interior`` on, then the advection's), bit for bit as those two and the arrays of their results.

    The faces are not formed: the first pass's sums are made from the conduction fluxes and the advection
    operator as they come, and its steps alike (the same products again), which list the faces with
    something left for the passes after it (a few thousand of ~500k at 9,915 spheres), so no array of
    all faces is written. A face with zero increments takes the steps of the others (its sums, its
    increments: exact zeros; its weight the smaller ``r_minus`` of its cells, as they give it).
    ``cell`` (M, 8) and ``column`` (M,) are work arrays (any values). ``passes`` >= 1."""
    n = x_low.shape[0]
    nc = faces_a.shape[0]
    n_rows = indptr.shape[0] - 1
    start = indptr[0]
    stop_entry = indptr[n_rows]
    cell[:, :] = 0.0
    for k in range(nc):  # the first pass's sums: the conduction faces, the advection's pairs, its one-sided faces
        a, b, flux = faces_a[k], faces_b[k], conduction[k]
        _add_sums(cell, a, b, 1.0 - 0.0, factor[a] * flux, factor[b] * flux if b >= 0 else 0.0)
    column[:] = 0.0
    pairs = 0
    for i in range(n_rows):
        for k in range(indptr[i], indptr[i + 1]):
            j = indices[k]
            column[j] += data[k]
            if j != i:
                flux = -data[k] * v[j]
                _add_sums(cell, j, i, 1.0 - 0.0, factor[j] * flux, factor[i] * flux)
                pairs += 1
    n_one = 0
    if n_rows > 0:
        for j in range(n):
            if column[j] != 0.0:
                flux = column[j] * v[j]
                _add_sums(cell, j, -1, 1.0 - 0.0, factor[j] * flux, 0.0)
                n_one += 1
    x = x_low.copy()
    for i in range(n):
        _factors(cell, i, x[i], lower[i], upper[i])
    n_held = nc - n_interior
    flux_boundary = np.empty(n_held + n_one)
    flux_boundary[:n_held] = conduction[n_interior:]
    nf = nc + pairs + n_one
    ints = np.empty((3, nf), np.int32)  # the faces with something left after the first pass (pages touched: these)
    floats = np.empty((3, nf))
    all_full = True
    largest = 0.0
    listed = 0
    row = 0
    one = n_held
    for g in range(nc + (stop_entry - start) + (n if n_rows > 0 else 0)):  # the first pass's steps
        if g < nc:
            a, b, flux = faces_a[g], faces_b[g], conduction[g]
            da = factor[a] * flux
            db = factor[b] * flux if b >= 0 else 0.0
            tag = g - n_interior if g >= n_interior else -1
        elif g < nc + (stop_entry - start):
            k = start + g - nc
            while k >= indptr[row + 1]:
                row += 1
            j = indices[k]
            if j == row:
                continue
            flux = -data[k] * v[j]
            a, b, da, db, tag = j, row, factor[j] * flux, factor[row] * flux, -1
        else:
            j = g - nc - (stop_entry - start)
            if column[j] == 0.0:
                continue
            flux = column[j] * v[j]
            a, b, da, db, tag = j, -1, factor[j] * flux, 0.0, one
            flux_boundary[one] = flux
            one += 1
        side_a = cell[a, R_PLUS] if -((1.0 - 0.0) * da) > 0 else cell[a, R_MINUS]
        side_b = 1.0
        if b >= 0:
            side_b = cell[b, R_PLUS] if (1.0 - 0.0) * db > 0 else cell[b, R_MINUS]
        alpha = min(side_a, side_b)
        s = alpha * (1.0 - 0.0)
        cell[a, OUT_A] += s * da
        if b >= 0:
            cell[b, IN_B] += s * db
        t = 0.0 + s
        if t != 1.0:
            _add_sums(cell, a, b, 1.0 - t, da, db)
            ints[0, listed], ints[1, listed], ints[2, listed] = a, b, tag
            floats[0, listed], floats[1, listed], floats[2, listed] = da, db, t
            listed += 1
        if alpha < 1.0:
            all_full = False
        largest = max(largest, s)
    stop = all_full or largest < 1e-3 or passes == 1
    run, listed = zalesak_passes(ints, floats, listed, cell, x, lower, upper, passes, 1, stop)
    weights_min = 1.0 if listed < nf or nf == 0 else np.inf  # a face no longer listed has taken all
    limited = 0
    taken_boundary = np.ones(n_held + n_one)
    for m in range(listed):
        t = floats[2, m]
        if t < weights_min or t != t:  # (NaN: as numpy's min)
            weights_min = t
        if t < 1.0 - 1e-12:
            limited += 1
        if ints[2, m] >= 0:
            taken_boundary[ints[2, m]] = t
    return x, run, weights_min, limited, taken_boundary, flux_boundary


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
def vertex_bounds_of_both(cells, x, y, n_nodes, held_cells, held):
    """``(lower, upper)`` (M,): the least and largest of ``x`` and ``y`` over the cells sharing a node with
    each cell and of ``held`` at its held faces (``held_cells``): :func:`vertex_bounds` of each field with
    the held values, then the smaller lower and the larger upper bound, in one pass (min and max are
    exact: the same values for finite fields)."""
    m, k = cells.shape
    node_low = np.full(n_nodes, np.inf)
    node_high = np.full(n_nodes, -np.inf)
    for c in range(m):
        lo = min(x[c], y[c])
        hi = max(x[c], y[c])
        for j in range(k):
            v = cells[c, j]
            node_low[v] = min(node_low[v], lo)
            node_high[v] = max(node_high[v], hi)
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
    for f in range(held_cells.shape[0]):
        c = held_cells[f]
        lower[c] = min(lower[c], held[f])
        upper[c] = max(upper[c], held[f])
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
