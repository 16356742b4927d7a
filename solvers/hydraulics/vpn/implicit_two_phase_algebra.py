r"""Array functions of the fully implicit two-phase network: layer conductances with their
derivatives, the pores' state derivatives, the residual and its sparse Jacobian.

Unknowns: the pressure and liquid fraction of every pore, interleaved as ``y[2 i] = P_i`` [Pa],
``y[2 i + 1] = alpha_i`` [-]; equations: the liquid (row 2 i) and gas (row 2 i + 1) mass balances
of pore i [kg] (a pore's two rows and columns sit next to each other, which keeps the LU's fill
low). Phase k = 0 is the liquid (q), k = 1 the gas (p). Formulas: :mod:`.implicit_two_phase`.
"""

from __future__ import annotations

import numpy as np
from scipy import sparse

from .channel_flow import two_layer_conductances
from .implicit_two_phase_kernels import expanded_update, pressure_matrix_data
from .implicit_two_phase_pressure import PressureFactor, PressurePattern, _coarse_corrected, solve_pressure_system

__all__ = [
    "two_layer_conductance_slopes",
    "pore_masses",
    "upwind_conductances",
    "jacobian",
    "pressure_newton_update",
    "pressure_preconditioner",
    "pressure_matrix",
    "PressurePattern",
    "PressureFactor",
    "solve_pressure_system",
]


def two_layer_conductance_slopes(aperture, width, length, liquid_fraction, liquid_viscosity, gas_viscosity):
    r"""The two-layer conductances of :func:`.channel_flow.two_layer_conductances` and their
    derivatives in the liquid fraction s [m^3/(Pa s)].

    With :math:`m = \mu_q/\mu_p`, :math:`\eta = N/D`, :math:`N = s^2 + m(1 - s^2)`,
    :math:`D = 2(s + m(1 - s))`, :math:`\eta' = (2 s (1 - m) D - 2 (1 - m) N)/D^2`, c = 1 − s and
    :math:`S = h^3 b / L`:

    .. math:: \frac{dk_q}{ds} = \frac{S}{\mu_q}\Big(s\eta + \frac{s^2\eta'}{2} - \frac{s^2}{2}\Big),\qquad
              \frac{dk_p}{ds} = \frac{S}{\mu_p}\Big(-c(1 - \eta) - \frac{c^2\eta'}{2} + \frac{c^2}{2}\Big).

    Returns ``(k_q, k_p, dk_q/ds, dk_p/ds)``.
    """
    k_q, k_p, eta = two_layer_conductances(aperture, width, length, liquid_fraction, liquid_viscosity, gas_viscosity)
    s = np.clip(np.asarray(liquid_fraction, dtype=np.float64), 0.0, 1.0)
    mu_q = np.asarray(liquid_viscosity, dtype=np.float64)
    mu_p = np.asarray(gas_viscosity, dtype=np.float64)
    m = mu_q / mu_p
    n = s * s + m * (1.0 - s * s)
    d = 2.0 * (s + m * (1.0 - s))
    deta = (2.0 * s * (1.0 - m) * d - 2.0 * (1.0 - m) * n) / (d * d)
    h = np.asarray(aperture, dtype=np.float64)
    scale = h * h * h * np.asarray(width) / np.asarray(length)
    c = 1.0 - s
    dk_q = scale / mu_q * (s * eta + 0.5 * s * s * deta - 0.5 * s * s)
    dk_p = scale / mu_p * (-c * (1.0 - eta) - 0.5 * c * c * deta + 0.5 * c * c)
    return k_q, k_p, dk_q, dk_p


