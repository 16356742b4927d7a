r"""The temperatures after a move of the mesh: the energy kept exactly, every temperature in range.

When the mesh moves, every cell's heat capacity :math:`C_i` changes (from :math:`C_i^{old}` to
:math:`C_i^{new}`) while the material it holds does not lose or gain heat. Keeping each cell's heat,
:math:`T_i \leftarrow T_i C_i^{old} / C_i^{new}`, conserves the energy but not the maximum principle:
a cell whose capacity falls to 1e-3 of its own heats by a factor 1000.

Cells are grouped by the body whose mass (so whose heat capacity) the move keeps: a sphere of the
packing (its solid cells share a density that keeps its mass, see
:func:`solvers.thermal.properties.solid_density_factor`, so :math:`\sum_{i\in p} C_i^{new} = \sum_{i
\in p} C_i^{old}` while single cells change), or a single cell (a pore keeping its fluid mass, a
solid cell of a mesh without spheres keeping its own mass: :math:`C_i^{new} = C_i^{old}`).
"""

from __future__ import annotations

import numpy as np
from numba import njit


def redistribute_group_heat(t, c_old, c_new, group, n_groups: int, members=None) -> np.ndarray:
    r"""Temperatures (N,) [K] after a move: each group's heat kept, each in its group's old range.

    ``t`` (N,) [K] the temperatures before the move at the capacities ``c_old`` (N,) [J/K];
    ``c_new`` (N,) [J/K] the capacities after it; ``group`` (N,) int in [0, n_groups) or -1 (a group
    of its own); ``members``: ``np.flatnonzero(group >= 0)`` if kept by the caller.

    A unknown of group -1 keeps its heat: :math:`T_i' = T_i C_i^{old} / C_i^{new}` (:math:`T_i` where
    either capacity is zero). In a group g with heat :math:`E_g = \sum_i C_i^{old} T_i`, capacity
    :math:`C_g = \sum_i C_i^{new}` and mean :math:`\bar T_g = E_g / C_g`:

    1. each unknown keeps its temperature and the group's energy defect
       :math:`E_g - \sum_i C_i^{new} T_i` is spread in proportion to :math:`C_i^{new}`:
       :math:`S_i = T_i + (E_g - \sum_j C_j^{new} T_j) / C_g`, so :math:`\sum_i C_i^{new} S_i = E_g`;
    2. :math:`T_i' = \bar T_g + s_g (S_i - \bar T_g)` with the largest :math:`s_g \in [0, 1]` that
       puts every :math:`T_i'` of the group into :math:`[m_g, M_g]`, the old range widened to hold
       :math:`\bar T_g` (:math:`m_g = \min(\min_i T_i, \bar T_g)`, :math:`M_g = \max(\max_i T_i, \bar T_g)`).

    Energy: :math:`\sum_i C_i^{new} T_i' = \bar T_g C_g + s_g (E_g - \bar T_g C_g) = E_g` for any
    :math:`s_g` (exact up to round-off). Range: :math:`s_g = 0` puts every value at :math:`\bar T_g
    \in [m_g, M_g]`, so such an :math:`s_g` exists, and every :math:`T_i'` lies between
    :math:`\bar T_g` and :math:`S_i` (a convex combination), inside :math:`[m_g, M_g]`. When the
    group keeps its capacity (:math:`C_g = \sum_i C_i^{old}`, a sphere keeping its mass),
    :math:`\bar T_g` is the :math:`C^{old}`-weighted mean of the old temperatures, so
    :math:`[m_g, M_g]` is the old range of the group (up to round-off): every new temperature is
    within the range of the temperatures before the move. A small defect changes the temperatures
    little: the common shift, and a contraction towards the mean by :math:`1 - s_g` of the order of
    the shift over the group's range (where the shift pushes its extreme cell past the old bound).
    """
    t = np.ascontiguousarray(t, dtype=np.float64)
    c_old = np.ascontiguousarray(c_old, dtype=np.float64)
    c_new = np.ascontiguousarray(c_new, dtype=np.float64)
    group = np.ascontiguousarray(group, dtype=np.int64)
    if n_groups == 0:
        members = np.zeros(0, dtype=np.int64)  # no groups: each keeps its heat
    elif len(group) and group.max() >= n_groups:
        raise ValueError(f"redistribute_group_heat: group indices must lie in [-1, {n_groups})")
    elif members is None:
        members = np.flatnonzero(group >= 0)
    # one compiled pass: group -1 keeps its heat, each group its energy (the former array form's sums, in
    # its order: tests/solvers/thermal/test_move_kernel.py)
    return _redistribute_group_heat(t, c_old, c_new, group, n_groups, np.asarray(members, dtype=np.int64))


