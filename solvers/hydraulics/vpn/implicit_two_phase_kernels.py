r"""Compiled per-channel pass of the fully implicit two-phase network (numba, ``cache=True``).

One loop over the channels evaluates what :func:`.implicit_two_phase_algebra.two_layer_conductance_slopes`
and :func:`.implicit_two_phase_algebra.upwind_conductances` give as array expressions, with the
same formulas and operation order (so the same values), and accumulates each pore's net outflow
and flux round-off scale in the same pass: the array version allocates some 40 temporaries per
channel set and four ``bincount`` passes per phase, and took ~8 ms per evaluation on the heat
bar's packing mesh (7,234 pores, 26,605 channels), half the cost of a millisecond step.

Per channel c = (i, j), upwind pore u (i if :math:`P_i \ge P_j`), phase k (0 liquid, 1 gas):

.. math:: F_{k,c} = G_{k,c} (P_i - P_j),\quad G_{k,c} = \rho_{k,u}\, k_k(\alpha_u),\quad
          \frac{\partial G_k}{\partial P_u} = \frac{k_k}{\partial_\rho P_{k,u}},\quad
          \frac{\partial G_k}{\partial \alpha_u} = \rho_{k,u} \frac{dk_k}{ds}

[kg/s], [kg/(Pa s)]; :math:`k_k` the two-layer conductances of :mod:`.channel_flow` [m^3/(Pa s)].
Non-finite derivatives (an absent phase's undefined density slope) are set to 0, as
``np.nan_to_num`` does in the array version.
"""

from __future__ import annotations

import numpy as np
from numba import njit

__all__ = ["layer_conductances", "pore_layer_factors", "channel_pass", "pore_state_pass", "pressure_matrix_data", "expanded_update"]


@njit(cache=True, error_model="numpy")
def layer_conductances(h, b, L, s, mu_q, mu_p):
    r"""Two-layer conductances of one slot and their slopes in the liquid fraction s:
    ``(k_q, k_p, dk_q/ds, dk_p/ds)`` [m^3/(Pa s)] (formulas:
    :func:`.implicit_two_phase_algebra.two_layer_conductance_slopes`)."""
    s = min(max(s, 0.0), 1.0)
    m = mu_q / mu_p
    n = s * s + m * (1.0 - s * s)
    d = 2.0 * (s + m * (1.0 - s))
    eta = n / d
    scale = h * h * h * b / L
    c = 1.0 - s
    k_q = scale / mu_q * max(s * s * (0.5 * eta - s / 6.0), 0.0)
    k_p = scale / mu_p * max(c * c * (0.5 * (1.0 - eta) - c / 6.0), 0.0)
    deta = (2.0 * s * (1.0 - m) * d - 2.0 * (1.0 - m) * n) / (d * d)
    dk_q = scale / mu_q * (s * eta + 0.5 * s * s * deta - 0.5 * s * s)
    dk_p = scale / mu_p * (-c * (1.0 - eta) - 0.5 * c * c * deta + 0.5 * c * c)
    return k_q, k_p, dk_q, dk_p


@njit(cache=True, error_model="numpy")
def _finite(x):
    return x if np.isfinite(x) else 0.0


@njit(cache=True, error_model="numpy")
def pore_layer_factors(a, mu_q, mu_p, factors):
    r"""Per pore, the parts of :func:`layer_conductances` that depend on the pore alone (its liquid
    fraction and viscosities), into ``factors`` (4, V): the brackets that multiply
    :math:`S/\mu_q` and :math:`S/\mu_p` (:math:`S = h^3 b / L` of the channel) in :math:`k_q, k_p`
    and in their slopes :math:`dk_q/ds, dk_p/ds`, so that a channel upwind of pore u has
    ``k_q = S / mu_q[u] * factors[0, u]`` etc., the same operations in the same order as
    :func:`layer_conductances` (so the same values); the channel pass then does two divisions per
    channel instead of eight."""
    for p in range(a.size):
        s = min(max(a[p], 0.0), 1.0)
        m = mu_q[p] / mu_p[p]
        n = s * s + m * (1.0 - s * s)
        d = 2.0 * (s + m * (1.0 - s))
        eta = n / d
        c = 1.0 - s
        factors[0, p] = max(s * s * (0.5 * eta - s / 6.0), 0.0)
        factors[1, p] = max(c * c * (0.5 * (1.0 - eta) - c / 6.0), 0.0)
        deta = (2.0 * s * (1.0 - m) * d - 2.0 * (1.0 - m) * n) / (d * d)
        factors[2, p] = s * eta + 0.5 * s * s * deta - 0.5 * s * s
        factors[3, p] = -c * (1.0 - eta) - 0.5 * c * c * deta + 0.5 * c * c


