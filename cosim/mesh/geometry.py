"""Pure geometry of tetrahedral meshes: volumes, centroids, faces, adjacency, channel apertures.

All functions take and return plain numpy arrays (nodes (N, 3) [m], cells (M, 4) int).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numba import njit
from scipy.spatial import cKDTree

#: boundary tags of the specimen box faces, in this order (tag index = position)
BOUNDARY_TAGS = ("xmin", "xmax", "ymin", "ymax", "zmin", "zmax")

# the face opposite local node k of a tetrahedron
_LOCAL_FACES = np.array([[1, 2, 3], [0, 3, 2], [0, 1, 3], [0, 2, 1]])


def tet_signed_volumes(nodes, cells):
    """Signed volumes :math:`V = \\det[x_1 - x_0, x_2 - x_0, x_3 - x_0] / 6` [m^3]: :math:`a \\cdot (b \\times c) / 6`
    with :math:`a, b, c` the edges from node 0, in one compiled pass (at every move of the mesh)."""
    cells = np.asarray(cells)
    out = np.empty(len(cells))
    if len(cells):
        _tet_volumes_kernel(np.ascontiguousarray(nodes, dtype=np.float64), np.ascontiguousarray(cells, dtype=np.int64), out)
    return out


@njit(cache=True)
def _tet_volumes_kernel(x, cells, out):
    """The arithmetic of ``einsum("ij,ij->i", a, np.cross(b, c)) / 6``, the former numpy form: the same products,
    summed in the order numpy's einsum sums three of them, ``(p0 + p2) + p1`` (checked on this build over the
    cells of a 2k-sphere mesh), so that the volumes and the volume rates formed from their differences are
    unchanged to the bit."""
    for m in range(cells.shape[0]):
        out[m] = _tet_volume(x, cells, m)


@njit(cache=True, inline="always")
def _tet_volume(x, cells, m):
    """The signed volume of cell ``m`` in :func:`_tet_volumes_kernel`'s arithmetic (shared with the rates' kernel)."""
    i0, i1, i2, i3 = cells[m, 0], cells[m, 1], cells[m, 2], cells[m, 3]
    a0, a1, a2 = x[i1, 0] - x[i0, 0], x[i1, 1] - x[i0, 1], x[i1, 2] - x[i0, 2]
    b0, b1, b2 = x[i2, 0] - x[i0, 0], x[i2, 1] - x[i0, 1], x[i2, 2] - x[i0, 2]
    c0, c1, c2 = x[i3, 0] - x[i0, 0], x[i3, 1] - x[i0, 1], x[i3, 2] - x[i0, 2]
    return ((a0 * (b1 * c2 - b2 * c1) + a2 * (b0 * c1 - b1 * c0)) + a1 * (b2 * c0 - b0 * c2)) / 6.0


def tet_volumes_and_rates(nodes, cells, old_volumes, dt: float):
    """``(V, (V - V_old) / dt)``: the signed volumes of :func:`tet_signed_volumes` [m^3] and their rates of
    change since ``old_volumes`` over ``dt`` [s] [m^3/s], in one compiled pass (the moving mesh's step)."""
    cells = np.asarray(cells)
    volumes, rates = np.empty(len(cells)), np.empty(len(cells))
    if len(cells):
        _tet_volumes_and_rates_kernel(np.ascontiguousarray(nodes, dtype=np.float64),
                                      np.ascontiguousarray(cells, dtype=np.int64),
                                      np.ascontiguousarray(old_volumes, dtype=np.float64), float(dt), volumes, rates)
    return volumes, rates


@njit(cache=True)
def _tet_volumes_and_rates_kernel(x, cells, old, dt, out, rate):
    """:func:`_tet_volumes_kernel`'s volumes (the same arithmetic) and ``(V - V_old) / dt``."""
    for m in range(cells.shape[0]):
        out[m] = _tet_volume(x, cells, m)
        rate[m] = (out[m] - old[m]) / dt


def orient_positive(nodes, cells):
    """Cells reordered so that every signed volume is >= 0 (swap two nodes where negative)."""
    cells = np.array(cells, dtype=np.int64, copy=True)
    neg = tet_signed_volumes(nodes, cells) < 0
    cells[neg, 2], cells[neg, 3] = cells[neg, 3], cells[neg, 2].copy()
    return cells


def tet_centroids(nodes, cells):
    """Centroids (M, 3) [m]."""
    return nodes[cells].mean(axis=1)


def tet_volume_gradients(nodes, cells):
    """dV/dx of each cell with respect to each of its four nodes, (M, 4, 3) [m^2].

    :math:`\\partial V / \\partial x_k = -\\tfrac{1}{3} A_k n_k`, with :math:`A_k n_k` the
    outward area vector of the face opposite node k. Used for the volume rate
    :math:`\\dot V = \\sum_k \\partial V/\\partial x_k \\cdot \\dot x_k`; one compiled pass
    (:func:`tet_node_gradient`).
    """
    cells = np.ascontiguousarray(cells, dtype=np.int64)
    out = np.empty((len(cells), 4, 3))
    if len(cells):
        _tet_volume_gradients_kernel(np.ascontiguousarray(nodes, dtype=np.float64), cells, out)
    return out


@njit(cache=True)
def tet_node_gradient(x, cells, m, k):
    """dV/dx of cell ``m`` with respect to its local node ``k``: the face (i, j, l) opposite it (``_LOCAL_FACES``),
    outward for a positively oriented cell, gives ``-(x_j - x_i) x (x_l - x_i) / 6`` (the products and order of
    numpy's ``cross``, so the same bits as the former numpy form)."""
    i, j, l = cells[m, _LOCAL_FACES[k, 0]], cells[m, _LOCAL_FACES[k, 1]], cells[m, _LOCAL_FACES[k, 2]]
    a0, a1, a2 = x[j, 0] - x[i, 0], x[j, 1] - x[i, 1], x[j, 2] - x[i, 2]
    b0, b1, b2 = x[l, 0] - x[i, 0], x[l, 1] - x[i, 1], x[l, 2] - x[i, 2]
    return -(a1 * b2 - a2 * b1) / 6.0, -(a2 * b0 - a0 * b2) / 6.0, -(a0 * b1 - a1 * b0) / 6.0


@njit(cache=True)
def _tet_volume_gradients_kernel(x, cells, out):
    for m in range(cells.shape[0]):
        for k in range(4):
            out[m, k, 0], out[m, k, 1], out[m, k, 2] = tet_node_gradient(x, cells, m, k)


def cell_faces(cells):
    """Unique triangular faces and the cells on each side.

    Returns ``faces`` (F, 3) node triples (as in the first cell that has them, oriented outward
    of that cell), ``face_cells`` (F, 2) with the second entry −1 for a boundary face, and
    ``cell_face`` (M, 4): the face opposite each local node.
    """
    m = len(cells)
    tri = cells[:, _LOCAL_FACES].reshape(-1, 3)  # (4M, 3), outward for positive tets
    key = np.sort(tri, axis=1)
    n = int(cells.max()) + 1 if m else 1
    if n ** 3 < 2**63:  # one int64 per face: much faster to sort than rows
        key = (key[:, 0] * n + key[:, 1]) * n + key[:, 2]
        _, first, inverse, counts = np.unique(key, return_index=True, return_inverse=True, return_counts=True)
    else:
        _, first, inverse, counts = np.unique(key, axis=0, return_index=True, return_inverse=True, return_counts=True)
    inverse = inverse.ravel()
    if np.any(counts > 2):
        raise ValueError(f"non-manifold mesh: {int(np.sum(counts > 2))} faces are shared by more than two cells")
    owner = np.arange(4 * m) // 4
    nf = len(first)
    face_cells = np.full((nf, 2), -1, dtype=np.int64)
    face_cells[:, 0] = owner[first]
    second = np.ones(4 * m, dtype=bool)
    second[first] = False
    face_cells[inverse[second], 1] = owner[second]
    return tri[first], face_cells, inverse.reshape(m, 4)


def triangle_area_vectors(nodes, faces):
    """Area vectors ``0.5 (x1 - x0) x (x2 - x0)`` (F, 3) [m^2]; their norms are the face areas."""
    p = nodes[faces]
    return 0.5 * np.cross(p[:, 1] - p[:, 0], p[:, 2] - p[:, 0])


def tag_boundary_faces(nodes, faces, box, rel_tol: float = 1e-9):
    """Tag index into :data:`BOUNDARY_TAGS` of each face lying on a box plane, −1 for the others."""
    box = np.asarray(box, dtype=np.float64).reshape(2, 3)
    tol = rel_tol * float(np.max(box[1] - box[0]))
    p = nodes[faces]  # (F, 3, 3)
    tags = np.full(len(faces), -1, dtype=np.int64)
    for axis in range(3):
        for side in range(2):
            on = np.all(np.abs(p[:, :, axis] - box[side, axis]) <= tol, axis=1)
            tags[on] = 2 * axis + side
    return tags


def channel_geometry(nodes, faces, centroid_a, centroid_b, gamma: float = 1.0):
    """Length, slot gap and slot width of the channels through triangular faces (geometry only:
    the pore network's apertures, and its γ, are :mod:`solvers.hydraulics.apertures`; ``gamma``
    here scales the returned gap and is 1 wherever the mesh calls it).

    A channel joins the centroids of the two cells sharing a face; its length is
    :math:`L = |c_b - c_a|` [m] and its direction :math:`t = (c_b - c_a)/L`.

    3D aperture (the analogue of the paper's eq. 2, :math:`h = \\gamma e \\cos(90^\\circ - \\omega)`):
    the face is projected on the plane normal to :math:`t`; the channel is the slot whose cross
    section has the projected area :math:`A_\\perp = A |n \\cdot t|`, with the projected triangle's
    height over its longest side :math:`\\ell` as the gap:

    .. math:: h = \\gamma \\, 2 A_\\perp / \\ell, \\qquad b = \\ell / 2, \\qquad h_0 b = A_\\perp

    In 2D the face is an edge of length e and its projection normal to the centre line has length
    :math:`e \\sin\\omega = e \\cos(90^\\circ - \\omega)`: eq. 2. On a 2D mesh extruded by a depth
    w much larger than the gap, each edge becomes a rectangle split into two triangles, whose
    channels have gap → :math:`e\\sin\\omega` and widths summing to → w, so the cubic-law
    conductance :math:`\\sum h^3 b` → :math:`(\\gamma e \\sin\\omega)^3 w`: eq. 2 per unit depth.

    Returns ``length`` [m], ``aperture`` h [m] and ``width`` b [m].
    """
    t = centroid_b - centroid_a
    length = np.linalg.norm(t, axis=1)
    t = t / np.maximum(length, 1e-300)[:, None]
    p = nodes[faces]
    # project the three vertices on the plane normal to t
    q = p - np.einsum("fkj,fj->fk", p, t)[:, :, None] * t[:, None, :]
    area_perp = 0.5 * np.linalg.norm(np.cross(q[:, 1] - q[:, 0], q[:, 2] - q[:, 0]), axis=1)
    sides = np.stack(
        [np.linalg.norm(q[:, 1] - q[:, 0], axis=1), np.linalg.norm(q[:, 2] - q[:, 1], axis=1), np.linalg.norm(q[:, 0] - q[:, 2], axis=1)],
        axis=1,
    )
    longest = sides.max(axis=1)
    gap = np.where(longest > 0, 2.0 * area_perp / np.maximum(longest, 1e-300), 0.0)
    return length, gamma * gap, 0.5 * longest


@dataclass(frozen=True)
class GapSearch:
    """Which spheres :func:`pore_gap` searched for each point: ``candidates`` (n, k), the points
    and sphere centres at that time, and ``reach`` (n,), the distance to the farthest candidate
    then (every other sphere's centre was at least that far)."""

    candidates: np.ndarray
    points: np.ndarray
    centres: np.ndarray
    reach: np.ndarray


def pore_gap(points, centres, radii, search: GapSearch | None = None, k: int = 12):
    r"""Local gap of the pore space through each point [m]: the distances to the two nearest sphere
    surfaces, added, :math:`H(x) = d_1 + d_2` with :math:`d = \max(|x - c| - r, 0)`.

    Between two parallel walls H is their distance wherever the point lies, so channels with the
    cubic law at aperture H carry exactly the slot's Poiseuille flow (the lubrication
    approximation); in a tube-like pore of diameter D it gives D, which overestimates the tube's
    conductance by at most 32/12. H depends on the packing only, not on the mesh.

    The ``k`` nearest centres are searched, and the search widened (k doubled for all points)
    while a farther, larger sphere could be nearer. ``search``, from an earlier call, re-measures
    its candidates as the points and spheres move: still exact while no point and sphere have
    moved together by more than the margin ``reach - rmax - d_2`` of the first search; otherwise
    (or for another number of points or spheres) the search is redone. Returns ``(gap, search)``.
    """
    points = np.asarray(points, dtype=np.float64).reshape(-1, 3)
    centres = np.asarray(centres, dtype=np.float64).reshape(-1, 3)
    radii = np.asarray(radii, dtype=np.float64).ravel()
    if len(centres) < 2:
        raise ValueError(f"pore_gap needs at least two spheres, got {len(centres)}")
    rmax = float(radii.max())
    if search is not None and search.points.shape == points.shape and search.centres.shape == centres.shape:
        gap, second, _ = _two_nearest_surfaces(points, centres, radii, search.candidates)
        moved = np.linalg.norm(points - search.points, axis=1) + float(np.max(np.linalg.norm(centres - search.centres, axis=1)))
        if not np.any(search.reach - moved - rmax < second):
            return gap, search
    tree = cKDTree(centres)
    chunks = [_search_chunk(tree, points[s:s + _CHUNK], centres, radii, rmax, min(k, len(centres)))
              for s in range(0, len(points), _CHUNK)]
    width = max((c[1].shape[1] for c in chunks), default=min(k, len(centres)))
    candidates = np.concatenate([np.pad(c[1], ((0, 0), (0, width - c[1].shape[1])), constant_values=-1) for c in chunks]) \
        if chunks else np.zeros((0, width), dtype=np.int64)
    gap = np.concatenate([c[0] for c in chunks]) if chunks else np.zeros(0)
    reach = np.concatenate([c[2] for c in chunks]) if chunks else np.zeros(0)
    return gap, GapSearch(candidates, points.copy(), centres.copy(), reach)


_CHUNK = 1 << 17  # points per KD-tree query (bounds the (n, k) temporaries); rows of chunks
# searched less widely are padded with -1, which the kernels skip


def _search_chunk(tree, points, centres, radii, rmax, k):
    """Gap, candidates and reach of one chunk of points, widening k until exact."""
    while True:
        candidates = np.asarray(tree.query(points, k=k)[1]).reshape(len(points), k)
        gap, second, farthest = _two_nearest_surfaces(points, centres, radii, candidates)
        # exact unless an unsearched sphere (centre beyond the k-th, radius <= rmax) is nearer
        # than the second-nearest surface found
        if k == len(centres) or not np.any(farthest - rmax < second):
            return gap, candidates, farthest
        k = min(2 * k, len(centres))


def nearest_sphere(points, centres, radii):
    """The sphere whose surface is nearest to each point (n,) and that distance, clipped at 0 (n,) [m]
    (0: inside a sphere, and the sphere is then one that contains it); exact, searched as :func:`pore_gap`."""
    points = np.asarray(points, dtype=np.float64).reshape(-1, 3)
    centres = np.asarray(centres, dtype=np.float64).reshape(-1, 3)
    radii = np.asarray(radii, dtype=np.float64).ravel()
    if len(centres) == 1:
        return np.zeros(len(points), dtype=np.int64), np.maximum(np.linalg.norm(points - centres[0], axis=1) - radii[0], 0.0)
    _, search = pore_gap(points, centres, radii)
    first, _, _, nearest = _surfaces(points, centres, radii, search.candidates)
    return nearest, first


@njit(cache=True, error_model="numpy")
def _surfaces_kernel(points, centres, radii, candidates, first, second, farthest, nearest):
    for p in range(points.shape[0]):
        d1 = d2 = np.inf
        far = 0.0
        arg = -1
        for k in range(candidates.shape[1]):
            c = candidates[p, k]
            if c < 0:
                continue
            dc = np.sqrt((points[p, 0] - centres[c, 0]) ** 2 + (points[p, 1] - centres[c, 1]) ** 2
                         + (points[p, 2] - centres[c, 2]) ** 2)
            far = max(far, dc)
            d = max(dc - radii[c], 0.0)
            if d < d1:
                d1, d2, arg = d, d1, c
            elif d < d2:
                d2 = d
        first[p], second[p], farthest[p], nearest[p] = d1, d2, far, arg


def _surfaces(points, centres, radii, candidates):
    """Over ``candidates`` (n, k): the nearest and second-nearest surface distances d_1, d_2
    (clipped at 0), the farthest candidate's centre distance, and the nearest sphere (n,)."""
    n = len(points)
    first, second, farthest, nearest = np.empty(n), np.empty(n), np.empty(n), np.empty(n, dtype=np.int64)
    _surfaces_kernel(points, centres, radii, np.ascontiguousarray(candidates, dtype=np.int64),
                     first, second, farthest, nearest)
    return first, second, farthest, nearest


def _two_nearest_surfaces(points, centres, radii, candidates):
    """``d_1 + d_2`` and ``d_2`` over ``candidates`` (n, k), and the farthest candidate's centre distance (n,)."""
    first, second, farthest, _ = _surfaces(points, centres, radii, candidates)
    return first + second, second, farthest


def structured_box_cells(shape):
    """Cells of a box grid of ``shape = (nx, ny, nz)`` hexahedra, each split into six tetrahedra
    (Kuhn split; conforming across hexahedra). Node index of grid point (i, j, k) is
    ``(i * (ny + 1) + j) * (nz + 1) + k``."""
    nx, ny, nz = shape

    def nid(i, j, k):
        return (i * (ny + 1) + j) * (nz + 1) + k

    i, j, k = (a.ravel() for a in np.meshgrid(np.arange(nx), np.arange(ny), np.arange(nz), indexing="ij"))
    corner = [nid(i + (c >> 2 & 1), j + (c >> 1 & 1), k + (c & 1)) for c in range(8)]  # c = 4 dx + 2 dy + dz
    # the six tetrahedra of the Kuhn split along the main diagonal 0 -> 7
    paths = [(4, 6), (4, 5), (2, 6), (2, 3), (1, 5), (1, 3)]
    tets = [np.stack([corner[0], corner[a], corner[b], corner[7]], axis=1) for a, b in paths]
    return np.concatenate(tets)
