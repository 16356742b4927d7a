"""A monotone non-orthogonal correction: flux-corrected transport (Boris & Book 1973; Zalesak 1979;
implicit form after Kuzmin & Möller) between the corrected step and a two-point backward-Euler step.

The linear correction of :mod:`solvers.thermal.finite_volume_operator` adds a face flux
:math:`Q^c_f = (H T + h)_f` with a wide stencil; its matrix has positive off-diagonals, so an
implicit step is no M-matrix and creates new extrema at high conductivity contrast (measured on a
packing mesh with solid 420 and water 6 W/(m K): 216 K from 333.16 K cooled towards 293.16 K).

A step of any scheme with the corrected operator gives the high-order :math:`x^H`; a backward-Euler
step with the two-point flux alone gives the low-order :math:`x^L` (an M-matrix: it obeys the
discrete maximum principle at any step, and has no ringing). Both are conservative, so their
difference is a divergence of face fluxes,

.. math:: x^H_i = x^L_i - \\frac{\\Delta t}{C_i} \\sum_{f \\ni i} \\pm F_f, \\qquad
          F_f = \\sum_k w_k Q^H_f(v_k) - Q^L_f(x^L)

(+ out of cell a, - into cell b; Dirichlet faces alike with the held value as the other side;
:math:`\\sum_k w_k Q^H(v_k)` the scheme's mean face flux over the step, e.g. :math:`Q^H(x^H)` for
backward Euler, the mean of :math:`Q^H(u^n)` and :math:`Q^H(x^H)` for Crank–Nicolson). The result
is :math:`x = x^L - \\frac{\\Delta t}{C} \\mathrm{div}(\\alpha F)` with Zalesak's face weights
:math:`\\alpha_f \\in [0, 1]`: the increments into and out of each cell are scaled so that
:math:`x_i` stays between the least and the largest :math:`x^L` (or :math:`u^n`) of the cells
sharing a node with it and its held faces. Thus :math:`\\alpha = 1` (smooth fields, nothing to limit) gives :math:`x^H`
exactly; the result never leaves the low-order solution's local range, so there are no new extrema
at any conductivity contrast and step (with every implicit scheme: the ringing of Crank–Nicolson
and of TR-BDF2's trapezoidal stage in the stiff small cells is cut too); and energy is conserved
exactly (each face's :math:`\\alpha_f F_f` leaves one cell and enters the other). With advection
the upwind term is in both steps and its share of :math:`x^H - x^L`, :math:`A (\\sum_k w_k v_k - x^L)`,
is limited with the conduction's as face fluxes of its own (:func:`advection_face_fluxes`: each
channel's enthalpy from its upwind cell to its downwind one, and what the operator takes out of a cell
alone): added unlimited, it carried the corrected step's ringing at a held end, ~1e-6 K through the
whole bar, into pores at the field's maximum (the §4 bar held at 333.16 K rose to 372.16 + 2.1e-5 K
in 2 ms). The explicit
scheme is limited against the explicit two-point step (monotone within its Fourier limit).
"""

from __future__ import annotations

import copy

import numpy as np

from solvers.thermal.kept_pattern import as_csr
from solvers.thermal.limiter_kernels import (face_increments, iterative_zalesak, limited_combination, vertex_bounds,
                                             vertex_bounds_of_both)
from solvers.thermal.repair_kernels import repair_bounds, repair_must_fail

#: passes of iterative limiting (Schär & Smolarkiewicz 1996): the face fluxes of a cell largely
#: cancel, so one Zalesak pass (which bounds the sums of the incoming and of the outgoing
#: increments separately) takes only a fraction of them; each further pass applies part of the rest
PASSES = 20
#: a repaired value may pass its bound by this fraction of the largest bound (the round-off of the
#: transfers, ~1e-16 relative each; 1e-12 of 300 K is 3e-10 K, inside the 1e-9 K of the tests)
BOUND_SLACK = 1e-12
#: the round-off of a repaired value, in units of its spacing per round: each round changes a cell by at
#: most 8 transfers (4 faces, both ways), each rounded to half a spacing; twice that (the certainty test
#: of :func:`~solvers.thermal.repair_kernels.repair_must_fail` errs only towards running the repair)
REPAIR_ROUNDOFF = 8.0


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