@njit(cache=True, error_model="numpy")
def channel_pass(i, j, scale, P, mu_q, mu_p, rho, c2, factors, with_slopes, direction, g, dg, flux, dp, up, out,
                 size):
    r"""The channels' phase conductances ``g`` (2, C) [kg/(Pa s)], their slopes ``dg`` (2, 2, C)
    (``dg[k, 0]`` in the upwind pressure, ``dg[k, 1]`` in its fraction; only if ``with_slopes``),
    fluxes ``flux`` (2, C) [kg/s], ``dp`` = P_i − P_j [Pa], ``up`` (i upwind), and, added into
    ``out`` and ``size`` (2, V): each pore's net outflow [kg/s] and :math:`\sum G |P|` over its
    channels (:math:`|P|` the larger of the two ends' [Pa]; the round-off scale of the flux sum).
    Per channel ``scale`` = :math:`h^3 b / L` [m^3] (``h * h * h * b / L``, as
    :func:`layer_conductances` computes it); per pore: pressure P, viscosities, densities ``rho``
    (2, V) (0 for an absent phase), ``c2`` (2, V) = dP/drho [Pa m^3/kg] (inf where undefined) and
    the layer ``factors`` (4, V) of :func:`pore_layer_factors` (the conductances are those of
    :func:`layer_conductances`, bit for bit); per channel ``direction`` (int8): 0 upwind by the
    sign of P_i - P_j, +1 i upwind, -1 j upwind (the flux piece Newton linearises,
    :mod:`.implicit_two_phase_newton`)."""
    for c in range(i.size):
        p, q = i[c], j[c]
        d = P[p] - P[q]
        forward = d >= 0.0 if direction[c] == 0 else direction[c] > 0
        u = p if forward else q
        s_q, s_p = scale[c] / mu_q[u], scale[c] / mu_p[u]
        k_q, k_p = s_q * factors[0, u], s_p * factors[1, u]
        g_q, g_p = rho[0, u] * k_q, rho[1, u] * k_p
        g[0, c], g[1, c] = g_q, g_p
        if with_slopes:
            dg[0, 0, c] = _finite(k_q / c2[0, u])
            dg[1, 0, c] = _finite(k_p / c2[1, u])
            dg[0, 1, c] = _finite(rho[0, u] * (s_q * factors[2, u]))
            dg[1, 1, c] = _finite(rho[1, u] * (s_p * factors[3, u]))
        f_q, f_p = g_q * d, g_p * d
        flux[0, c], flux[1, c] = f_q, f_p
        dp[c], up[c] = d, forward
        scale_p = max(abs(P[p]), abs(P[q]))
        out[0, p] += f_q
        out[1, p] += f_p
        out[0, q] -= f_q
        out[1, q] -= f_p
        size[0, p] += g_q * scale_p
        size[1, p] += g_p * scale_p
        size[0, q] += g_q * scale_p
        size[1, q] += g_p * scale_p


