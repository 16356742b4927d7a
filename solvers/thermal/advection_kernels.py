"""Compiled (numba) passes of the upwind advection's per-step arrays: the capacity inflow
(:func:`solvers.thermal.properties.capacity_inflow`), the values of the upwind advection matrix in the
order of :class:`~solvers.thermal.advection_operator.AdvectionPattern` (``_upwind_values``), their
sum into the pattern's places (``AdvectionPattern.matrix``) and the geometry lag
(:func:`solvers.thermal.finite_volume_operator.geometry_lag`).

The same arithmetic as the array forms they replace, in the same order of summation (``bincount`` and
``np.add.at`` add their terms one by one in the order of the input), so the results are equal bit
for bit (tests/solvers/thermal/test_advection_kernels.py); one pass each, without the gathered index
arrays and the temporaries of the vectorised forms (at a DEM step of the 2,273-sphere benchmark the
heat step formed them at every step).
"""

from __future__ import annotations

import numpy as np
from numba import njit


@njit(cache=True, error_model="numpy", inline="always")
def _add_upwind(a, b, mdot, cp, gain, loss):
    """|mdot| c_p,u gained by the downwind cell of a channel from a to b, lost by the upwind one."""
    if mdot >= 0:
        up, down = a, b
    else:
        up, down = b, a
    g = np.abs(mdot) * cp[up]
    gain[down] += g
    loss[up] += g


@njit(cache=True, error_model="numpy")
def capacity_inflow_kernel(n_cells, cp, face_cells, channel_face, channel, fluid_cells, contact_vp, contact,
                           boundary_cell, boundary, pairs, with_boundary):
    """:func:`solvers.thermal.properties.capacity_inflow`: ``pairs`` whether any channel flux is given
    (``channel`` empty for none: then ``channel_face`` is not read), ``with_boundary`` the boundary's."""
    d = np.zeros(n_cells)
    if pairs:
        gain = np.zeros(n_cells)
        loss = np.zeros(n_cells)
        for k in range(channel.shape[0]):  # the face channels, then the contact channels
            f = channel_face[k]
            _add_upwind(face_cells[f, 0], face_cells[f, 1], channel[k], cp, gain, loss)
        for k in range(contact.shape[0]):
            _add_upwind(fluid_cells[contact_vp[k, 0]], fluid_cells[contact_vp[k, 1]], contact[k], cp, gain, loss)
        for i in range(n_cells):
            d[i] += gain[i] - loss[i]
    if with_boundary:
        out = np.zeros(n_cells)
        for j in range(boundary.shape[0]):
            c = boundary_cell[j]
            out[c] += boundary[j] * cp[c]
        for i in range(n_cells):
            d[i] -= out[i]
    return d


@njit(cache=True, error_model="numpy")
def upwind_values_kernel(cell_a, cell_b, n_face, channel, contact, cp, boundary_cell, boundary, held, source,
                         with_boundary, inflow):
    """The values of one phase in the order of ``AdvectionPattern`` ((a, a), (a, b), (b, b), (b, a) per
    channel block, then the boundary faces' diagonal), the enthalpy of its inflow through held
    boundary faces added to ``source`` (as ``advection_operator._upwind_values``). ``inflow``: zeros
    (M,) that receive the phase's capacity inflow from the same products (:func:`capacity_inflow_kernel`'s
    sums, in its order: the given fluxes' channels, then the boundary faces), or empty for none."""
    n = cell_a.shape[0]
    g_b = boundary_cell.shape[0]
    values = np.zeros(4 * n + g_b)
    with_inflow = inflow.shape[0] > 0
    gain = np.zeros(inflow.shape[0])
    loss = np.zeros(inflow.shape[0])
    for k in range(n):
        if k < n_face:
            given = channel.shape[0] > 0
            mdot = channel[k] if given else 0.0
        else:
            given = contact.shape[0] > 0
            mdot = contact[k - n_face] if given else 0.0
        if mdot >= 0:  # from a to b: b is downwind
            g = np.abs(mdot) * cp[cell_a[k]]
            values[k] = 0.0
            values[n + k] = 0.0
            values[2 * n + k] = g
            values[3 * n + k] = -g
            if with_inflow and given:
                gain[cell_b[k]] += g
                loss[cell_a[k]] += g
        else:
            g = np.abs(mdot) * cp[cell_b[k]]
            values[k] = g
            values[n + k] = -g
            values[2 * n + k] = 0.0
            values[3 * n + k] = 0.0
            if with_inflow and given:
                gain[cell_a[k]] += g
                loss[cell_b[k]] += g
    if with_inflow and (channel.shape[0] > 0 or contact.shape[0] > 0):
        for i in range(inflow.shape[0]):
            inflow[i] += gain[i] - loss[i]
    if with_boundary:
        out = np.zeros(inflow.shape[0])
        for j in range(g_b):
            q = boundary[j]
            if with_inflow:
                out[boundary_cell[j]] += q * cp[boundary_cell[j]]
            if q < 0 and np.isfinite(held[j]):
                c = boundary_cell[j]
                gb = -q * cp[c]
                values[4 * n + j] = gb
                source[c] += gb * held[j]
        for i in range(inflow.shape[0]):
            inflow[i] -= out[i]
    return values


