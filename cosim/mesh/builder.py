"""Build the shared mesh from a sphere packing (DESIGN.md §1, "The shared mesh — one way that works").

Points: the sphere centres; a Fibonacci lattice of ``resolution`` points on each sphere surface,
kept where it lies inside no other sphere; points on the circles where two overlapping spheres
intersect (they trace the contact surfaces); the box corners and a grid on the box faces; and
(``pore_points``, default) a jittered grid at the surface spacing in the pore space, at least half
a spacing from every sphere, each riding on its nearest sphere. Without pore points the cells
across a pore span it from surface to surface however fine the surfaces are sampled, so refining
the resolution makes them flatter, not smaller (the pore network's permeability then does not
converge; see tests/solvers/hydraulics/test_vpn_permeability.py). A
Delaunay tetrahedralisation of these points (scipy/qhull) fills the box exactly. A cell is SOLID,
owned by the sphere of smallest power distance ``|x - c|^2 - r^2`` among those containing its
centroid, or FLUID if none does, so that the contact surface of two spheres is their radical plane.
The contact channels (:mod:`cosim.mesh.contacts`) are built on the finished mesh.
Slivers are avoided by point placement: points closer than a quarter of the sample spacing are
merged, contact-circle samples are moved off their common plane by a random small offset (no four
coplanar), flat cells of coplanar box-face points are dropped (they lie on the box surface), and no
point lies between a box face and a margin of 0.1 spacing inside it: surface, circle and pore samples
there are left to the face grid, and a sphere centre there (a cut sphere's, once the motion has moved
it off its face) is placed on the face.
"""

from __future__ import annotations

import functools
import logging

import numpy as np
from scipy.spatial import ConvexHull, Delaunay, cKDTree

from cosim.mesh import geometry as geo
from cosim.mesh.contacts import attach_contact_channels
from cosim.mesh.shared_mesh import FLUID, SOLID, SharedMesh, quaternion_to_matrix
from cosim.sphere_volumes import overlapping_pairs

log = logging.getLogger(__name__)

#: default surface points per sphere: solid volume within 1% of the union of the spheres, and a
#: 10,000-sphere mesh in 16-18 s here (24 points: 0.2% and 21-34 s; see BENCHMARKS.md)
DEFAULT_RESOLUTION = 16
#: contact-circle samples sit up to this fraction of the sample spacing off the radical plane
CIRCLE_OFFSET = 0.1


def fibonacci_sphere(n: int) -> np.ndarray:
    """``n`` nearly uniform unit vectors (Fibonacci lattice), (n, 3)."""
    k = np.arange(n) + 0.5
    z = 1.0 - 2.0 * k / n
    phi = np.pi * (1.0 + 5.0**0.5) * k
    s = np.sqrt(1.0 - z * z)
    return np.stack([s * np.cos(phi), s * np.sin(phi), z], axis=1)


@functools.lru_cache(maxsize=64)
def surface_radius_factor(n: int) -> float:
    """Factor by which the surface samples are placed outside the sphere so that their convex hull
    (the polyhedron the mesh makes of the sphere) has the sphere's volume: ``(V_sphere / V_hull)^(1/3)``."""
    hull = ConvexHull(fibonacci_sphere(n))
    return float((4.0 / 3.0 * np.pi / hull.volume) ** (1.0 / 3.0))


def random_rotations(n: int, rng) -> np.ndarray:
    """``n`` uniformly random rotation matrices (n, 3, 3): quaternions of four normal deviates each,
    normalised (uniform on the unit 3-sphere, hence Haar-uniform rotations; the draw order of
    ``rng`` keeps meshes reproducible from their seed) and turned into matrices by scipy's Rotation."""
    q = rng.normal(size=(n, 4))
    q /= np.linalg.norm(q, axis=1, keepdims=True)
    return quaternion_to_matrix(q)


def _inside_other_sphere(points, owner, centres, radii, tree, rmax, shrink=1e-9, also=None):
    """True where a point lies strictly inside a sphere other than ``owner`` (and ``also``, if given)."""
    also = owner if also is None else also
    inside = np.zeros(len(points), dtype=bool)
    for idx_list_start in range(0, len(points), 200_000):
        sl = slice(idx_list_start, idx_list_start + 200_000)
        p = points[sl]
        k = min(24, len(radii))
        d, idx = tree.query(p, k=list(range(1, k + 1)), distance_upper_bound=rmax)
        valid = idx < len(radii)
        idx_c = np.minimum(idx, len(radii) - 1)
        hit = valid & (d < radii[idx_c] * (1 - shrink)) & (idx_c != owner[sl, None]) & (idx_c != also[sl, None])
        inside[sl] = hit.any(axis=1)
    return inside


