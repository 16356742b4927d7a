"""The compiled parts of the heat operator's build (solvers/thermal/finite_volume_operator.py)."""

from __future__ import annotations

import numpy as np

from solvers.thermal.finite_volume_operator import cell_heights


def vectorised_heights(nodes, cells):
    """The former array form of cell_heights: 3 V / (largest face area), with numpy's cross products."""
    p = nodes[cells]
    volume = np.abs(np.einsum("ij,ij->i", np.cross(p[:, 1] - p[:, 0], p[:, 2] - p[:, 0]), p[:, 3] - p[:, 0])) / 6.0
    largest = np.zeros(len(cells))
    for a, b, c in ((1, 2, 3), (0, 2, 3), (0, 1, 3), (0, 1, 2)):
        largest = np.maximum(largest, 0.5 * np.linalg.norm(np.cross(p[:, b] - p[:, a], p[:, c] - p[:, a]), axis=1))
    return 3.0 * volume / np.maximum(largest, 1e-300)


def test_the_height_of_a_regular_tetrahedron():
    # edge a: altitude a sqrt(2/3) (every face alike); and of the corner tetrahedron of the unit cube,
    # 3 V / A_max = 3 (1/6) / (sqrt(3)/2) = 1/sqrt(3), the distance of the corner to the slanted face
    a = 2e-3
    nodes = a * np.array([[0, 0, 0], [1, 0, 0], [0.5, np.sqrt(3) / 2, 0], [0.5, np.sqrt(3) / 6, np.sqrt(2 / 3)],
                          [0, 1, 0], [0, 0, 1]])
    cells = np.array([[0, 1, 2, 3], [0, 1, 4, 5]])
    h = cell_heights(nodes, cells)
    assert np.allclose(h, [a * np.sqrt(2 / 3), a / np.sqrt(3)], rtol=1e-14)  # round-off of the formula


def test_the_compiled_heights_are_the_vectorised_ones():
    rng = np.random.default_rng(3)
    nodes = rng.uniform(0.0, 1e-3, (400, 3))
    cells = np.array([rng.choice(400, 4, replace=False) for _ in range(1000)])
    cells[0] = [0, 0, 1, 2]  # degenerate (zero volume): height 0
    h = cell_heights(nodes, cells)
    assert h[0] == 0.0
    assert np.allclose(h, vectorised_heights(nodes, cells), rtol=1e-13, atol=0.0)  # round-off (measured 2.5e-16)
