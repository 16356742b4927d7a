"""A monotone non-orthogonal correction: flux-corrected transport (Boris & Book 1973; Zalesak 1979;
implicit form after Kuzmin & Möller) between the two-point flux and the corrected one.

The linear correction of :mod:`solvers.thermal.finite_volume_operator` adds a face flux
:math:`Q^c_f = (H T + h)_f` with a wide stencil; its matrix has positive off-diagonals, so an
implicit step is no M-matrix and creates new extrema at high conductivity contrast (measured on a
packing mesh with solid 420 and water 6 W/(m K): 216 K from 333.16 K cooled towards 293.16 K).

Each implicit stage :math:`a C x + k (K x - s) = r` is solved twice with the same right-hand side:
the high-order :math:`x^H` (two-point flux plus correction) and the low-order :math:`x^L`
(two-point flux only: an M-matrix, so :math:`x^L` obeys the discrete maximum principle under
backward Euler). Subtracting the two equations,

.. math:: x^H_i = x^L_i - \\frac{k}{a C_i} \\sum_{f \\ni i} \\pm F_f, \\qquad
          F_f = G_f\\,[(x^H_a - x^H_b) - (x^L_a - x^L_b)] + Q^c_f(x^H)

(+ out of cell a, - into cell b; Dirichlet faces alike with the held value as the other side).
The result is :math:`x = x^L - \\frac{k}{a C} \\mathrm{div}(\\alpha F)` with Zalesak's face
weights :math:`\\alpha_f \\in [0, 1]`: the increments into and out of each cell are scaled so that
:math:`x_i` stays between the least and the largest :math:`x^L` of the cell, its face neighbours and
its held faces. Thus :math:`\\alpha = 1` (smooth fields, nothing to limit) gives :math:`x^H`
exactly, the result never leaves the low-order solution's local range (no new extrema, at any
conductivity contrast and step under backward Euler), and energy is conserved exactly (each face's
:math:`\\alpha_f F_f` leaves one cell and enters the other). With advection the upwind term is in
both solves and its share of :math:`x^H - x^L` is added unlimited (the bounds are then not
guaranteed where the correction changes the advected temperature).
"""

from __future__ import annotations

import numpy as np


def zalesak_weights(increment_out_a, cells_a, cells_b, low, lower, upper, n_cells):
    """Zalesak's limiter weights (F,) in [0, 1] for pairwise increments.

    Face f adds ``-d_a[f]`` to cell ``cells_a[f]`` and ``+d_b[f]`` to ``cells_b[f]`` (``cells_b < 0``:
    a boundary face, one side only), with ``increment_out_a = (d_a, d_b)`` [K]. Each cell's sum of
    positive increments is scaled to at most ``upper - low``, of negative ones to at least
    ``lower - low``; a face takes the smaller factor of its two sides.
    """
    d_a, d_b = increment_out_a
    inner = cells_b >= 0
    gain_a, loss_a = np.maximum(-d_a, 0.0), np.minimum(-d_a, 0.0)
    gain_b, loss_b = np.maximum(d_b, 0.0), np.minimum(d_b, 0.0)
    p_plus = np.bincount(cells_a, gain_a, n_cells) + np.bincount(cells_b[inner], gain_b[inner], n_cells)
    p_minus = np.bincount(cells_a, loss_a, n_cells) + np.bincount(cells_b[inner], loss_b[inner], n_cells)
    room_up = np.maximum(upper - low, 0.0)
    room_down = np.minimum(lower - low, 0.0)
    with np.errstate(divide="ignore", invalid="ignore"):
        r_plus = np.where(p_plus > 0, np.minimum(1.0, room_up / p_plus), 1.0)
        r_minus = np.where(p_minus < 0, np.minimum(1.0, room_down / p_minus), 1.0)
    # the factor of each side: r_plus where it gains, r_minus where it loses
    side_a = np.where(-d_a > 0, r_plus[cells_a], r_minus[cells_a])
    cb = np.where(inner, cells_b, 0)
    side_b = np.where(inner, np.where(d_b > 0, r_plus[cb], r_minus[cb]), 1.0)
    return np.minimum(side_a, side_b)