def iterative_zalesak_arrays(cells_a, cells_b, d_a, d_b, x, lower, upper, passes):
    """The array form of :func:`solvers.thermal.limiter_kernels.iterative_zalesak` (the reference of
    its test): ``(x, taken, passes_run)``, up to ``passes`` applications of :func:`zalesak_weights` to what
    the last one left."""
    n = len(x)
    inner = cells_b >= 0
    taken = np.zeros(len(d_a))
    run = 0
    for _ in range(passes):  # iterative limiting: each pass applies what the last one left
        run += 1
        remaining = 1.0 - taken
        alpha = zalesak_weights((remaining * d_a, remaining * d_b), cells_a, cells_b, x, lower, upper, n)
        step = alpha * remaining
        x = x - np.bincount(cells_a, step * d_a, n) + np.bincount(cells_b[inner], (step * d_b)[inner], n)
        taken = taken + step
        if np.all(alpha >= 1.0) or float(step.max(initial=0.0)) < 1e-3:
            break
    return x, taken, run


def advection_face_fluxes(matrix, v):
    r"""The product ``matrix @ v`` of an advection operator as face fluxes for :func:`iterative_zalesak`:
    ``(cells_a, cells_b, flux)`` with :math:`(A v)_i = \sum_{f: a_f = i} F_f - \sum_{f: b_f = i} F_f`.

    Each off-diagonal entry :math:`A_{ij}` is a pair face from j to i carrying :math:`F = -A_{ij} v_j`
    (an upwind channel: the enthalpy :math:`|\dot m| c_p v_u` out of its upwind cell into its downwind
    one, conservative); what is left of each column, :math:`\sum_i A_{ij} v_j`, is a one-sided face of
    cell j (``cells_b`` -1): in the flux form the enthalpy leaving through boundary faces, in the
    temperature form also the capacity inflow :math:`-d_j v_j`. Stored zeros are faces too, and the pair
    faces come in the order of the matrix's entries, the one-sided ones by column
    (:func:`~solvers.thermal.limiter_kernels.face_increments`, which forms them)."""
    m = _csr(matrix)
    empty = np.zeros(0, dtype=np.int64)
    cells_a, cells_b, flux, _, _ = face_increments(empty, empty, np.zeros(0), m.indptr, m.indices, m.data,
                                                   np.asarray(v, dtype=np.float64), np.ones(m.shape[1]))
    return cells_a, cells_b, flux


def _csr(matrix):
    """``matrix`` as CSR (itself when it is one: no copy) with float64 values."""
    m = as_csr(matrix)
    return m if m.dtype == np.float64 else m.astype(np.float64)


#: the CSR arrays of no advection operator, for :func:`face_increments`
_NO_ROWS = (np.zeros(1, dtype=np.int64), np.zeros(0, dtype=np.int64), np.zeros(0))


