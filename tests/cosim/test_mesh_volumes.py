"""Signed tetrahedron volumes (cosim/mesh/geometry.py ``tet_signed_volumes``, a compiled pass at every
move of the mesh) against the determinant :math:`V = \\det[x_1 - x_0, x_2 - x_0, x_3 - x_0] / 6`
computed by LAPACK (``numpy.linalg.det``) and against closed forms."""

import numpy as np

from cosim.mesh.geometry import orient_positive, tet_signed_volumes


def test_the_unit_tetrahedron_and_its_mirror():
    x = np.array([[0.0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1]])
    # V = 1/6 for the right-handed corner tetrahedron, -1/6 with two nodes swapped (closed form)
    # exact: the products are 0 or 1, the one rounding is the division by 6, the same as 1 / 6's
    assert np.array_equal(tet_signed_volumes(x, np.array([[0, 1, 2, 3], [0, 2, 1, 3]])), [1 / 6, -1 / 6])


def test_random_tetrahedra_against_the_determinant():
    rng = np.random.default_rng(3)
    x = rng.normal(size=(400, 3)) * 1e-3 + 5e-3  # mm-sized cells away from the origin, as a specimen's
    cells = np.array([rng.choice(400, 4, replace=False) for _ in range(2000)])
    p = x[cells]
    expected = np.linalg.det(np.stack([p[:, 1] - p[:, 0], p[:, 2] - p[:, 0], p[:, 3] - p[:, 0]], axis=1)) / 6.0
    got = tet_signed_volumes(x, cells)
    scale = np.abs(expected).max()
    # two orders of the same 3 x 3 products (LU against the triple product): round-off of ~10 products of
    # coordinates differences, ~1e-15 of the largest volume
    assert np.abs(got - expected).max() < 1e-13 * scale
    assert np.array_equal(np.sign(got[np.abs(expected) > 1e-12 * scale]), np.sign(expected[np.abs(expected) > 1e-12 * scale]))


def test_a_cube_split_into_six_tetrahedra_sums_to_its_volume():
    # the Kuhn split of the cube [0, 2] x [0, 3] x [0, 5]: six tetrahedra along the main diagonal 0-7
    corners = np.array([[i, j, k] for i in (0, 2) for j in (0, 3) for k in (0, 5)], dtype=float)
    paths = [(4, 6), (4, 5), (2, 6), (2, 3), (1, 5), (1, 3)]
    cells = orient_positive(corners, np.array([[0, a, b, 7] for a, b in paths]))
    v = tet_signed_volumes(corners, cells)
    assert np.all(v > 0)
    assert v.sum() == np.float64(2 * 3 * 5)  # 6 volumes of 5 each, exact in binary
    assert len(tet_signed_volumes(corners, np.empty((0, 4), dtype=np.int64))) == 0