def pore_masses(volume, liquid_fraction, liquid_density, gas_density, liquid_sound2, gas_sound2):
    r"""Phase masses of pores at pressure P and liquid fraction :math:`\alpha`, and their derivatives:

    .. math:: m_q = \alpha V \rho_q(P),\quad m_p = (1 - \alpha) V \rho_p(P),\qquad
              \frac{\partial m_q}{\partial P} = \frac{\alpha V}{\partial_\rho P_q},\quad
              \frac{\partial m_q}{\partial \alpha} = V\rho_q,\quad
              \frac{\partial m_p}{\partial P} = \frac{(1 - \alpha) V}{\partial_\rho P_p},\quad
              \frac{\partial m_p}{\partial \alpha} = -V\rho_p

    (``*_sound2`` = :math:`\partial_\rho P_k` [Pa m^3/kg]). An absent phase (fraction 0) has
    mass 0 whatever its density (which may be undefined, e.g. a gas at P <= 0). Returns
    ``(m (2, V) [kg], dm (2, 2, V))`` with ``dm[k, 0] = dm_k/dP`` [kg/Pa], ``dm[k, 1] = dm_k/dalpha`` [kg].
    """
    a = np.asarray(liquid_fraction, dtype=np.float64)
    V = np.asarray(volume, dtype=np.float64)
    with np.errstate(invalid="ignore", divide="ignore"):
        m_q = np.where(a > 0.0, a * V * liquid_density, 0.0)
        m_p = np.where(a < 1.0, (1.0 - a) * V * gas_density, 0.0)
        dm = np.array([[np.where(a > 0.0, a * V / liquid_sound2, 0.0), V * liquid_density],
                       [np.where(a < 1.0, (1.0 - a) * V / gas_sound2, 0.0), -V * gas_density]])
    return np.stack([m_q, m_p]), dm


def upwind_conductances(k_up, dk_up, density_up, sound2_up):
    r"""Mass conductances :math:`G_k = \rho_k k_k(\alpha)` [kg/(Pa s)] of both phases from the
    upwind pore's state, and their derivatives in that pore's pressure and liquid fraction,

    .. math:: \frac{\partial G_k}{\partial P} = \frac{k_k}{\partial_\rho P_k},\qquad
              \frac{\partial G_k}{\partial \alpha} = \rho_k \frac{dk_k}{ds}

    (viscosities held at their upwind values: the residual is exact, the Jacobian omits
    :math:`\partial\mu/\partial P`). Inputs are (2, n) stacks over the phases; returns
    ``(G (2, n), dG (2, 2, n))`` with ``dG[k, 0] = dG_k/dP``, ``dG[k, 1] = dG_k/dalpha``.
    """
    g = density_up * k_up
    with np.errstate(divide="ignore", invalid="ignore"):
        dg = np.stack([k_up / sound2_up, density_up * dk_up], axis=1)
    return g, np.nan_to_num(dg, nan=0.0, posinf=0.0, neginf=0.0)


