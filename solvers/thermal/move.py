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


def redistribute_group_heat(t, c_old, c_new, group, n_groups: int) -> np.ndarray:
    r"""Temperatures (N,) [K] after a move: each group's heat kept, each in its group's old range.

    ``t`` (N,) [K] the temperatures before the move at the capacities ``c_old`` (N,) [J/K];
    ``c_new`` (N,) [J/K] the capacities after it; ``group`` (N,) int in [0, n_groups) or -1 (a group
    of its own).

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
    t = np.asarray(t, dtype=np.float64)
    c_old = np.asarray(c_old, dtype=np.float64)
    c_new = np.asarray(c_new, dtype=np.float64)
    group = np.asarray(group)
    keep = (c_old > 0) & (c_new > 0)
    out = np.where(keep, t * c_old / np.where(keep, c_new, 1.0), t)  # group -1: each keeps its heat
    grouped = group >= 0
    if not np.any(grouped) or n_groups == 0:
        return out
    g = group[grouped]
    energy = np.bincount(g, weights=c_old[grouped] * t[grouped], minlength=n_groups)
    out[grouped] = fit_group_heat(t[grouped], c_new[grouped], g, energy)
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
    g = np.asarray(group)
    energy = np.asarray(energy, dtype=np.float64)
    n_groups = len(energy)
    cap = np.bincount(g, weights=cn, minlength=n_groups)
    held = cap > 0
    mean = np.where(held, energy / np.where(held, cap, 1.0), 0.0)
    defect = energy - np.bincount(g, weights=cn * tg, minlength=n_groups)
    shifted = tg + np.where(held, defect / np.where(held, cap, 1.0), 0.0)[g]
    lo = np.full(n_groups, np.inf)
    hi = np.full(n_groups, -np.inf)
    np.minimum.at(lo, g, tg)
    np.maximum.at(hi, g, tg)
    lo, hi = np.minimum(lo, mean), np.maximum(hi, mean)
    # the largest s per unknown with mean + s (shifted - mean) in [lo, hi] (inf where it does not move)
    step = shifted - mean[g]
    room = np.where(step > 0, hi[g] - mean[g], lo[g] - mean[g])
    moving = step != 0
    ratio = np.where(moving, room / np.where(moving, step, 1.0), np.inf)
    s = np.ones(n_groups)
    np.minimum.at(s, g, np.clip(ratio, 0.0, 1.0))
    return np.where(held[g], mean[g] + s[g] * step, tg)
