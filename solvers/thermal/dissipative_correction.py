"""Cell weights that keep the non-orthogonally corrected conduction operator dissipative.

The corrected finite-volume operator K of :mod:`solvers.thermal.finite_volume_operator` is not
symmetric; on meshes with slivers its symmetric part can be indefinite, and then
:math:`C\\,dT/dt = -K T` has growing modes (measured on the §3 bar at resolution 96, 91,676 cells:
an eigenvalue of :math:`C^{-1}K` at -8.9 1/s, localised on a few cells; the transient reached 1e7 K).

**The condition.** With the held values and the given fluxes zero (the homogeneous problem, which
decides stability), write :math:`D_f = T_a - T_b` for an interior face and :math:`D_j = T_c` for a
Dirichlet face of cell c. The heat leaving by conduction, weighted by the temperature, is

.. math:: E(T) = T^\\top K T = \\sum_f G_f D_f^2 + \\sum_f D_f Q^c_f, \\qquad
          Q^c_f = p_{a,f}\\cdot \\psi_a g_a + p_{b,f}\\cdot \\psi_b g_b

with the correction flux :math:`Q^c_f` of face f (:math:`p_{a,f} = -\\lambda_f A k\\,\\beta_a`, and
:math:`p_{b,f}` alike; a Dirichlet face has only its cell's term), the least-squares gradient
:math:`g_c = \\sum_{s \\in c} W_s D_s` of cell c (a linear combination of the differences across its
own faces, weights from :func:`~solvers.thermal.finite_volume_operator.least_squares_weights`) and a
weight :math:`\\psi_c \\in [0, 1]` per cell on the use of its gradient. Every term belongs to one
cell: splitting each interior :math:`G_f D_f^2` into shares :math:`(\\theta_{a,f} + \\theta_{b,f}) G_f D_f^2`
(:math:`\\theta_{a,f} + \\theta_{b,f} = 1`, any split) between its two cells,

.. math:: E(T) = \\sum_c D_c^\\top L_c D_c, \\qquad
          L_c = S_c + \\psi_c\\, \\mathrm{sym}(P_c^\\top W_c), \\qquad
          S_c = \\mathrm{diag}(\\theta_{c,f} G_f \\text{ or } g_j)

over the (at most four) faces of c, :math:`P_c`, :math:`W_c` (3 x 4) the columns :math:`p_{c,s}`,
:math:`W_s`. If every :math:`L_c \\succeq 0` then :math:`T^\\top K T \\ge 0` for every T: the symmetric
part of K is positive semi-definite, every eigenvalue of :math:`C^{-1} K` has a real part >= 0, and
backward Euler, Crank–Nicolson and TR-BDF2 contract the :math:`C`-norm
:math:`\\|T\\|_C^2 = T^\\top C T` of the homogeneous problem (e.g. backward Euler:
:math:`\\|x\\|_C^2 - x^\\top C u = -\\Delta t\\, x^\\top K x \\le 0`, so :math:`\\|x\\|_C \\le \\|u\\|_C`).

With :math:`N_c = S_c^{-1/2}\\,\\mathrm{sym}(P_c^\\top W_c)\\,S_c^{-1/2}` and
:math:`\\mu_c = \\max(0, -\\lambda_{min}(N_c))`, :math:`L_c = S_c^{1/2}(I + \\psi_c N_c)S_c^{1/2} \\succeq 0`
exactly when :math:`\\psi_c \\le 1/\\mu_c`; the largest such weight is taken,
:math:`\\psi_c = \\min(1, 1/\\mu_c)`. It is a sufficient condition (the split of :math:`G_f`, chosen by
:func:`dissipative_cell_weights`, and the independence of the cells' :math:`D_c` are conservative), checked per cell by a 4 x 4 symmetric
eigenvalue problem; where it holds with :math:`\\psi_c = 1` the correction is untouched (on the
Kuhn-split box of cubes and of 2:1 hexahedra every cell, so the verification and its second order are
kept; on 5:1 hexahedra most cells get 0.81-0.94). Unlike a limiter in
the step (OpenFOAM's "limited ψ" bounds the correction flux by ψ times the orthogonal one, a
nonlinear rule), it is in the matrix: the operator stays linear, conservative (each face flux
leaves one cell and enters the other) and exact for linear fields on every face whose two cells have :math:`\\psi = 1`. On the §3 bar's meshes
(solid 3.66, water 0.6 W/(m K)) 8% of the cells get :math:`\\psi < 1` at resolution 24 (28,484 cells)
and 19% at resolution 96 (min 0.27); their faces' fluxes move towards the two-point flux.
"""