def jacobian(dt, n_pores, dmass, channels, boundary, rates, pattern=None):
    r"""Jacobian of the mass residuals :math:`R_k = m_k(y) - m_k^n + \Delta t\, \mathrm{out}_k(y)` in
    the unknowns y = (P, alpha) of every pore, as a CSC matrix (2V, 2V).

    ``dmass`` (2, 2, V): :math:`\partial m_k/\partial y_l` (:func:`pore_masses`). ``channels``:
    per-channel ``i, j``, ``up`` (bool, i upwind), ``dp`` (P_i − P_j), ``g`` (2, C) phase
    conductances of the upwind pore and ``dg`` (2, 2, C) their derivatives in its (P, alpha)
    (:func:`upwind_conductances`). A channel flux :math:`F_k = G_k (P_i - P_j)` gives

    .. math:: \frac{\partial F_k}{\partial y_{l,i}} = G_k \delta_{l0} + [u = i]\, (P_i - P_j) \frac{\partial G_k}{\partial y_l},\qquad
              \frac{\partial F_k}{\partial y_{l,j}} = -G_k \delta_{l0} + [u = j]\, (P_i - P_j) \frac{\partial G_k}{\partial y_l}

    into rows (k, i) with + and (k, j) with −. ``boundary``: the pressure-held half-channels,
    ``vp``, ``out`` (pore upwind), ``dp``, ``g`` (2, B), ``dg`` (2, 2, B). ``rates``: mass-flow
    faces ``vp``, ``value`` [kg/s into the specimen] and the pores' masses ``mass`` (2, V); an
    outflowing face takes :math:`-\dot m\, m_k / (m_q + m_p)`, differentiated through ``dmass``.
    ``pattern``: the :class:`.implicit_two_phase_kernels.JacobianPattern` of these channels and
    faces, to assemble on (compiled, no sort; the same entries up to the summation order).
    """
    i, j, up, dp, g, dg = (channels[k] for k in ("i", "j", "up", "dp", "g", "dg"))
    if pattern is not None:
        return _jacobian_on_pattern(dt, n_pores, dmass, channels, boundary, rates, pattern)
    rows, cols, vals = [], [], []
    for k in (0, 1):  # storage: the pore's own masses
        for m in (0, 1):
            rows.append(2 * np.arange(n_pores) + k)
            cols.append(2 * np.arange(n_pores) + m)
            vals.append(dmass[k, m])
    up_f = up.astype(np.float64)
    for k in (0, 1):
        for m in (0, 1):
            a = up_f * dp * dg[k, m] + (g[k] if m == 0 else 0.0)
            b = (1.0 - up_f) * dp * dg[k, m] - (g[k] if m == 0 else 0.0)
            ri, rj, ci, cj = 2 * i + k, 2 * j + k, 2 * i + m, 2 * j + m
            rows += [ri, ri, rj, rj]
            cols += [ci, cj, ci, cj]
            vals += [dt * a, dt * b, -dt * a, -dt * b]
    hv = boundary["vp"]
    if len(hv):
        out_f = boundary["out"].astype(np.float64)
        for k in (0, 1):
            for m in (0, 1):
                rows.append(2 * hv + k)
                cols.append(2 * hv + m)
                vals.append(dt * (out_f * boundary["dp"] * boundary["dg"][k, m] + (boundary["g"][k] if m == 0 else 0.0)))
    rv, value = rates["vp"], rates["value"]
    if len(rv):
        mass = rates["mass"]
        total = np.maximum(mass[0][rv] + mass[1][rv], 1e-300)
        leaving = np.where(value < 0.0, -value, 0.0)
        for k in (0, 1):
            for m in (0, 1):  # d(m_k/M)/dy_m = sum_l (delta_kl/M - m_k/M^2) dm_l/dy_m
                share = sum(((k == l) / total - mass[k][rv] / total**2) * dmass[l, m][rv] for l in (0, 1))
                rows.append(2 * rv + k)
                cols.append(2 * rv + m)
                vals.append(dt * leaving * share)
    return sparse.coo_matrix((np.concatenate(vals), (np.concatenate(rows), np.concatenate(cols))),
                             shape=(2 * n_pores, 2 * n_pores)).tocsc()


def _face_entries(dt, dmass, boundary, rates):
    """The held and mass-flow faces' Jacobian entries in :func:`jacobian`'s order (held faces'
    (k, l) blocks, then the mass-flow faces')."""
    vals = []
    hv = boundary["vp"]
    out_f = boundary["out"].astype(np.float64)
    for k in (0, 1):
        for m in (0, 1):
            vals.append(dt * (out_f * boundary["dp"] * boundary["dg"][k, m] + (boundary["g"][k] if m == 0 else 0.0)))
    rv, value, mass = rates["vp"], rates["value"], rates["mass"]
    total = np.maximum(mass[0][rv] + mass[1][rv], 1e-300)
    leaving = np.where(value < 0.0, -value, 0.0)
    for k in (0, 1):
        for m in (0, 1):
            share = sum(((k == l) / total - mass[k][rv] / total**2) * dmass[l, m][rv] for l in (0, 1))
            vals.append(dt * leaving * share)
    return np.concatenate(vals) if len(hv) + len(rv) else np.zeros(0)


def _jacobian_on_pattern(dt, n_pores, dmass, channels, boundary, rates, pattern):
    from .implicit_two_phase_kernels import jacobian_data

    data = np.zeros(pattern.nnz)
    c = channels
    jacobian_data(dt, np.ascontiguousarray(dmass), c["i"], c["j"], c["up"], c["dp"], c["g"], c["dg"],
                  pattern.position, data)
    faces = _face_entries(dt, dmass, boundary, rates)
    if len(faces):
        data += np.bincount(pattern.position[pattern.face_start:], faces, pattern.nnz)
    return sparse.csc_matrix((data, pattern.indices, pattern.indptr), shape=(2 * n_pores, 2 * n_pores))