def _circle_points(centres, radii, pairs, spacing):
    """Samples on the intersection circles of overlapping pairs: points, pair index, plane normal."""
    ci, cj = centres[pairs[:, 0]], centres[pairs[:, 1]]
    ri, rj = radii[pairs[:, 0]], radii[pairs[:, 1]]
    dvec = cj - ci
    d = np.linalg.norm(dvec, axis=1)
    n = dvec / d[:, None]
    a = (d * d + ri * ri - rj * rj) / (2 * d)  # distance of the radical plane from ci
    rho = np.sqrt(np.maximum(ri * ri - a * a, 0.0))
    # an orthonormal frame (u, v) in the radical plane
    helper = np.where(np.abs(n[:, :1]) < 0.9, np.array([[1.0, 0, 0]]), np.array([[0, 1.0, 0]]))
    u = np.cross(n, helper)
    u /= np.linalg.norm(u, axis=1, keepdims=True)
    v = np.cross(n, u)
    counts = np.maximum(6, np.ceil(2 * np.pi * rho / spacing)).astype(np.int64)
    pair_of = np.repeat(np.arange(len(pairs)), counts)
    start = np.cumsum(counts) - counts
    k = np.arange(counts.sum()) - np.repeat(start, counts)
    theta = 2 * np.pi * k / counts[pair_of]
    centre = ci + a[:, None] * n
    pts = centre[pair_of] + rho[pair_of, None] * (np.cos(theta)[:, None] * u[pair_of] + np.sin(theta)[:, None] * v[pair_of])
    return pts, pair_of, n[pair_of]


def _box_points(box, spacing, rng):
    """Corners, edges and a jittered grid of points on the six faces of the box.

    Face points off the box edges are moved in their plane by a random fraction of the spacing, so
    that no four points of two adjacent faces are cocircular (that would give flat cells across
    the box edge).
    """
    lo, hi = box
    axes = [np.linspace(lo[a], hi[a], max(2, int(np.ceil((hi[a] - lo[a]) / spacing)) + 1)) for a in range(3)]
    pts = []
    for a in range(3):
        b, c = [x for x in range(3) if x != a]
        gb, gc = np.meshgrid(axes[b], axes[c], indexing="ij")
        db, dc = axes[b][1] - axes[b][0], axes[c][1] - axes[c][0]
        inner_b = (gb > lo[b]) & (gb < hi[b])
        inner_c = (gc > lo[c]) & (gc < hi[c])
        jb = np.where(inner_b & inner_c, rng.uniform(-0.25, 0.25, gb.shape) * db, 0.0)
        jc = np.where(inner_b & inner_c, rng.uniform(-0.25, 0.25, gc.shape) * dc, 0.0)
        for side in (lo[a], hi[a]):
            p = np.empty((gb.size, 3))
            p[:, a], p[:, b], p[:, c] = side, (gb + jb).ravel(), (gc + jc).ravel()
            pts.append(p)
    return np.unique(np.concatenate(pts), axis=0)


def _pore_points(box, spacing, centres, radii, rng, margin):
    """A jittered grid of points at ``spacing`` in the pore space, at least half a spacing from every
    sphere surface and ``margin`` inside the box; each rides on its nearest sphere."""
    lo, hi = box
    axes = [np.arange(lo[a] + 0.5 * spacing, hi[a], spacing) for a in range(3)]
    grid = np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1).reshape(-1, 3)
    grid = grid + rng.uniform(-0.25, 0.25, grid.shape) * spacing
    grid = grid[np.all((grid > lo + margin) & (grid < hi - margin), axis=1)]
    owner, clear = geo.nearest_sphere(grid, centres, radii)
    keep = clear > 0.5 * spacing
    return grid[keep], owner[keep]