@njit(cache=True, error_model="numpy")
def pore_state_pass(V, a, rq, rp, c2q, c2p, rho, c2, m, dm):
    r"""The pores' state arrays of :meth:`.implicit_two_phase_newton.TwoPhaseNewton._pore_state` in one
    pass, with the formulas and operation order of :func:`.implicit_two_phase_algebra.pore_masses` and
    its ``np.where`` / ``np.nan_to_num`` clean-up (so the same values): per pore, from the volume V
    [m^3], liquid fraction a, densities ``rq, rp`` [kg/m^3] and :math:`\partial_\rho P` ``c2q, c2p``
    [Pa m^3/kg] of both phases,

    .. math:: m_q = \alpha V \rho_q,\quad m_p = (1 - \alpha) V \rho_p,\quad
              \partial_P m_q = \alpha V / \partial_\rho P_q,\quad \partial_\alpha m_q = V \rho_q,\quad
              \partial_P m_p = (1 - \alpha) V / \partial_\rho P_p,\quad \partial_\alpha m_p = -V \rho_p

    into ``m`` (2, V) [kg] and ``dm`` (2, 2, V) (an absent phase's mass and P-slope 0, non-finite
    slopes 0), the upwind densities ``rho`` (2, V) (0 for an absent phase) and ``c2`` (2, V) (inf
    where undefined). Returns the number of pores where a phase present has no positive finite
    density (the caller's "no state there")."""
    bad = 0
    for p in range(V.size):
        s, v, dq, dp_ = a[p], V[p], rq[p], rp[p]
        if not ((s == 0.0 or (np.isfinite(dq) and dq > 0.0)) and (s == 1.0 or (np.isfinite(dp_) and dp_ > 0.0))):
            bad += 1
        liquid, gas = s > 0.0, s < 1.0
        rho[0, p] = dq if liquid else 0.0
        rho[1, p] = dp_ if gas else 0.0
        c2[0, p] = c2q[p] if np.isfinite(c2q[p]) else np.inf
        c2[1, p] = c2p[p] if np.isfinite(c2p[p]) else np.inf
        m[0, p] = s * v * dq if liquid else 0.0
        m[1, p] = (1.0 - s) * v * dp_ if gas else 0.0
        dm[0, 0, p] = _finite(s * v / c2q[p]) if liquid else 0.0
        dm[0, 1, p] = _finite(v * dq)
        dm[1, 0, p] = _finite((1.0 - s) * v / c2p[p]) if gas else 0.0
        dm[1, 1, p] = _finite(-v * dp_)
    return bad


@njit(cache=True)
def pressure_matrix_data(dt, w, dmass, i, j, g, hv, gb, position, nnz):
    r"""The CSC data (``nnz``,) and diagonal (V,) of the volume-balance matrix
    :math:`C + \Delta t \sum_k W_k \mathcal{L}_k` of :func:`.implicit_two_phase_algebra.pressure_matrix`
    [m^3/Pa], :math:`C = w_q \partial_P m_q + w_p \partial_P m_p`, assembled into the
    :class:`.implicit_two_phase_pressure.PressurePattern` positions ``position`` (entries in its
    assembly order: liquid i->j, j->i, gas i->j, j->i, then the diagonal) with the operations and
    summation order of the array version's ``bincount`` calls (so the same values), without its
    temporaries. ``w`` (2, V) row weights 1/rho, ``dmass`` (2, 2, V), ``g`` (2, C) channel and ``gb``
    (2, NH) held-face conductances [kg/(Pa s)] of the faces' pores ``hv``."""
    n, C = w.shape[1], i.size
    diag = np.empty(n)
    for p in range(n):
        diag[p] = w[0, p] * dmass[0, 0, p] + w[1, p] * dmass[1, 0, p]
    si, sj, sh = np.empty(n), np.empty(n), np.empty(n)
    for k in range(2):
        si[:] = 0.0
        sj[:] = 0.0
        sh[:] = 0.0
        for c in range(C):
            si[i[c]] += dt * g[k, c]
        for c in range(C):
            sj[j[c]] += dt * g[k, c]
        for f in range(hv.size):
            sh[hv[f]] += dt * gb[k, f]
        for p in range(n):
            diag[p] += w[k, p] * (si[p] + sj[p] + sh[p])
    data = np.zeros(nnz)
    t = 0
    for k in range(2):
        for c in range(C):
            data[position[t]] += -w[k, i[c]] * (dt * g[k, c])
            t += 1
        for c in range(C):
            data[position[t]] += -w[k, j[c]] * (dt * g[k, c])
            t += 1
    for p in range(n):
        data[position[t]] += diag[p]
        t += 1
    return data, diag