from __future__ import annotations

import numpy as np
from numba import njit


def local_slots(cells, n_cells: int, *columns):
    """Arrange per-face entries by cell: ``cells`` (E,) the cell of each entry (at most 4 per cell),
    ``columns`` arrays (E, ...) each. Returns the arrays (M, 4, ...) (zero where a cell has fewer
    entries) and the mask (M, 4) of the filled slots."""
    (sorted_cells, slot, order), filled = _slot_places(cells, n_cells)
    out = []
    for col in columns:
        arr = np.zeros((n_cells, 4) + col.shape[1:], dtype=np.float64)
        arr[sorted_cells, slot] = col[order]
        out.append(arr)
    return out, filled


def _slot_places(cells, n_cells: int):
    """``(sorted_cells, slot, order)`` of :func:`local_slots` (entry ``order[i]`` goes to slot
    ``slot[i]`` of cell ``sorted_cells[i]``) and the mask (M, 4) of the filled slots."""
    order = np.argsort(cells, kind="stable")
    sorted_cells = cells[order]
    first = np.searchsorted(sorted_cells, np.arange(n_cells))
    slot = np.arange(len(cells)) - first[sorted_cells]
    if len(slot) and slot.max() >= 4:
        raise ValueError("a tetrahedron has at most 4 faces; got a cell with more face entries")
    filled = np.zeros((n_cells, 4), dtype=bool)
    filled[sorted_cells, slot] = True
    return (sorted_cells, slot, order), filled


def _energy_form(p, w):
    """:math:`\\mathrm{sym}(P_c^\\top W_c)` (M, 4, 4) from the slots (M, 4, 3) of ``p`` and ``w``."""
    q = np.einsum("csk,ctk->cst", p, w)  # energy D_s p_s . (W_t D_t)
    return 0.5 * (q + q.transpose(0, 2, 1))


def _scaled_form(sym, s, filled):
    """:math:`N_c` (M, 4, 4) of the module docstring from :func:`_energy_form` and the shares in slots."""
    s = np.where(filled, np.maximum(s, 1e-300), 1.0)  # an empty slot: an uncoupled unit entry (eigenvalue 1 of I + N)
    inv_sqrt = 1.0 / np.sqrt(s)
    return sym * inv_sqrt[:, :, None] * inv_sqrt[:, None, :]


def _condition_of(n_mat):
    """:math:`\\mu_c = \\max(0, -\\lambda_{min}(N_c))` (M,) of the forms ``n_mat`` (M, 4, 4); inf for a
    form that is not finite."""
    finite = np.all(np.isfinite(n_mat), axis=(1, 2))
    mu = np.full(len(n_mat), np.inf)  # a degenerate cell (no finite local form): no correction (psi = 0)
    mu[finite] = np.maximum(-np.linalg.eigvalsh(n_mat[finite])[:, 0], 0.0)
    return mu


