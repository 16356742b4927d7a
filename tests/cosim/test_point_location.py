"""Point location on the shared mesh (cosim/mesh/remap.py find_cells / locate_points) and the
remap's count of samples that lie in no cell of the other mesh.

Expected cells come from the structured mesh's layout: a box of n^3 cubes, six tetrahedra each
(SharedMesh.structured_box), so a point strictly inside cube (i, j, k) = floor(x / h) lies in a
cell whose centroid is in that cube.
"""

import numpy as np
import pytest

from cosim.mesh import SharedMesh
from cosim.mesh.remap import Remap, find_cells, locate_points

N, H = 5, 1e-3  # cubes per side, cube size [m]


@pytest.fixture(scope="module")
def box():
    return SharedMesh.structured_box([[0, 0, 0], [N * H] * 3], (N, N, N), solid=False)


def _cube(x):
    return np.floor(np.asarray(x) / H).astype(int)


def test_points_inside_are_found_in_their_cube(box):
    rng = np.random.default_rng(0)
    points = rng.uniform(0.0, N * H, size=(2000, 3))
    cells = find_cells(box, points)
    assert np.all(cells >= 0)
    np.testing.assert_array_equal(_cube(box.centroids[cells]), _cube(points))


def test_the_search_widens_beyond_the_first_candidates(box):
    """With one candidate (the nearest centroid) about half the points are not in that cell; the
    widened search still finds each one's own cell (the old nearest-centroid fallback would not)."""
    rng = np.random.default_rng(1)
    points = rng.uniform(0.0, N * H, size=(2000, 3))
    cells = find_cells(box, points, candidates=1)
    nearest = find_cells(box, box.centroids[cells], candidates=1)  # a centroid's nearest is its own cell
    assert np.all(cells >= 0)
    np.testing.assert_array_equal(cells, find_cells(box, points))
    np.testing.assert_array_equal(nearest, cells)
    from scipy.spatial import cKDTree

    _, first = cKDTree(box.centroids).query(points)
    assert np.mean(first != cells) > 0.1  # the case the widening is for (measured 0.23)


def test_points_on_faces_edges_and_corners_are_found(box):
    """Grid nodes and face centres lie on shared faces (barycentric coordinates 0 up to round-off):
    found within FACE_TOLERANCE, in a cell that has the point on its boundary."""
    g = np.linspace(0.0, N * H, N + 1)
    nodes = np.stack(np.meshgrid(g, g, g, indexing="ij"), axis=-1).reshape(-1, 3)
    low = (nodes[:, 0] < N * H) & (nodes[:, 1] < N * H)
    faces = nodes[low] + [0.5 * H, 0.5 * H, 0.0]  # centres of the cubes' z faces
    points = np.concatenate([nodes, faces])
    cells = find_cells(box, points)
    assert np.all(cells >= 0)
    corners = box.nodes[box.cells[cells]]  # (n, 4, 3): the point lies within each cell's bounding box
    assert np.all(points >= corners.min(axis=1) - 1e-15) and np.all(points <= corners.max(axis=1) + 1e-15)
    # the same points pushed 1e-9 m (1e-6 of a cell) outside the box are misses: the tolerance is
    # 1e-10 in barycentric units, 1e-13 m here
    outside = nodes[nodes[:, 2] == 0.0] - [0.0, 0.0, 1e-9]
    assert np.all(find_cells(box, outside) == -1)


def test_a_point_outside_the_mesh_is_a_counted_miss(box):
    points = np.array([[0.5 * H, 0.5 * H, 0.5 * H], [-H, 0.0, 0.0], [0.5 * H, 0.5 * H, (N + 1) * H]])
    cells = find_cells(box, points)
    assert cells[0] >= 0 and cells[1] == -1 and cells[2] == -1
    with pytest.raises(ValueError, match=r"2 of 3 points lie in no cell of the mesh \(the first at \(-0.001, 0, 0\) m\)"):
        locate_points(box, points)


def test_remap_counts_samples_in_no_cell_and_still_keeps_totals(box):
    """A mesh of the same box has no misses; one grown 10% about the centre sticks out of the new
    box, and its samples there (about 1 - 1/1.1^3 = 25% of them) are counted, yet totals are kept."""
    other = SharedMesh.structured_box([[0, 0, 0], [N * H] * 3], (3, 3, 3), solid=False)
    same = Remap(other, box, samples=8)
    assert same.misses.total == 0
    centre = 0.5 * N * H
    grown = SharedMesh(centre + 1.1 * (other.nodes - centre), other.cells, other.cell_kind, other.cell_particle,
                       [[centre - 1.1 * centre] * 3, [centre + 1.1 * centre] * 3])
    remap = Remap(grown, box, samples=8)
    share = remap.misses.old_in_new / remap.misses.old_samples
    assert share == pytest.approx(1 - 1 / 1.1**3, abs=0.03)  # Monte-Carlo share of 8 x 162 samples
    assert remap.misses.new_in_old == 0  # the grown mesh covers the box
    energy = np.random.default_rng(2).random(grown.n_cells)
    assert remap.cells_extensive(energy).sum() == pytest.approx(energy.sum(), rel=1e-12)  # round-off
