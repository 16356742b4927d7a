"""The compiled assembly of the implicit network's Newton matrix (solvers/hydraulics/vpn/implicit_system.py,
newton_lu.py) against the numpy expressions it replaces, bit for bit (the same sums in the same order):
the Laplacian's diagonal ``bincount(i, g) + bincount(j, g) + bincount(held, gb)`` and the matrix of
``off = dt * (-g)`` on the channel set's pattern."""

import numpy as np

from solvers.hydraulics.vpn.implicit_system import _laplacian_diagonal
from solvers.hydraulics.vpn.newton_pattern import NewtonPattern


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


def test_the_recycled_start_s_basis_is_numpys_reduced_qr():
    # newton_lu._orthonormal_basis (LAPACK's dgeqrf + dorgqr on a Fortran-ordered matrix) against numpy's
    # reduced QR of the same scaled vectors, the basis it replaces: nearly collinear vectors, as the kept
    # solutions of a smoothly moving mesh; 1e-13: round-off of two LAPACK builds (bit-identical with this
    # venv's numpy and scipy, which call the same routines)
    from solvers.hydraulics.vpn.newton_lu import _orthonormal_basis

    rng = np.random.default_rng(8)
    base = rng.normal(size=500)
    vectors = tuple(base * (1.0 + 0.01 * k) + 1e-3 * rng.normal(size=500) for k in range(6))
    scale = rng.uniform(0.5, 2.0, 500)
    expected = np.linalg.qr(np.stack(vectors, axis=1) / scale[:, None])[0]
    got = _orthonormal_basis(vectors, scale)
    assert got.flags["C_CONTIGUOUS"]
    np.testing.assert_allclose(got, expected, rtol=0, atol=1e-13)
    np.testing.assert_allclose(got.T @ got, np.eye(6), rtol=0, atol=1e-13)  # orthonormal (round-off)


def test_a_kept_pattern_serves_only_its_own_channels():
    # NewtonPattern.serves, the network's check before reusing its pattern (implicit._newton_pattern): the same
    # arrays at once, equal copies by their bytes; a changed channel or pore count must rebuild it
    n, i, j, *_ = _network(9)
    i, j = i.astype(np.int64), j.astype(np.int64)
    pattern = NewtonPattern(n, i, j)
    assert pattern.serves(n, i, j) and pattern.serves(n, i.copy(), j.copy())
    moved = j.copy()
    moved[5] = (moved[5] + 1) % n
    assert not pattern.serves(n, i, moved)
    assert not pattern.serves(n + 1, i, j)


def test_the_scaled_data_and_its_comparison_in_one_pass_are_those_of_the_two_calls():
    # NewtonPattern.scaled_data_equal (the refined solve's D J D and "is it the factorised matrix?")
    # against scaled_data and np.array_equal, the calls it replaces: bit for bit, and the comparison
    # false at one changed entry, at a NaN and at another length
    n, i, j, g, hb, gb, rng = _network(10)
    pattern = NewtonPattern(n, i, j)
    J = pattern.laplacian_matrix(1e-7, g, rng.uniform(1e-12, 1e-11, n))
    d = rng.uniform(0.5, 2.0, n)
    expected = pattern.scaled_data(J, d)
    got, equal = pattern.scaled_data_equal(J, d, expected.copy())
    np.testing.assert_array_equal(got, expected)
    assert equal is True
    for k in (0, len(expected) // 2, len(expected) - 1):
        other = expected.copy()
        other[k] = np.nextafter(other[k], np.inf)
        assert pattern.scaled_data_equal(J, d, other)[1] is False
    other = expected.copy()
    other[3] = np.nan
    assert pattern.scaled_data_equal(J, d, other)[1] is False
    assert pattern.scaled_data_equal(J, d, expected[:-1])[1] is False


def test_the_factors_kept_matrix_with_new_data_multiplies_as_a_new_matrix():
    # _Factors.with_data (one kept CSR object whose data is replaced, the recycled start's B Q) against a
    # CSR matrix built from the same data and pattern: the same products bit for bit, call after call
    from scipy import sparse

    from solvers.hydraulics.vpn.newton_lu import _Factors

    n, i, j, g, hb, gb, rng = _network(11)
    pattern = NewtonPattern(n, i, j)
    J = pattern.laplacian_matrix(1e-7, g, rng.uniform(1e-12, 1e-11, n) + _laplacian_diagonal(n, i, j, 1e-7 * g, hb, gb))
    d = 1.0 / np.sqrt(J.diagonal())
    f = _Factors(pattern.scaled(J, d), d)
    Q = rng.normal(size=(n, 6))
    factorised = f.matrix.data.copy()
    for scale in (1.0, 1.5, 0.25):
        data = scale * f.matrix.data * rng.uniform(0.9, 1.1, len(f.matrix.data))
        expected = sparse.csr_matrix((data, f.matrix.indices, f.matrix.indptr), shape=(n, n)) @ Q
        np.testing.assert_array_equal(f.with_data(data) @ Q, expected)
    np.testing.assert_array_equal(f.matrix.data, factorised)  # the factorised matrix itself untouched


def test_a_pattern_s_matrices_are_the_constructor_s_and_independent_of_each_other():
    # NewtonPattern.with_data (a shallow copy of one kept matrix, its data replaced) against scipy's CSR
    # constructor of the same data and pattern, the matrix it replaces: the same arrays, shape, products and
    # diagonal bit for bit; a later matrix of the pattern leaves an earlier one as it was
    from scipy import sparse

    n, i, j, g, hb, gb, rng = _network(12)
    pattern = NewtonPattern(n, i, j)
    first_diagonal = rng.uniform(1e-12, 1e-11, n)
    first = pattern.laplacian_matrix(1e-7, g, first_diagonal)
    kept = first.data.copy()
    second = pattern.laplacian_matrix(3e-7, 2.0 * g, rng.uniform(1e-12, 1e-11, n))
    for m, data in ((first, kept), (second, second.data.copy())):
        expected = sparse.csr_matrix((data, pattern.indices, pattern.indptr), shape=(n, n))
        assert m.format == "csr" and m.shape == expected.shape
        np.testing.assert_array_equal(m.data, expected.data)
        np.testing.assert_array_equal(m.indices, expected.indices)
        np.testing.assert_array_equal(m.indptr, expected.indptr)
        x = rng.normal(size=n)
        np.testing.assert_array_equal(m @ x, expected @ x)
        np.testing.assert_array_equal(m.diagonal(), expected.diagonal())
    assert not np.array_equal(first.data, second.data)
    np.testing.assert_array_equal(first.diagonal(), first_diagonal)  # the diagonal given (no channel joins a pore to itself)