def local_condition(n_cells: int, cells, gradient_weight, correction_weight, share):
    """:math:`\\mu_c` (M,) of the module docstring for the given split of the two-point conductances.

    One entry per (cell, face) pair of an interior or Dirichlet face: ``cells`` (E,) the cell,
    ``gradient_weight`` (E, 3) :math:`W_s` [1/m] (the cell's gradient grows by :math:`W_s D_s`),
    ``correction_weight`` (E, 3) :math:`p_{c,s}` [W m/K] (the face's correction flux grows by
    :math:`p_{c,s}\\cdot g_c`), ``share`` (E,) the part of the face's two-point conductance given to
    this cell [W/K] (the two shares of an interior face sum to :math:`G_f`; a Dirichlet face's is :math:`g_j`).
    """
    (w, p, s), filled = local_slots(np.asarray(cells), n_cells, gradient_weight, correction_weight, share)
    return _condition_of(_scaled_form(_energy_form(p, w), s, filled))


#: rounds of re-splitting the two-point conductances towards the cells that need them (each split is
#: valid; measured on the §3 mesh at resolution 24: 21% of the cells limited with halves, 8% after 4 rounds)
REBALANCE_ROUNDS = 4

@njit(cache=True)
def _smallest_eigenvalue_kernel(sym, s, filled, mu):
    """:math:`\\mu_c` into ``mu`` (M,) of :math:`N_c` built from ``sym`` (M, 4, 4) and the shares ``s``
    (M, 4) as :func:`_scaled_form` does, by cyclic Jacobi rotations (each a similarity transform, so the
    eigenvalues are kept; the diagonal converges to them to round-off, ~1e-15 of the form's largest
    eigenvalue against LAPACK's); inf for a form that is not finite."""
    a = np.empty((4, 4))
    inv = np.empty(4)
    for c in range(sym.shape[0]):
        for i in range(4):
            inv[i] = 1.0 / np.sqrt(max(s[c, i], 1e-300) if filled[c, i] else 1.0)
        finite = True
        for i in range(4):
            for j in range(4):
                x = sym[c, i, j] * inv[i] * inv[j]
                finite = finite and np.isfinite(x)
                a[i, j] = x
        if not finite:
            mu[c] = np.inf
            continue
        for sweep in range(50):
            off = 0.0
            for p in range(3):
                for q in range(p + 1, 4):
                    off += abs(a[p, q])
            if off == 0.0:  # a rotation zeroes an entry below the round-off of its two diagonal entries
                break
            for p in range(3):
                for q in range(p + 1, 4):
                    apq = a[p, q]
                    if apq == 0.0:
                        continue
                    g = 100.0 * abs(apq)
                    if abs(a[p, p]) + g == abs(a[p, p]) and abs(a[q, q]) + g == abs(a[q, q]):
                        a[p, q] = a[q, p] = 0.0  # below the round-off of both diagonal entries
                        continue
                    h = a[q, q] - a[p, p]
                    if abs(h) + g == abs(h):
                        t = apq / h
                    else:
                        theta = 0.5 * h / apq
                        t = 1.0 / (abs(theta) + np.sqrt(1.0 + theta * theta))
                        if theta < 0.0:
                            t = -t
                    cs = 1.0 / np.sqrt(1.0 + t * t)
                    sn = t * cs
                    tau = sn / (1.0 + cs)
                    a[p, p] -= t * apq
                    a[q, q] += t * apq
                    a[p, q] = a[q, p] = 0.0
                    for r in range(4):
                        if r != p and r != q:
                            gr, hr = a[r, p], a[r, q]
                            a[r, p] = a[p, r] = gr - sn * (hr + gr * tau)
                            a[r, q] = a[q, r] = hr + sn * (gr - hr * tau)
        lowest = min(min(a[0, 0], a[1, 1]), min(a[2, 2], a[3, 3]))
        mu[c] = max(-lowest, 0.0)


def _fast_condition(sym, s, filled):
    """:func:`local_condition`'s :math:`\\mu_c` (M,) from the forms and the shares in slots, by
    :func:`_smallest_eigenvalue_kernel` (a 4 x 4 Jacobi solve per cell, ~2x faster than LAPACK's batched
    ``eigvalsh``)."""
    mu = np.empty(len(sym))
    _smallest_eigenvalue_kernel(sym, s, filled, mu)
    return mu