def pressure_newton_update(dt, n_pores, liquid_density, gas_density, dmass, channels, boundary, R, reuse=None,
                           pattern=None, rtol=None):
    r"""Newton update from the pressure system: the Jacobian without the derivatives of the upwind
    conductances (the terms :math:`(P_i - P_j)\, \partial G/\partial y`, which vanish as the pores
    equilibrate) and of the mass-flow faces' mixture, reduced to one equation per pore.

    With those terms dropped the fluxes depend on the pressures only, through the phase Laplacians
    :math:`\mathcal{L}_k` (weights :math:`G_k` of the channels and held faces). Weighting pore i's
    liquid and gas rows by :math:`w_q = 1/\rho_q`, :math:`w_p = 1/\rho_p` removes its own
    :math:`\delta\alpha` (:math:`w_q\, \partial_\alpha m_q + w_p\, \partial_\alpha m_p = V - V = 0`) and
    leaves the volume balance

    .. math:: \big(C + \Delta t \textstyle\sum_k W_k \mathcal{L}_k\big)\, \delta P = w_q R_q + w_p R_p,\qquad
              C = w_q \partial_P m_q + w_p \partial_P m_p

    (C the pore's capacitance [m^3/Pa]); then :math:`\delta\alpha = (R_q - \partial_P m_q \delta P -
    \Delta t (\mathcal{L}_q \delta P))/(V \rho_q)` from the liquid row. A pore whose gas has no
    density (liquid alone at P <= 0) keeps its fraction and balances its liquid row. The residual
    stays exact, so this is an inexact Newton: it converges linearly at the rate of the dropped
    terms.

    ``reuse``: a :class:`PressureFactor` of an earlier pressure matrix (an earlier iterate or step)
    to precondition GMRES on this one (:func:`solve_pressure_system`); None factorises afresh.
    ``pattern``: the matrix's :class:`PressurePattern` (built if None); ``rtol``: the reused
    factorisation's GMRES stop (:func:`solve_pressure_system`; its default if None). Returns the
    interleaved update (2V,) and the factor used (the given one or a new one).
    """
    pattern = PressurePattern(n_pores, channels["i"], channels["j"]) if pattern is None else pattern
    A, diagonal, w, gas_ok = _reduced_matrix(dt, n_pores, liquid_density, gas_density, dmass, channels, boundary, pattern)
    dP, factor = solve_pressure_system(A, w[0] * R[0::2] + w[1] * R[1::2], reuse, diagonal=diagonal,
                                       columns=pattern.columns, parts=(pattern.n_parts, pattern.parts),
                                       solver=pattern.solver, rtol=rtol)
    return _expanded(dt, n_pores, dP, R, dmass, channels, boundary, gas_ok), factor


def pressure_preconditioner(dt, n_pores, liquid_density, gas_density, dmass, channels, boundary, factor, pattern):
    r"""The pressure-system update of :func:`pressure_newton_update` as a fixed linear operator
    :math:`r \mapsto \delta` (2V,) -> (2V,), for a Krylov solve of the full Jacobian: the reduced
    right-hand side solved by ``factor``'s LU (a :class:`PressureFactor` of an earlier pressure
    matrix; a fresh one of this matrix if None or of another size) followed by the parts' coarse
    correction on this matrix (:func:`solve_pressure_system`), no inner iteration. Returns
    ``(operator, factor used)``."""
    A, _, w, gas_ok = _reduced_matrix(dt, n_pores, liquid_density, gas_density, dmass, channels, boundary, pattern)
    if factor is None or factor.matrix.shape != A.shape:
        factor = PressureFactor(A, pattern.solver)
    solve = _coarse_corrected(A, factor.lu.solve, (pattern.n_parts, pattern.parts))

    def operator(r):
        return _expanded(dt, n_pores, solve(w[0] * r[0::2] + w[1] * r[1::2]), r, dmass, channels, boundary, gas_ok)

    return operator, factor


