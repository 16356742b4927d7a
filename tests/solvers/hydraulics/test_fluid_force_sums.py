"""The compiled sums of the fluid forces (:func:`solvers.hydraulics.vpn.network.add_by_owner`) against
the ``np.bincount`` per axis they replace (bit for bit: the same sums in the same order), and the row
parts of the split solve (:func:`solvers.thermal.split_solve.row_contraction`) against scipy's
``diagonal()`` and ``|A| @ ones``."""

import numpy as np
import scipy.sparse as sp

from solvers.hydraulics.vpn.network import add_by_owner
from solvers.thermal.split_solve import row_contraction


def test_add_by_owner_equals_bincount_per_axis():
    rng = np.random.default_rng(1)
    n = 40
    owner = rng.integers(0, n + 5, 3000)  # some beyond the particles: dropped, as bincount(...)[:n] drops them
    w = rng.normal(size=(3000, 3)) * 10.0 ** rng.uniform(-8, 3, (3000, 1))
    start = rng.normal(size=(n, 3))
    expected = start.copy()
    for a in range(3):
        expected[:, a] += np.bincount(owner, weights=w[:, a], minlength=n)[:n]
    got = start.copy()
    add_by_owner(got, owner.astype(np.int64), w)
    assert np.array_equal(got, expected)
    wrong = start.copy()
    add_by_owner(wrong, owner.astype(np.int64), w[:, ::-1].copy())  # axes swapped: must be seen
    assert not np.array_equal(wrong, expected)


def test_row_contraction_equals_scipys_diagonal_and_row_sums():
    rng = np.random.default_rng(2)
    n = 80
    a = sp.random(n, n, density=0.1, random_state=rng, format="coo") + sp.diags(rng.uniform(1.0, 2.0, n))
    a = sp.coo_matrix(a)
    # duplicates (summed by scipy's diagonal() and kept apart in |A| @ ones) and a zero diagonal
    rows = np.concatenate([a.row, [3, 3, 7]])
    cols = np.concatenate([a.col, [3, 5, 7]])
    vals = np.concatenate([a.data, [-0.25, 0.5, 0.0]])
    m = sp.csr_matrix((vals, (rows, cols)), shape=(n, n))
    m.data[m.indptr[11]:m.indptr[12]][m.indices[m.indptr[11]:m.indptr[12]] == 11] = 0.0
    diag = np.abs(m.diagonal())
    off = sp.csr_matrix((np.abs(m.data), m.indices, m.indptr), shape=m.shape) @ np.ones(n) - diag
    with np.errstate(divide="ignore", invalid="ignore"):
        expected = np.where(diag > 0, off / np.where(diag > 0, diag, 1.0), np.inf)
    got = row_contraction(m)
    assert np.array_equal(got, expected)
    assert np.isinf(got[11])


def test_channel_shear_equals_the_owner_sums_per_group_and_side():
    # add_channel_shear (one compiled pass, both contact sides at once) against add_by_owner per face-node group
    # and per contact side of the shear (P_i - P_j) h b along each channel's direction (particle_fluid_forces'
    # sums), bit for bit; some owners beyond the particles (the box's): dropped
    from solvers.hydraulics.vpn.network import add_channel_shear

    rng = np.random.default_rng(2)
    n, v, n_face, k = 30, 50, 200, 300
    c = n_face + k
    i, j = rng.integers(0, v, c), rng.integers(0, v, c)
    P, h, b = rng.normal(1e5, 3e4, v), rng.uniform(1e-7, 1e-4, c), rng.uniform(1e-4, 1e-3, c)
    direction = rng.normal(size=(c, 3))
    groups = [np.sort(rng.choice(n_face, 120, replace=False)) for _ in range(3)]
    owners = [rng.integers(0, n + 3, 120) for _ in range(3)]
    shares = [rng.uniform(0.3, 1.0, 120) for _ in range(3)]
    pair0, pair1 = rng.integers(0, n + 3, k), rng.integers(0, n + 3, k)
    shear = ((P[i] - P[j]) * h * b)[:, None] * direction
    expected = np.zeros((n, 3))
    for sel, owner, share in zip(groups, owners, shares):
        add_by_owner(expected, owner, shear[sel] * share[:, None])
    for pair in (pair0, pair1):
        add_by_owner(expected, pair, 0.5 * shear[n_face:])
    starts = np.array([0, 120, 240, 360], dtype=np.int64)
    got = np.zeros((n, 3))
    add_channel_shear(got, P, i, j, h, b, direction, n_face, np.concatenate(groups), np.concatenate(owners),
                      np.concatenate(shares), starts, pair0, pair1)
    assert np.array_equal(got, expected)


def test_channel_shear_in_rows_of_one_sphere_equals_the_owner_sums():
    # the network's contact channels come in rows of one sphere pair (a contact sheet's channels; pair0
    # sorted): add_channel_shear holds a sphere's running sum over its row in registers. Expected: the
    # owner sums of add_by_owner per side (the np.bincount per axis of particle_fluid_forces, the test
    # above) bit for bit, with rows broken by box owners (>= n, dropped), pair1 rows that come back after
    # others (the register flushed and reloaded), and rows of one owner on both sides
    from solvers.hydraulics.vpn.network import add_channel_shear

    rng = np.random.default_rng(4)
    n, v, n_face = 25, 60, 40
    pair0 = np.repeat(np.arange(n + 2), rng.integers(1, 9, n + 2))  # sorted, two box owners last
    pair1 = rng.integers(0, n + 2, len(pair0))
    for start in range(0, len(pair1) - 4, 7):
        pair1[start:start + 4] = pair1[start]  # rows of one sphere on the other side, too
    pair1[::11] = n + 1  # a box owner inside rows
    k = len(pair0)
    c = n_face + k
    i, j = rng.integers(0, v, c), rng.integers(0, v, c)
    P, h, b = rng.normal(1e5, 3e4, v), rng.uniform(1e-7, 1e-4, c), rng.uniform(1e-4, 1e-3, c)
    direction = rng.normal(size=(c, 3))
    sel = np.sort(rng.choice(n_face, 30, replace=False))
    owner, share = rng.integers(0, n, 30), rng.uniform(0.3, 1.0, 30)
    shear = ((P[i] - P[j]) * h * b)[:, None] * direction
    expected = np.zeros((n, 3))
    add_by_owner(expected, owner, shear[sel] * share[:, None])
    for pair in (pair0, pair1):
        add_by_owner(expected, pair, 0.5 * shear[n_face:])
    got = np.zeros((n, 3))
    add_channel_shear(got, P, i, j, h, b, direction, n_face, sel, owner, share, np.array([0, 30], dtype=np.int64),
                      pair0.astype(np.int64), pair1.astype(np.int64))
    assert np.array_equal(got, expected)
    assert np.abs(expected).max() > 0  # the rows carry shear