def classify_cells(centroids, centres, radii):
    """Owner sphere of each centroid by smallest power distance among the spheres containing it, −1 if none."""
    tree = cKDTree(centres)
    k = min(8, len(radii))  # a point lies in at most a few spheres of a packing
    d, idx = tree.query(centroids, k=list(range(1, k + 1)), distance_upper_bound=float(radii.max()))
    valid = idx < len(radii)
    idx_c = np.minimum(idx, len(radii) - 1)
    power = np.where(valid, d * d - radii[idx_c] ** 2, np.inf)
    best = np.argmin(power, axis=1)
    owner = idx_c[np.arange(len(centroids)), best]
    return np.where(power[np.arange(len(centroids)), best] < 0, owner, -1)


def _surface_points(centres, r, resolution, rng, tree):
    """Samples on each (inflated) sphere surface that lie inside no other sphere, and their owners.
    Each sphere gets a randomly rotated Fibonacci lattice (no global alignment)."""
    n_p = len(r)
    dirs = np.einsum("pij,kj->pki", random_rotations(n_p, rng), fibonacci_sphere(resolution))
    surf = (centres[:, None, :] + r[:, None, None] * dirs).reshape(-1, 3)
    surf_owner = np.repeat(np.arange(n_p), resolution)
    keep = ~_inside_other_sphere(surf, surf_owner, centres, r, tree, float(r.max()))
    return surf[keep], surf_owner[keep]


def _contact_circle_points(centres, r, r_true, spacing, rng, tree):
    """Samples on the true contact circles of overlapping pairs (owned by the pair's first sphere),
    each offset off the radical plane by a random fraction of at most CIRCLE_OFFSET of the spacing,
    so that no four are coplanar (a Delaunay of cocircular points has flat, zero-volume tetrahedra)."""
    pairs = overlapping_pairs(centres, r_true)
    if not len(pairs):
        return np.zeros((0, 3)), np.zeros(0, dtype=np.int64)
    circ, circ_pair, circ_normal = _circle_points(centres, r_true, pairs, spacing)
    circ = circ + (CIRCLE_OFFSET * spacing * rng.uniform(-1.0, 1.0, len(circ)))[:, None] * circ_normal
    a, b = pairs[circ_pair, 0], pairs[circ_pair, 1]
    keep = ~_inside_other_sphere(circ, a, centres, r, tree, float(r.max()), also=b)
    return circ[keep], a[keep]


def mesh_points(centres, r_true, box, resolution: int, rng, pore_points: bool = True):
    """The points of the Delaunay tetrahedralisation and the particle each rides on (-1: a box point):
    box points, contact-circle samples, sphere centres, surface samples (placed at
    ``surface_radius_factor(resolution)`` times the radius) and, with ``pore_points``, pore samples;
    of two points closer than a quarter of the spacing the earlier in that order is kept. A centre
    closer to a box face than the margin (0.1 spacing), or outside the box, is placed on that face."""
    # the mesh makes a polyhedron of each sphere; inflate it so that it keeps the sphere's volume
    r = r_true * surface_radius_factor(resolution)
    n_p = len(r)
    spacing = float(np.mean(r)) * np.sqrt(4 * np.pi / resolution)  # mean distance of surface samples
    tree = cKDTree(centres)
    surf, surf_owner = _surface_points(centres, r, resolution, rng, tree)
    circ, circ_owner = _contact_circle_points(centres, r, r_true, spacing, rng, tree)
    boxp = _box_points(box, max(float(np.mean(r)), spacing), rng)
    lo, hi = box
    # interior points keep a distance from the box faces (a point a hair's breadth from a face
    # would make the hull locally non-planar); those closer are represented by the face grid
    margin = 0.1 * spacing
    inside_box = lambda p: np.all((p > lo + margin) & (p < hi - margin), axis=1)  # noqa: E731
    keep_s, keep_c = inside_box(surf), inside_box(circ)
    # so do the centres: one closer to a face than the margin, or beyond it (a cut sphere's centre on
    # a face that the motion has moved a few um off it), is placed on that face, where it still rides
    # its sphere (one exactly on a face, as in a cut packing, stays where it is)
    on_face = np.where(centres < lo + margin, lo, np.where(centres > hi - margin, hi, centres))
    points = np.concatenate([boxp, circ[keep_c], on_face, surf[keep_s]])
    owner = np.concatenate([np.full(len(boxp), -1), circ_owner[keep_c], np.arange(n_p), surf_owner[keep_s]])
    if pore_points:
        pore, pore_owner = _pore_points(box, spacing, centres, r_true, rng, margin)
        points = np.concatenate([points, pore])
        owner = np.concatenate([owner, pore_owner])
    # merge points closer than a quarter of the spacing: of each close pair keep the earlier in the
    # order box, circle, centre, surface, pore (box points are never dropped)
    close = cKDTree(points).query_pairs(0.25 * spacing, output_type="ndarray")
    if len(close):
        drop = np.zeros(len(points), dtype=bool)
        drop[close.max(axis=1)] = True
        drop[: len(boxp)] = False
        points, owner = points[~drop], owner[~drop]
    return points, owner