@njit(cache=True, error_model="numpy")
def _redistribute_group_heat(t, c_old, c_new, group, n_groups, members):
    """:func:`redistribute_group_heat`: each unknown keeps its heat, then each group's ``members`` (in
    input order) the group's heat :math:`\\sum_i C_i^{old} T_i` summed in that order (bincount's),
    fitted by :func:`_fit_group_heat_into`."""
    n = t.shape[0]
    out = np.empty(n)
    for i in range(n):
        out[i] = t[i] * c_old[i] / c_new[i] if c_old[i] > 0 and c_new[i] > 0 else t[i]
    energy = np.zeros(n_groups)
    for i in members:
        energy[group[i]] += c_old[i] * t[i]
    if members.shape[0]:
        _fit_group_heat_into(out, t, c_new, group, energy, members)
    return out


def fit_group_heat(t, capacity, group, energy) -> np.ndarray:
    r"""Temperatures (N,) [K] near ``t`` with each group's heat :math:`\sum_{i \in g} C_i T_i'` equal
    to ``energy[g]`` [J], every one within its group's range of ``t`` widened to hold the group's mean.

    ``t`` (N,) [K], ``capacity`` (N,) [J/K] :math:`C_i \ge 0`, ``group`` (N,) int in
    ``[0, len(energy))``. Steps 1 and 2 of :func:`redistribute_group_heat` with
    :math:`E_g` = ``energy[g]``: the defect :math:`E_g - \sum_i C_i t_i` spread in proportion to
    :math:`C_i`, then contracted towards the mean :math:`\bar T_g = E_g / \sum_i C_i` as far as the
    range :math:`[\min(\min_i t_i, \bar T_g), \max(\max_i t_i, \bar T_g)]` needs. A group without
    capacity keeps its temperatures (and cannot hold heat).
    """
    tg = np.asarray(t, dtype=np.float64)
    cn = np.asarray(capacity, dtype=np.float64)
    g = np.asarray(group, dtype=np.int64)
    energy = np.asarray(energy, dtype=np.float64)
    if len(g) and (g.min() < 0 or g.max() >= len(energy)):
        raise ValueError(f"fit_group_heat: group indices must lie in [0, {len(energy)})")
    out = np.empty(len(tg))
    _fit_group_heat_into(out, tg, cn, g, energy, np.arange(len(tg)))
    return out


@njit(cache=True, error_model="numpy")
def _nan_min(a, b):
    """np.minimum's: NaN if either is."""
    if a != a or b != b:
        return np.nan
    return a if a <= b else b


@njit(cache=True, error_model="numpy")
def _nan_max(a, b):
    """np.maximum's: NaN if either is."""
    if a != a or b != b:
        return np.nan
    return a if a >= b else b


@njit(cache=True, error_model="numpy")
def _fit_group_heat_into(out, tg, cn, g, energy, members):
    """:func:`fit_group_heat` of the unknowns ``members`` (ascending) into ``out`` in one compiled pass per
    stage: the arithmetic of its array form (the sums of ``bincount`` in input order,
    ``np.minimum.at``'s, ``np.clip``'s), bit for bit; the other unknowns keep their values in ``out``."""
    n, n_groups = tg.shape[0], energy.shape[0]
    cap = np.zeros(n_groups)
    heat = np.zeros(n_groups)
    lo = np.full(n_groups, np.inf)
    hi = np.full(n_groups, -np.inf)
    for i in members:
        k = g[i]
        cap[k] += cn[i]
        heat[k] += cn[i] * tg[i]
        lo[k] = _nan_min(lo[k], tg[i])
        hi[k] = _nan_max(hi[k], tg[i])
    mean = np.zeros(n_groups)
    shift = np.zeros(n_groups)
    for k in range(n_groups):
        if cap[k] > 0:
            mean[k] = energy[k] / cap[k]
            shift[k] = (energy[k] - heat[k]) / cap[k]
        lo[k] = _nan_min(lo[k], mean[k])
        hi[k] = _nan_max(hi[k], mean[k])
    # the largest s per group with mean + s (shifted - mean) in [lo, hi] (inf where it does not move)
    s = np.ones(n_groups)
    step = np.empty(n)
    for i in members:
        k = g[i]
        step[i] = (tg[i] + shift[k]) - mean[k]
        room = hi[k] - mean[k] if step[i] > 0 else lo[k] - mean[k]
        ratio = room / step[i] if step[i] != 0 else np.inf
        if ratio == ratio:  # np.clip(ratio, 0, 1): NaN stays NaN
            ratio = min(max(ratio, 0.0), 1.0)
        s[k] = _nan_min(s[k], ratio)
    for i in members:
        k = g[i]
        out[i] = mean[k] + s[k] * step[i] if cap[k] > 0 else tg[i]
