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


def _brute_force_cells(mesh, points, tolerance=1e-10):
    """Reference: every cell tested; of the cells holding a point, the one of nearest centroid, else -1."""
    p = mesh.nodes[mesh.cells]
    inv = np.linalg.inv(np.transpose(p[:, 1:] - p[:, :1], (0, 2, 1)))
    lam = np.einsum("mij,nmj->nmi", inv, points[:, None, :] - p[None, :, 0])
    inside = (lam >= -tolerance).all(axis=2) & (lam.sum(axis=2) <= 1 + tolerance)
    d = np.linalg.norm(points[:, None, :] - mesh.centroids[None], axis=2)
    d = np.where(inside, d, np.inf)
    return np.where(inside.any(axis=1), d.argmin(axis=1), -1)


def test_points_outside_a_moved_mesh_get_the_cell_they_got_before():
    """A structured box whose interior nodes are jittered (cells of unequal shape) and whose top nodes
    are pushed 0.5% of a cube inwards, leaving a thin layer of the box in no cell, like the sliver
    cells of a remeshed bar that the moved old mesh does not cover. Points inside, in that layer and
    beyond it are located as a test of every cell locates them (the bounding-sphere cut-off drops no
    cell that holds a point), and a miss still goes to the cell of nearest centroid (nearest_cells)."""
    from cosim.mesh.remap import nearest_cells

    mesh = SharedMesh.structured_box([[0, 0, 0], [N * H] * 3], (N, N, N), solid=False)
    rng = np.random.default_rng(3)
    nodes = mesh.nodes.copy()
    interior = np.all((nodes > 1e-12) & (nodes < N * H - 1e-12), axis=1)
    nodes[interior] += rng.uniform(-0.2 * H, 0.2 * H, size=(int(interior.sum()), 3))
    nodes[np.isclose(nodes[:, 2], N * H), 2] -= 0.005 * H
    moved = SharedMesh(nodes, mesh.cells, mesh.cell_kind, mesh.cell_particle, mesh.box)
    points = np.concatenate([rng.uniform(0.0, (N - 0.01) * H, size=(600, 3)),
                             np.column_stack([rng.uniform(0.0, N * H, size=(200, 2)),
                                              N * H - rng.uniform(0.0, 0.004 * H, size=200)])])
    cells = find_cells(moved, points)
    expected = _brute_force_cells(moved, points)
    np.testing.assert_array_equal(cells, expected)
    outside = cells < 0
    assert outside[600:].all() and not outside[:600].any()  # the layer is a miss, the rest is found
    assigned, misses = nearest_cells(moved, points, cells)
    from scipy.spatial import cKDTree

    _, nearest = cKDTree(moved.centroids).query(points[outside])
    assert misses == outside.sum()
    np.testing.assert_array_equal(assigned[outside], nearest)