def _tetrahedralise(points, owner, box):
    """Delaunay tetrahedra (qhull) of ``points``, positively oriented, without the flat cells made
    only of box points on one box face (coplanar face-grid points); unused points are dropped.
    Returns ``(points, owner, cells)``."""
    lo, hi = box
    tri = Delaunay(points, qhull_options="Qbb Qc Qz Q12")
    cells = geo.orient_positive(points, tri.simplices.astype(np.int64))
    vol = geo.tet_signed_volumes(points, cells)
    on_one_face = np.zeros(len(cells), dtype=bool)
    tol = 1e-12 * float(np.max(hi - lo))
    for axis in range(3):
        for side in (lo[axis], hi[axis]):
            on_one_face |= np.all(np.abs(points[cells, axis] - side) <= tol, axis=1)
    flat_on_box = on_one_face & (vol <= 1e-12 * vol.mean())
    cells = cells[~flat_on_box]
    used = np.unique(cells)
    remap_nodes = np.full(len(points), -1, dtype=np.int64)
    remap_nodes[used] = np.arange(len(used))
    return points[used], owner[used], remap_nodes[cells]


def _body_frame_offsets(points, owner, centres, orientations=None):
    """Each riding node's offset from its particle's centre in the particle's body frame,
    ``R^T (x - c)`` [m] (zero for box nodes); ``orientations`` (P, 4) quaternions, default unrotated."""
    n_p = len(centres)
    q = np.tile([1.0, 0, 0, 0], (n_p, 1)) if orientations is None else np.asarray(orientations, dtype=np.float64)
    node_offset = np.zeros((len(points), 3))
    ride = owner >= 0
    rot = quaternion_to_matrix(q[owner[ride]])
    node_offset[ride] = np.einsum("nji,nj->ni", rot, points[ride] - centres[owner[ride]])
    return node_offset


def build_mesh(specimen, resolution: int = DEFAULT_RESOLUTION, *, positions=None, radii=None, orientations=None,
               seed: int = 0, epoch: int = 0, pore_points: bool = True) -> SharedMesh:
    """The shared mesh of ``specimen`` (optionally at its current ``positions``, ``radii``, ``orientations``).

    ``resolution`` is the number of surface points per sphere (the speed/accuracy knob: more
    points follow the spheres' surfaces more closely; with ``pore_points`` the pore space is filled
    at the same spacing). Each surface sample is placed at
    ``surface_radius_factor(resolution)`` times the radius, so that the polyhedron of a free sphere
    has the sphere's volume, while cells are classified against the true spheres.
    """
    if resolution < 4:
        raise ValueError(f"resolution must be at least 4 surface points per sphere, got {resolution}")
    centres = np.asarray(specimen.positions if positions is None else positions, dtype=np.float64)
    r_true = np.asarray(specimen.radii if radii is None else radii, dtype=np.float64)
    box = specimen.box
    rng = np.random.default_rng(seed)
    points, owner = mesh_points(centres, r_true, box, resolution, rng, pore_points)
    points, owner, cells = _tetrahedralise(points, owner, box)
    cell_particle = classify_cells(geo.tet_centroids(points, cells), centres, r_true)
    cell_kind = np.where(cell_particle >= 0, SOLID, FLUID).astype(np.int8)
    node_offset = _body_frame_offsets(points, owner, centres, orientations)
    mesh = SharedMesh(points, cells, cell_kind, cell_particle, box, owner, node_offset, epoch=epoch)
    mesh.particle_radii_built = r_true.copy()
    mesh.set_spheres(centres, r_true)
    mesh.resolution = resolution
    mesh.pore_points = bool(pore_points)
    attach_contact_channels(mesh)
    log.info("mesh: %d nodes, %d cells (%d fluid), %d channels, %d contact channels", len(points), mesh.n_cells,
             mesh.n_vp, mesh.n_channels, len(mesh.contact_channel_vp))
    return mesh
