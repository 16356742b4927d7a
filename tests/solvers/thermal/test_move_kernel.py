"""The compiled fit of solvers/thermal/move.py (fit_group_heat) against its former array form.

Expected values: the vectorised numpy form of fit_group_heat before it was compiled (main 3db29f5,
copied below); the compiled pass adds the same terms in the same order (bincount's input order) and
takes the same minima and maxima, so the temperatures must be equal bit for bit (``tobytes``, no
tolerance). Inputs: random groups with energy defects of both signs (some contracted towards their
mean), a group without capacity and an unmoved cell.
"""

import numpy as np
import pytest

from solvers.thermal.move import fit_group_heat, redistribute_group_heat


def _fit_array(t, capacity, group, energy):
    tg, cn, g = np.asarray(t, float), np.asarray(capacity, float), np.asarray(group)
    n_groups = len(energy)
    cap = np.bincount(g, weights=cn, minlength=n_groups)
    held = cap > 0
    mean = np.where(held, energy / np.where(held, cap, 1.0), 0.0)
    defect = energy - np.bincount(g, weights=cn * tg, minlength=n_groups)
    shifted = tg + np.where(held, defect / np.where(held, cap, 1.0), 0.0)[g]
    lo, hi = np.full(n_groups, np.inf), np.full(n_groups, -np.inf)
    np.minimum.at(lo, g, tg)
    np.maximum.at(hi, g, tg)
    lo, hi = np.minimum(lo, mean), np.maximum(hi, mean)
    step = shifted - mean[g]
    room = np.where(step > 0, hi[g] - mean[g], lo[g] - mean[g])
    moving = step != 0
    ratio = np.where(moving, room / np.where(moving, step, 1.0), np.inf)
    s = np.ones(n_groups)
    np.minimum.at(s, g, np.clip(ratio, 0.0, 1.0))
    return np.where(held[g], mean[g] + s[g] * step, tg)


@pytest.mark.parametrize("seed", range(5))
def test_fit_group_heat_equals_the_array_form_bit_for_bit(seed):
    rng = np.random.default_rng(seed)
    n, n_groups = 400, 37
    t = rng.uniform(290.0, 330.0, n)
    group = rng.integers(0, n_groups, n)
    capacity = rng.uniform(1e-4, 1e-2, n)
    capacity[group == 5] = 0.0  # a group without capacity keeps its temperatures
    t[group == 7] = 300.0  # a uniform group
    # energies: the current heat plus defects of both signs, some past the group's range
    heat = np.bincount(group, weights=capacity * t, minlength=n_groups)
    energy = heat * (1.0 + rng.normal(0.0, 0.05, n_groups))
    got, ref = fit_group_heat(t, capacity, group, energy), _fit_array(t, capacity, group, energy)
    assert got.tobytes() == ref.tobytes()
    # and through redistribute_group_heat (spheres grouped, pores on their own)
    c_new = capacity * rng.uniform(0.9, 1.1, n)
    grouped = np.where(rng.random(n) < 0.7, group, -1)
    out = redistribute_group_heat(t, capacity, c_new, grouped, n_groups)
    keep = (capacity > 0) & (c_new > 0)
    ref = np.where(keep, t * capacity / np.where(keep, c_new, 1.0), t)
    m = grouped >= 0
    ref[m] = _fit_array(t[m], c_new[m], grouped[m], np.bincount(grouped[m], weights=capacity[m] * t[m], minlength=n_groups))
    assert out.tobytes() == ref.tobytes()


def test_a_group_index_out_of_range_is_refused():
    with pytest.raises(ValueError, match="group indices"):
        fit_group_heat(np.ones(3), np.ones(3), np.array([0, 1, 3]), np.ones(3))


def _redistribute_array(t, c_old, c_new, group, n_groups):
    """redistribute_group_heat's array form before its compiled pass (b91b23d)."""
    keep = (c_old > 0) & (c_new > 0)
    out = np.where(keep, t * c_old / np.where(keep, c_new, 1.0), t)
    grouped = group >= 0
    if not np.any(grouped) or n_groups == 0:
        return out
    g = group[grouped]
    energy = np.bincount(g, weights=c_old[grouped] * t[grouped], minlength=n_groups)
    out[grouped] = _fit_array(t[grouped], c_new[grouped], g, energy)
    return out


@pytest.mark.parametrize("seed", range(3))
def test_redistribute_group_heat_equals_its_array_form_bit_for_bit(seed):
    # the one compiled pass over all unknowns against the former masks, bincount and fit on the grouped ones
    rng = np.random.default_rng(10 + seed)
    n, n_groups = 500, 23
    t = rng.uniform(290.0, 330.0, n)
    c_old = rng.uniform(1e-4, 1e-2, n)
    c_new = c_old * rng.uniform(0.8, 1.2, n)
    c_old[3], c_new[4], c_new[5] = 0.0, 0.0, np.nan  # no capacity before, after, none known: the temperature stays
    group = np.where(rng.random(n) < 0.6, rng.integers(0, n_groups, n), -1)
    for g, k in ((group, n_groups), (np.full(n, -1), n_groups), (group, 0)):  # (no groups: each keeps its heat)
        out = redistribute_group_heat(t, c_old, c_new, g, k)
        assert out.tobytes() == _redistribute_array(t, c_old, c_new, g, k).tobytes()
        kept = redistribute_group_heat(t, c_old, c_new, g, k, np.flatnonzero(g >= 0))  # the members kept by the caller
        assert kept.tobytes() == out.tobytes()
    with pytest.raises(ValueError, match="group indices"):
        redistribute_group_heat(t, c_old, c_new, np.where(group == 0, n_groups, group), n_groups)