@njit(cache=True, error_model="numpy")
def expanded_update(dt, dP, Rq, dmass, i, j, gq, hv, gbq, gas_ok, delta):
    r"""The interleaved Newton update ``delta`` (2V,) of a pressure update dP [Pa] (
    :func:`.implicit_two_phase_algebra._expanded`): :math:`\delta\alpha = (R_q - \partial_P m_q\,\delta P -
    \Delta t\,(\mathcal{L}_q \delta P)) / \partial_\alpha m_q` where the gas has a density (``gas_ok``),
    else 0, with the array version's operations and summation order (``bincount`` over i, minus over
    j, plus the held faces'), so the same values. ``gq``, ``gbq``: the liquid conductances of the
    channels and held faces [kg/(Pa s)], ``Rq`` the liquid rows of the residual [kg]."""
    n = dP.size
    si, sj, sh = np.zeros(n), np.zeros(n), np.zeros(n)
    for c in range(i.size):
        f = dt * gq[c] * (dP[i[c]] - dP[j[c]])
        si[i[c]] += f
        sj[j[c]] += f
    for f in range(hv.size):
        sh[hv[f]] += dt * gbq[f] * dP[hv[f]]
    for p in range(n):
        delta[2 * p] = dP[p]
        delta[2 * p + 1] = (Rq[p] - dmass[0, 0, p] * dP[p] - (si[p] - sj[p] + sh[p])) / dmass[0, 1, p] if gas_ok[p] else 0.0


@njit(cache=True)
def jacobian_data(dt, dmass, i, j, up, dp, g, dg, position, data):
    r"""Add the storage and channel entries of :func:`.implicit_two_phase_algebra.jacobian` into the
    CSC ``data`` of its :class:`JacobianPattern` (``position``: where each entry of the assembly
    order lands): per pore the 2 x 2 block :math:`\partial m_k/\partial y_l`, per channel, phase k and
    unknown l the four entries :math:`\pm\Delta t\,\partial F_k/\partial y_{l,i|j}` in rows (k, i), (k, j)."""
    n, C = dmass.shape[2], i.size
    for k in range(2):
        for m in range(2):
            base = (2 * k + m) * n
            for p in range(n):
                data[position[base + p]] += dmass[k, m, p]
    start = 4 * n
    for k in range(2):
        for m in range(2):
            base = start + (2 * k + m) * 4 * C
            for c in range(C):
                upf = 1.0 if up[c] else 0.0
                gk = g[k, c] if m == 0 else 0.0
                a = upf * dp[c] * dg[k, m, c] + gk
                b = (1.0 - upf) * dp[c] * dg[k, m, c] - gk
                data[position[base + c]] += dt * a
                data[position[base + C + c]] += dt * b
                data[position[base + 2 * C + c]] -= dt * a
                data[position[base + 3 * C + c]] -= dt * b


class JacobianPattern:
    """The CSC sparsity of the two-phase Jacobian (2V, 2V) of a channel set, held faces ``hv`` and
    mass-flow faces ``rv`` (pore indices), with where each entry of
    :func:`.implicit_two_phase_algebra.jacobian`'s assembly order lands (duplicates summed), so a
    Jacobian is assembled by :func:`jacobian_data` and two ``bincount`` adds, without a sort."""

    def __init__(self, n, i, j, hv, rv):
        i, j, hv, rv = (np.asarray(a, np.int64) for a in (i, j, hv, rv))
        pores = np.arange(n, dtype=np.int64)
        rows, cols = [], []
        for k in (0, 1):
            for m in (0, 1):
                rows.append(2 * pores + k)
                cols.append(2 * pores + m)
        for k in (0, 1):
            for m in (0, 1):
                ri, rj, ci, cj = 2 * i + k, 2 * j + k, 2 * i + m, 2 * j + m
                rows += [ri, ri, rj, rj]
                cols += [ci, cj, ci, cj]
        for faces in (hv, rv):
            for k in (0, 1):
                for m in (0, 1):
                    rows.append(2 * faces + k)
                    cols.append(2 * faces + m)
        rows, cols = np.concatenate(rows), np.concatenate(cols)
        size = 2 * n
        unique, position = np.unique(cols * size + rows, return_inverse=True)
        self.position = position.astype(np.int64)
        self.n, self.nnz = n, len(unique)
        self.indices = (unique % size).astype(np.int32)
        self.indptr = np.searchsorted(unique // size, np.arange(size + 1)).astype(np.int32)
        self.columns = (unique // size).astype(np.int64)
        self.face_start = 4 * n + 16 * len(i)  # the held faces' entries, then the mass-flow faces'
        self.key = (n, i.tobytes(), j.tobytes(), hv.tobytes(), rv.tobytes())