class CorrectionLimiter:
    """The monotone combination of a high- and a low-order stage solution (see the module docstring)
    over :class:`~solvers.thermal.finite_volume_operator.ConductionParts` with the correction."""

    def __init__(self, parts, advection=None, passes: int = PASSES, cells=None, n_nodes: int = 0, method: str = "repair"):
        self.parts = parts
        self.method = method  #: "repair" (the high-order step, repaired where it leaves its bounds) or "fct"
        self.repair_failures = 0  #: steps where the repair left a violation and flux-corrected transport was used
        self.passes = int(passes)
        self.cells = None if cells is None else np.ascontiguousarray(cells)  #: (M, 4) node indices, for the bounds
        self.n_nodes = int(n_nodes)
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
        self.faces_a = np.concatenate([self.cell_a, self.cell_d])  #: interior then Dirichlet faces: their cell a
        self.faces_b = np.concatenate([self.cell_b, np.full(len(self.cell_d), -1)])  #: cell b, -1 for a Dirichlet face
        self.weights_min = 1.0  #: smallest face weight of the last combination (1: nothing limited)
        self.limited_faces = 0  #: faces with weight < 1 in the last combination
        #: the work arrays of limited_combination by number of cells (one dict for this limiter and the copies
        #: with_advection makes of it, at every step)
        self._work_arrays = {}
        self.passes_run = 0  #: the limiter passes of the last flux-corrected combination
        #: the last combination's heat out of the specimen through its one-sided faces [W], (conduction
        #: through the held faces, advection's boundary share): :math:`\sum \alpha_f F_f` over them; None
        #: after a repair (it moves heat through interior faces only)
        self.boundary_out = None

    def with_advection(self, advection):
        """This limiter (same parts and faces) with another upwind advection matrix (or None)."""
        other = copy.copy(self)
        other.advection = advection
        return other

    def low_order_matrix(self):
        """K, s of the two-point flux (plus advection): the low-order, M-matrix operator."""
        k_mat, s = self.parts.plain
        if self.advection is not None:
            k_mat = (k_mat + self.advection[0]).tocsr()
            s = s + self.advection[1]
        return k_mat, s

    def face_fluxes(self, v, corrected: bool):
        """Conduction fluxes at the temperature ``v``: interior (F,) from a to b and Dirichlet faces (D,)
        out of their cells [W]; the corrected (high-order) or the two-point (low-order) ones."""
        p = self.parts
        f_int = p.conductance * (p.div @ v)
        f_bnd = p.boundary_conductance * (p.select @ v - p.held)
        if corrected and p.correction_int is not None:  # without the correction: the TVD step alone is limited
            h_i, c_i = p.correction_int
            h_b, c_b = p.correction_bnd
            f_int = f_int + h_i @ v + c_i
            f_bnd = f_bnd + h_b @ v + c_b
        return np.concatenate([f_int, f_bnd])

    def combine(self, x_high, x_low, factor, high_states, low_states, x_old=None, extra_flux=None):
        """``x`` between ``x_low`` and ``x_high``: :math:`x = x^L - \\mathrm{factor}\\, \\mathrm{div}(\\alpha F)`.

        ``factor`` (M,) = :math:`\\Delta t / C` [K/J]. A step writes
        :math:`C (x - u^n)/\\Delta t = s - \\mathrm{div} \\sum_k w_k Q(v_k)`: ``high_states`` and
        ``low_states`` are its ``[(w_k, v_k)]`` (backward Euler ``[(1, x)]``, Crank–Nicolson
        ``[(1/2, u^n), (1/2, x)]``, TR-BDF2 its three states), so that
        :math:`F = \\sum_k w_k Q^H(v_k) - \\sum_k w'_k Q^L(v'_k)` and :math:`\\alpha = 1` gives ``x_high``."""
        if x_old is not None and self.cells is not None:  # also the range of the step's start: both in one pass
            lower, upper = vertex_bounds_of_both(self.cells, x_low, x_old, self.n_nodes, self.cell_d, self.parts.held)
        else:
            lower, upper = self.local_bounds(x_low)
            if x_old is not None:  # also allow the range of the step's start (within the global range, too)
                lower_old, upper_old = self.local_bounds(x_old)
                lower, upper = np.minimum(lower, lower_old), np.maximum(upper, upper_old)
        if self.method == "repair":  # needs no face fluxes: they are formed only if it fails
            slack = BOUND_SLACK * max(float(np.abs(upper).max(initial=0.0)), 1.0)
            weight = 1.0 / factor
            # not run where it is certain to fail (a violation whose neighbours have too little room, e.g. a
            # cell at the field's maximum overshooting by round-off of the corrected solve): the same result
            margin = REPAIR_ROUNDOFF * self.passes * float(np.spacing(max(float(np.abs(x_high).max(initial=0.0)),
                                                                       float(np.abs(upper).max(initial=0.0)), 1.0)))
            if not repair_must_fail(x_high, weight, lower, upper, self.cell_a, self.cell_b, slack, margin):
                x, transfers = repair_bounds(x_high, weight, lower, upper, self.cell_a, self.cell_b, self.passes)
                if np.all((x <= upper + slack) & (x >= lower - slack)):
                    self.limited_faces, self.weights_min, self.boundary_out = transfers, 1.0, None
                    return x
            self.repair_failures += 1  # a violation whose neighbours had no room: flux-corrected transport
        flux = sum(w * self.face_fluxes(v, True) for w, v in high_states)
        flux = flux - sum(w * self.face_fluxes(v, False) for w, v in low_states)
        if extra_flux is not None:  # a deferred correction's interior face fluxes (a to b), in the high-order step only
            flux[: len(extra_flux)] += extra_flux
        factor = np.asarray(factor, dtype=np.float64)
        if self.advection is not None:  # the advection's share of x^H - x^L, limited with the conduction's
            difference = sum(w * v for w, v in high_states) - sum(w * v for w, v in low_states)
            m = _csr(self.advection[0])
            rows = (m.indptr, m.indices, m.data)
        else:
            rows, difference = _NO_ROWS, factor
        # the conduction faces, then the advection's (advection_face_fluxes), their increments and weights
        n_held = len(self.cell_d)
        if self.passes < 1:  # no pass: x_low, every weight 0
            cells_a, cells_b, flux, d_a, d_b = face_increments(self.faces_a, self.faces_b, flux, *rows, difference, factor)
            x, taken, self.passes_run = iterative_zalesak(cells_a, cells_b, d_a, d_b, x_low, lower, upper, self.passes)
            self.weights_min = float(taken.min()) if len(taken) else 1.0
            self.limited_faces = int(np.count_nonzero(taken < 1.0 - 1e-12))
            held = np.r_[len(self.cell_a):len(self.faces_a), len(self.faces_a) + np.flatnonzero(cells_b[len(self.faces_a):] < 0)]
            taken_b, flux_b = taken[held], flux[held]
        else:
            x, self.passes_run, weights_min, limited, taken_b, flux_b = limited_combination(
                self.faces_a, self.faces_b, flux, len(self.cell_a), *rows, difference, factor, x_low, lower, upper,
                self.passes, *self._work(len(x_low)))
            self.weights_min, self.limited_faces = float(weights_min), int(limited)
        # the heat x takes through the boundary beyond x_low's: each one-sided face's alpha F leaves the specimen
        # (the pairs cancel), so C x - C x_low sums to -dt times these
        limited_flux = taken_b * flux_b
        self.boundary_out = (float(limited_flux[:n_held].sum()), float(limited_flux[n_held:].sum()))
        return x

    def _work(self, n: int):
        """The work arrays of :func:`~solvers.thermal.limiter_kernels.limited_combination` for ``n`` cells,
        kept between steps (formed anew, their pages are faulted in at every step: ~5 MB at 9,915 spheres)."""
        work = self._work_arrays.get(n)
        if work is None:
            self._work_arrays.clear()
            work = self._work_arrays[n] = (np.zeros((n, 8)), np.zeros(n))
        return work

    def local_bounds(self, x):
        """Least and largest value (M,) of x over each cell's vertex neighbourhood (every cell that
        shares a node with it: the reach of the correction's least-squares stencil, so that a linear
        field lies within its bounds on skewed tetrahedra too) and its held faces [K]."""
        if self.cells is None:  # no node lists: the face neighbours
            lower, upper = x.copy(), x.copy()
            a, b = self.cell_a, self.cell_b
            np.minimum.at(lower, a, x[b])
            np.minimum.at(lower, b, x[a])
            np.maximum.at(upper, a, x[b])
            np.maximum.at(upper, b, x[a])
        else:
            lower, upper = vertex_bounds(self.cells, x, self.n_nodes)
        np.minimum.at(lower, self.cell_d, self.parts.held)
        np.maximum.at(upper, self.cell_d, self.parts.held)
        return lower, upper