class CorrectionLimiter:
    """The monotone combination of a high- and a low-order stage solution (see the module docstring)
    over :class:`~solvers.thermal.finite_volume_operator.ConductionParts` with the correction."""

    def __init__(self, parts, advection=None):
        self.parts = parts
        self.advection = advection  #: the upwind advection matrix (M, M) or None
        div = parts.div.tocsr()
        # the two cells of each interior face: +1 at a, -1 at b
        coo = div.tocoo()
        nf = div.shape[0]
        self.cell_a = np.empty(nf, dtype=np.int64)
        self.cell_b = np.empty(nf, dtype=np.int64)
        self.cell_a[coo.row[coo.data > 0]] = coo.col[coo.data > 0]
        self.cell_b[coo.row[coo.data < 0]] = coo.col[coo.data < 0]
        self.cell_d = parts.select.tocoo().col[np.argsort(parts.select.tocoo().row)]
        self.weights_min = 1.0  #: smallest face weight of the last combination (1: nothing limited)
        self.limited_faces = 0  #: faces with weight < 1 in the last combination

    def low_order_matrix(self):
        """K, s of the two-point flux (plus advection): the low-order, M-matrix operator."""
        k_mat, s = self.parts.two_point_matrix(self.parts.conductance, self.parts.boundary_conductance)
        if self.advection is not None:
            k_mat = (k_mat + self.advection[0]).tocsr()
            s = s + self.advection[1]
        return k_mat, s

    def combine(self, x_high, x_low, factor, base_high=None, base_low=None):
        """``x`` between ``x_low`` and ``x_high``: :math:`x = x^L - \\mathrm{factor}\\, \\mathrm{div}(\\alpha F)`.

        ``factor`` (M,) = k / (a C) [K/J]; the fluxes are those of the stage equations, evaluated at
        ``base_high`` / ``base_low`` (default ``x_high`` / ``x_low``; the explicit scheme evaluates
        both at u^n)."""
        p = self.parts
        bh = x_high if base_high is None else base_high
        bl = x_low if base_low is None else base_low
        h_i, c_i = p.correction_int
        h_b, c_b = p.correction_bnd
        f_int = p.conductance * (p.div @ (bh - bl)) + h_i @ bh + c_i
        f_bnd = p.boundary_conductance * (p.select @ (bh - bl)) + h_b @ bh + c_b
        cells_a = np.concatenate([self.cell_a, self.cell_d])
        cells_b = np.concatenate([self.cell_b, np.full(len(self.cell_d), -1)])
        flux = np.concatenate([f_int, f_bnd])
        d_a = factor[cells_a] * flux
        d_b = np.where(cells_b >= 0, factor[np.maximum(cells_b, 0)] * flux, 0.0)
        base = x_low.copy()
        if self.advection is not None:
            base = base - factor * (self.advection[0] @ (bh - bl))
        lower, upper = self.local_bounds(x_low)
        alpha = zalesak_weights((d_a, d_b), cells_a, cells_b, base, lower, upper, len(x_low))
        self.weights_min = float(alpha.min()) if len(alpha) else 1.0
        self.limited_faces = int(np.count_nonzero(alpha < 1.0))
        n = len(x_low)
        inner = cells_b >= 0
        change = -np.bincount(cells_a, alpha * d_a, n) + np.bincount(cells_b[inner], (alpha * d_b)[inner], n)
        return base + change

    def local_bounds(self, x):
        """Least and largest value (M,) of x over each cell, its face neighbours and its held faces [K]."""
        lower, upper = x.copy(), x.copy()
        a, b = self.cell_a, self.cell_b
        np.minimum.at(lower, a, x[b])
        np.minimum.at(lower, b, x[a])
        np.maximum.at(upper, a, x[b])
        np.maximum.at(upper, b, x[a])
        np.minimum.at(lower, self.cell_d, self.parts.held)
        np.maximum.at(upper, self.cell_d, self.parts.held)
        return lower, upper