@njit(cache=True, error_model="numpy")
def upwind_data_kernel(cell_a, cell_b, n_face, channel, contact, cp, boundary_cell, boundary, held, source,
                       with_boundary, inflow, position, n_places):
    """``sum_into_places_kernel(position, upwind_values_kernel(...), n_places)`` in one kernel: the matrix's
    values summed into its places without the (4 K + G,) values between (the source and ``inflow`` as
    :func:`upwind_values_kernel` gives them). Each place takes its values in the order of the values
    array, block by block, as the sum does (a channel's other direction adds an exact zero, of either sign:
    a place starts at +0 and a sum of nonzero values is never -0, so that changes nothing either)."""
    n = cell_a.shape[0]
    g_b = boundary_cell.shape[0]
    backward = np.empty(n)  # |mdot| c_p,u of each channel from b to a (a downwind), else 0
    forward = np.empty(n)  # |mdot| c_p,u of each channel from a to b (b downwind), else 0
    with_inflow = inflow.shape[0] > 0
    gain = np.zeros(inflow.shape[0])
    loss = np.zeros(inflow.shape[0])
    for k in range(n):
        if k < n_face:
            given = channel.shape[0] > 0
            mdot = channel[k] if given else 0.0
        else:
            given = contact.shape[0] > 0
            mdot = contact[k - n_face] if given else 0.0
        if mdot >= 0:
            gk = np.abs(mdot) * cp[cell_a[k]]
            forward[k], backward[k] = gk, 0.0
            if with_inflow and given:
                gain[cell_b[k]] += gk
                loss[cell_a[k]] += gk
        else:
            gk = np.abs(mdot) * cp[cell_b[k]]
            forward[k], backward[k] = 0.0, gk
            if with_inflow and given:
                gain[cell_a[k]] += gk
                loss[cell_b[k]] += gk
    if with_inflow and (channel.shape[0] > 0 or contact.shape[0] > 0):
        for i in range(inflow.shape[0]):
            inflow[i] += gain[i] - loss[i]
    boundary_values = np.zeros(g_b)
    if with_boundary:
        out = np.zeros(inflow.shape[0])
        for j in range(g_b):
            q = boundary[j]
            if with_inflow:
                out[boundary_cell[j]] += q * cp[boundary_cell[j]]
            if q < 0 and np.isfinite(held[j]):
                c = boundary_cell[j]
                gb = -q * cp[c]
                boundary_values[j] = gb
                source[c] += gb * held[j]
        for i in range(inflow.shape[0]):
            inflow[i] -= out[i]
    data = np.zeros(n_places)
    for k in range(n):  # (a, a)
        data[position[k]] += backward[k]
    for k in range(n):  # (a, b)
        data[position[n + k]] += -backward[k]
    for k in range(n):  # (b, b)
        data[position[2 * n + k]] += forward[k]
    for k in range(n):  # (b, a)
        data[position[3 * n + k]] += -forward[k]
    for j in range(g_b):
        data[position[4 * n + j]] += boundary_values[j]
    return data


@njit(cache=True, error_model="numpy")
def sum_into_places_kernel(position, values, n_places):
    """``np.bincount(position, values, n_places)`` for ``position`` within ``[0, n_places)``: each value added
    to its place one by one in the order of the values, as bincount adds them (~2x faster: no pass for
    the largest position, no conversion of the index array)."""
    out = np.zeros(n_places)
    for i in range(position.shape[0]):
        out[position[i]] += values[i]
    return out


def same_values(a, b) -> bool:
    """``np.array_equal(a, b)`` of two float arrays (False where either holds NaN), stopping at the first
    difference: a received field that changed (the fluxes, at every step) costs no full comparison."""
    a, b = np.asarray(a, dtype=np.float64), np.asarray(b, dtype=np.float64)
    return a.shape == b.shape and _same_values_kernel(a.ravel(), b.ravel())


@njit(cache=True)
def _same_values_kernel(a, b):
    for i in range(a.shape[0]):
        if not a[i] == b[i]:
            return False
    return True


@njit(cache=True, error_model="numpy")
def geometry_lag_kernel(nodes, reference_nodes, cells, heights):
    """:func:`solvers.thermal.finite_volume_operator.geometry_lag`: a degenerate reference cell (h = 0)
    gives the largest float when moved, inf when not (0 / 0; both far past any tolerance)."""
    n = nodes.shape[0]
    shift = np.empty(n)
    for i in range(n):
        dx = nodes[i, 0] - reference_nodes[i, 0]
        dy = nodes[i, 1] - reference_nodes[i, 1]
        dz = nodes[i, 2] - reference_nodes[i, 2]
        shift[i] = np.sqrt(dx * dx + dy * dy + dz * dz)
    out = -np.inf
    for c in range(cells.shape[0]):
        s = shift[cells[c, 0]]
        for k in range(1, cells.shape[1]):
            s = max(s, shift[cells[c, k]])
        r = s / heights[c]
        if np.isnan(r):  # 0 / 0
            r = np.inf
        elif r == np.inf:  # as np.nan_to_num(nan=inf) reads it: the largest float
            r = np.finfo(np.float64).max
        if r > out:
            out = r
    return out