def dissipative_cell_weights(n_cells: int, faces, dirichlet, rounds: int = REBALANCE_ROUNDS, lapack: bool = False):
    """The weights :math:`\\psi_c = \\min(1, 1/\\mu_c)` (M,) of the module docstring.

    ``faces`` = ``(cell_a, cell_b, w_a, w_b, p_a, p_b, conductance)`` of the interior faces: the
    gradient weights (F, 3) [1/m] (``grad_a += w_a (T_b - T_a)``, ``grad_b += w_b (T_a - T_b)``), the
    correction weights (F, 3) [W m/K] (the correction flux from a to b is ``p_a . g_a + p_b . g_b``)
    and :math:`G_f` (F,) [W/K]; ``dirichlet`` = ``(cell, w_d, p_d, conductance)`` of the Dirichlet
    faces alike (``grad_c += w_d (T_f - T_c)``, correction flux ``p_d . g_c`` out of c, :math:`g_j`).

    The split :math:`\\theta_a G_f + \\theta_b G_f` of each interior conductance is free (any split gives
    a valid condition): it starts at halves and in each of ``rounds`` rounds moves towards the cells
    with the larger :math:`\\mu` (cell factors :math:`\\omega_c \\leftarrow \\omega_c \\mu_c^{1/2}`,
    :math:`\\theta_a = \\omega_a/(\\omega_a+\\omega_b)` within [0.02, 0.98]); the split with the least
    total :math:`\\sum_c (1 - \\psi_c)` is kept.

    The forms :math:`\\mathrm{sym}(P_c^\\top W_c)` are formed once; each round scales them by its split
    and solves the cells' 4 x 4 eigenvalue problems by :func:`_fast_condition` (``lapack``: by
    :func:`local_condition`'s LAPACK solves instead; the weights of the two agree to round-off).
    """
    fa, fb, w_a, w_b, p_a, p_b, g_face = faces
    cd, w_d, p_d, g_bnd = dirichlet
    cells = np.concatenate([fa, fb, cd])
    w = np.concatenate([-w_a, w_b, -w_d])  # D_f = T_a - T_b, D_j = T_c - T_f
    p = np.concatenate([p_a, p_b, p_d])
    (sorted_cells, slot, order), filled = _slot_places(cells, n_cells)
    place = np.empty(len(cells), dtype=np.int64)
    place[order] = 4 * sorted_cells + slot  # the flat slot of each entry
    w_s, p_s = np.zeros((4 * n_cells, 3)), np.zeros((4 * n_cells, 3))
    w_s[place], p_s[place] = w, p
    sym = _energy_form(p_s.reshape(n_cells, 4, 3), w_s.reshape(n_cells, 4, 3))
    nf = len(fa)
    s = np.zeros(4 * n_cells)
    s[place[2 * nf:]] = g_bnd
    omega = np.ones(n_cells)
    best, best_loss = None, np.inf
    for _ in range(rounds + 1):
        theta = np.clip(omega[fa] / (omega[fa] + omega[fb]), 0.02, 0.98)
        s[place[:nf]], s[place[nf:2 * nf]] = theta * g_face, (1.0 - theta) * g_face
        shares = s.reshape(n_cells, 4)
        mu = _condition_of(_scaled_form(sym, shares, filled)) if lapack else _fast_condition(sym, shares, filled)
        psi = np.where(mu > 1.0, 1.0 / np.maximum(mu, 1.0), 1.0)  # 1/inf = 0
        loss = float(np.sum(1.0 - psi))
        if loss < best_loss:
            best, best_loss = psi, loss
        if loss == 0.0:
            break
        omega = omega * np.sqrt(np.clip(mu, 0.05, 1e6))
        omega /= omega.max()  # the split depends on the ratios only
    return best