def _reduced_matrix(dt, n, liquid_density, gas_density, dmass, channels, boundary, pattern):
    """The volume-balance matrix of :func:`pressure_newton_update`, its diagonal, the row weights
    w (2, V) and where the gas has a density: ``(A, diagonal, w, gas_ok)``."""
    gas_ok = np.isfinite(gas_density) & (gas_density > 0.0)
    w = np.stack([1.0 / liquid_density, np.where(gas_ok, 1.0 / np.where(gas_ok, gas_density, 1.0), 0.0)])
    A, diagonal = pressure_matrix(dt, n, w, dmass, channels["i"], channels["j"], channels["g"], boundary["vp"],
                                  boundary["g"], pattern, with_diagonal=True)
    return A, diagonal, w, gas_ok


def _expanded(dt, n, dP, R, dmass, channels, boundary, gas_ok):
    r"""The interleaved update (2V,) of a pressure update dP: :math:`\delta\alpha` from the liquid row
    (:func:`pressure_newton_update`)."""
    i, j, g, hv, gb = channels["i"], channels["j"], channels["g"], boundary["vp"], boundary["g"]
    if np.ndim(gb) == 2:  # compiled, the same operations (expanded_update)
        c = np.ascontiguousarray
        delta = np.empty(2 * n)
        expanded_update(float(dt), c(dP, dtype=np.float64), c(R[0::2], dtype=np.float64), c(dmass, dtype=np.float64),
                        c(i, dtype=np.int64), c(j, dtype=np.int64), c(g[0], dtype=np.float64), c(hv, dtype=np.int64),
                        c(gb[0], dtype=np.float64), c(gas_ok, dtype=np.bool_), delta)
        return delta
    gq = dt * g[0]
    flow_q = (np.bincount(i, gq * (dP[i] - dP[j]), n) - np.bincount(j, gq * (dP[i] - dP[j]), n)
              + np.bincount(hv, dt * gb[0] * dP[hv], n))
    da = np.where(gas_ok, (R[0::2] - dmass[0, 0] * dP - flow_q) / dmass[0, 1], 0.0)
    delta = np.empty(2 * n)
    delta[0::2], delta[1::2] = dP, da
    return delta


def pressure_matrix(dt, n, w, dmass, i, j, g, hv, gb, pattern=None, with_diagonal=False):
    r"""The volume-balance matrix :math:`C + \Delta t \sum_k W_k \mathcal{L}_k` (V, V) [m^3/Pa] of
    :func:`pressure_newton_update` (rows weighted by ``w`` (2, V) = 1/rho of each phase), CSC, on
    ``pattern`` (:class:`PressurePattern` of ``n, i, j``; built if None); with ``with_diagonal``,
    ``(matrix, its diagonal)``."""
    pattern = PressurePattern(n, i, j) if pattern is None else pattern
    if len(pattern.position) == 4 * len(i) + n:  # compiled, the same operations (pressure_matrix_data)
        c = np.ascontiguousarray
        data, diag = pressure_matrix_data(float(dt), c(w, dtype=np.float64), c(dmass, dtype=np.float64),
                                          c(i, dtype=np.int64), c(j, dtype=np.int64), c(g, dtype=np.float64),
                                          c(hv, dtype=np.int64), c(np.reshape(gb, (2, -1)), dtype=np.float64),
                                          pattern.position, pattern.nnz)
        matrix = sparse.csc_matrix((data, pattern.indices, pattern.indptr), shape=(n, n))
        return (matrix, diag) if with_diagonal else matrix
    capacitance = w[0] * dmass[0, 0] + w[1] * dmass[1, 0]
    diag = capacitance.copy()
    vals = []
    for k in (0, 1):
        gk = dt * g[k]
        diag += w[k] * (np.bincount(i, gk, n) + np.bincount(j, gk, n) + np.bincount(hv, dt * gb[k], n))
        vals += [-w[k][i] * gk, -w[k][j] * gk]
    vals.append(diag)
    matrix = pattern.matrix(np.concatenate(vals))
    return (matrix, diag) if with_diagonal else matrix
