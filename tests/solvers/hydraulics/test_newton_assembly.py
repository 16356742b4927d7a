"""The compiled assembly of the implicit network's Newton matrix (solvers/hydraulics/vpn/implicit_system.py,
newton_lu.py) against the numpy expressions it replaces, bit for bit (the same sums in the same order):
the Laplacian's diagonal ``bincount(i, g) + bincount(j, g) + bincount(held, gb)`` and the matrix of
``off = dt * (-g)`` on the channel set's pattern."""

import numpy as np

from solvers.hydraulics.vpn.implicit_system import _laplacian_diagonal
from solvers.hydraulics.vpn.newton_lu import NewtonPattern


def _network(seed=6, n=80, c=400, held=30):
    rng = np.random.default_rng(seed)
    i, j = rng.integers(0, n, c), rng.integers(0, n, c)
    keep = i != j
    g = 10.0 ** rng.uniform(-15, -9, c)  # contact and face channels' conductances, 6 decades apart
    return n, i[keep], j[keep], g[keep], rng.integers(0, n, held), rng.uniform(1e-12, 1e-10, held), rng


def test_the_laplacian_diagonal_is_the_bincount_sum():
    n, i, j, g, hb, gb, _ = _network()
    expected = np.bincount(i, g, n) + np.bincount(j, g, n) + np.bincount(hb, gb, n)
    np.testing.assert_array_equal(_laplacian_diagonal(n, i, j, g, hb, gb), expected)


def test_the_newton_matrix_of_the_conductances_is_the_one_of_the_off_diagonal():
    n, i, j, g, hb, gb, rng = _network(7)
    pattern = NewtonPattern(n, i, j)  # parallel channels (repeated pairs) included: summed
    diagonal = rng.uniform(1e-12, 1e-11, n)
    dt = 1.3e-7
    expected = pattern.matrix(dt * (-g), diagonal)
    got = pattern.laplacian_matrix(dt, g, diagonal)
    np.testing.assert_array_equal(got.indptr, expected.indptr)
    np.testing.assert_array_equal(got.indices, expected.indices)
    np.testing.assert_array_equal(got.data, expected.data)
