"""Remesh from the current packing and move cell data from the old mesh to the new one, conservatively.

The overlap of old and new cells is estimated by sampling: ``samples`` barycentric points in every
old cell, each carrying ``V_old / samples`` of its volume, are located in the new mesh, and as many
in every new cell are located in the old mesh (so that no new cell is left without a source). The
result is a sparse matrix ``W[new, old]`` of overlap volumes, the mean of the estimate sampled in
the old cells and the one sampled in the new cells, whose columns are scaled to sum exactly to the
old cell volumes:

- an extensive quantity (mass, energy) remapped as ``q_new = F @ q_old`` with the fractions
  ``F = W / V_old`` (columns summing to 1) keeps its total to round-off, also from a cell that the
  motion has inverted (its samples carry ``|V_old|``, so its fractions stay non-negative);
- an intensive one remapped as the overlap mean ``T_new = (W @ T_old) / rowsum(W)`` is a convex
  combination of old values, so it creates no new extrema;
- a component whose new capacity differs from the remapped one (``ρ c V_new`` against
  ``W @ (ρ c)_old``) restores its total with :func:`correct_total`, which spreads the difference
  within the old bounds.

The sampled overlap converges to the exact intersection volumes as ``samples`` grows (the
Monte-Carlo error of a cell pair's overlap falls as ``samples^-1/2``; the row sums then tend to
the new volumes). Points are located by :func:`find_cells` (cKDTree candidates and a barycentric test with a
tolerance for points on faces); a sample in no cell of the other mesh (the meshes do not cover the
same space) goes to the cell of nearest centroid, is counted in :attr:`Remap.misses` and logged as
a warning. Fluid quantities move only between fluid cells:
a fluid sample that falls in a new solid cell goes to the nearest new fluid cell; the pore
matrix ``W_vp`` keeps the old fluid volumes as column sums (the pore space changes volume
when it is re-discretised, so its rows cannot also match).
"""

from __future__ import annotations

import logging
from dataclasses import dataclass

import numpy as np
from scipy import sparse
from scipy.spatial import cKDTree

from cosim.mesh.shared_mesh import FLUID, SharedMesh

log = logging.getLogger(__name__)


#: a point is in a cell when all its barycentric coordinates are >= -FACE_TOLERANCE (dimensionless):
#: a point on a shared face or edge (coordinates 0 up to round-off, ~1e-16 times the cell's aspect)
#: is then found in one of its cells; 1e-10 of a 1 mm cell is 0.1 nm
FACE_TOLERANCE = 1e-10
#: the search widens from the ``candidates`` nearest centroids by this factor per round, up to MAX_CANDIDATES
WIDEN, MAX_CANDIDATES = 4, 1536


def find_cells(mesh: SharedMesh, points, *, tolerance: float = FACE_TOLERANCE, candidates: int = 4) -> np.ndarray:
    """The cell of ``mesh`` containing each point (n,), -1 where none does (a miss).

    Barycentric test (all four coordinates >= -``tolerance``) over the cells with the nearest
    centroids (scipy's cKDTree), ``candidates`` at first, then for the points not yet found
    ``WIDEN`` times more per round up to ``MAX_CANDIDATES``; a point outside the nodes' bounding box
    (by more than ``tolerance`` of its size) is a miss without a search. Of a point on a shared face
    the cell with the nearer centroid is returned.

    A cell can hold a point only if the point lies within the cell's bounding sphere about its
    centroid, ``|x - c| <= rho`` with ``rho`` the largest centroid-node distance (slightly widened
    for the face tolerance): only such candidates are tested (one vectorised test over all
    point-candidate pairs of a round), and a point whose farthest candidate of a round is beyond the
    largest ``rho`` of the mesh has no cell farther away, so it is a miss without widening further
    (points just outside the mesh, e.g. of cells cut by the box faces, cost one or two rounds).
    """
    points = np.asarray(points, dtype=np.float64).reshape(-1, 3)
    found = np.full(len(points), -1, dtype=np.int64)
    if mesh.n_cells == 0 or len(points) == 0:
        return found
    lo, hi = mesh.nodes.min(axis=0), mesh.nodes.max(axis=0)
    slack = tolerance * float(np.max(hi - lo))
    todo = np.flatnonzero(np.all((points >= lo - slack) & (points <= hi + slack), axis=1))
    centroids = mesh.centroids
    tree = cKDTree(centroids)
    p = mesh.nodes[mesh.cells]  # (M, 4, 3)
    inv = np.linalg.inv(np.transpose(p[:, 1:] - p[:, :1], (0, 2, 1)))
    # bounding-sphere radius per cell; a point with barycentric coordinates >= -tol lies within
    # (1 + 4 tol) of the cell's extent from its centroid, plus round-off
    reach = np.linalg.norm(p - centroids[:, None, :], axis=2).max(axis=1) * (1 + 8 * tolerance) + slack
    reach_max = float(reach.max())
    searched, k = 0, min(candidates, mesh.n_cells)
    while todo.size and k > searched:
        dist, idx = tree.query(points[todo], k=list(range(searched + 1, k + 1)))
        near = dist <= reach[idx]  # (n, k): the candidates that can hold the point
        row, col = np.nonzero(near)
        c = idx[row, col]
        lam = np.einsum("nij,nj->ni", inv[c], points[todo[row]] - p[c, 0])
        ok = np.zeros(near.shape, dtype=bool)
        ok[row, col] = (lam >= -tolerance).all(axis=1) & (lam.sum(axis=1) <= 1 + tolerance)
        done = ok.any(axis=1)
        first = ok.argmax(axis=1)  # the nearest candidate holding the point (columns by distance)
        found[todo[done]] = idx[done, first[done]]
        # not found and beyond every cell's reach at the round's farthest candidate: no cell holds it
        todo = todo[~done & (dist[:, -1] <= reach_max)]
        searched, k = k, min(WIDEN * k, MAX_CANDIDATES, mesh.n_cells)
    return found


def locate_points(mesh: SharedMesh, points, *, tolerance: float = FACE_TOLERANCE) -> np.ndarray:
    """The cell of ``mesh`` containing each point (:func:`find_cells`); ValueError (one line, with
    the count and the first such point) if any point lies in no cell."""
    points = np.asarray(points, dtype=np.float64).reshape(-1, 3)
    cells = find_cells(mesh, points, tolerance=tolerance)
    missed = np.flatnonzero(cells < 0)
    if missed.size:
        x = points[missed[0]]
        raise ValueError(f"{missed.size} of {len(points)} points lie in no cell of the mesh "
                         f"(the first at ({x[0]:.6g}, {x[1]:.6g}, {x[2]:.6g}) m); every point must lie in the mesh's box")
    return cells


def nearest_cells(mesh: SharedMesh, points, cells) -> tuple[np.ndarray, int]:
    """``cells`` with each miss (-1) replaced by the cell of the nearest centroid, and the number of misses."""
    cells = np.asarray(cells, dtype=np.int64).copy()
    missed = cells < 0
    if missed.any():
        _, cells[missed] = cKDTree(mesh.centroids).query(np.asarray(points)[missed])
    return cells, int(missed.sum())


def scale_columns(W, col_sums):
    """``W D`` with the diagonal ``D`` that makes the column sums ``col_sums`` (to round-off)."""
    W = sparse.csr_matrix(W, dtype=np.float64)
    colsum = np.asarray(W.sum(axis=0)).ravel()
    return (W @ sparse.diags(np.asarray(col_sums, dtype=np.float64) / np.maximum(colsum, 1e-300))).tocsr()


def correct_total(values, capacity, total):
    """``values`` shifted so that ``sum(capacity * values) = total``, without new extrema where possible.

    A deficit ``dE = total - sum(c v)`` is spread in proportion to each entry's headroom to the old
    maximum (``dE > 0``) or minimum (``dE < 0``): ``v_i += dE (v_max - v_i) / sum_j c_j (v_max - v_j)``,
    so that the result stays in ``[v_min, v_max]`` while ``|dE|`` is at most the total headroom. If it is
    not (a nearly uniform field whose total capacity changed), the total wins and the shift is
    uniform (the field then moves by ``dE / sum c``, the capacity mismatch of the remesh).
    """
    v = np.asarray(values, dtype=np.float64)
    c = np.asarray(capacity, dtype=np.float64)
    deficit = float(total - np.dot(c, v))
    if deficit == 0.0 or not np.any(c > 0):
        return v.copy()
    bound = v.max() if deficit > 0 else v.min()
    room = np.abs(bound - v) * (c > 0)
    available = float(np.dot(c, room))
    if available >= abs(deficit) and available > 0:
        return v + np.sign(deficit) * abs(deficit) * room / available
    return v + deficit / c.sum() * (c > 0)


@dataclass(frozen=True)
class RemapMisses:
    """Samples of a :class:`Remap` that lay in no cell of the other mesh: where the two meshes do not
    cover the same space (the old one's nodes, riding on particles, moved out of the box, or its
    cells turned inside out). Each went to the other mesh's cell of nearest centroid, so totals are
    kept; their share bounds the part of the remap that is not an overlap."""

    old_in_new: int  #: old-cell samples in no new cell
    old_samples: int
    new_in_old: int  #: new-cell samples in no old cell
    new_samples: int

    @property
    def total(self) -> int:
        return self.old_in_new + self.new_in_old


class Remap:
    """Moves cell and virtual-pore data from ``old_mesh`` to ``new_mesh`` (see module docstring)."""

    def __init__(self, old_mesh: SharedMesh, new_mesh: SharedMesh, samples: int = 16, seed: int = 0):
        self.old_mesh, self.new_mesh = old_mesh, new_mesh
        rng = np.random.default_rng(seed)
        m_old = old_mesh.n_cells
        lam = rng.dirichlet(np.ones(4), size=(m_old, samples))
        pts = np.einsum("cki,cij->ckj", lam, old_mesh.nodes[old_mesh.cells]).reshape(-1, 3)
        old_of = np.repeat(np.arange(m_old), samples)
        new_of, missed_new = nearest_cells(new_mesh, pts, find_cells(new_mesh, pts))
        # |V|: an old cell inverted by the motion still hands all its content on (see fractions below)
        weight = np.repeat(np.abs(old_mesh.volumes) / samples, samples)
        # and the same from the new cells into the old mesh, so that no new cell (however small)
        # is left without a source: the overlap estimate is the mean of the two sampled ones
        m_new = new_mesh.n_cells
        lam_new = rng.dirichlet(np.ones(4), size=(m_new, samples))
        pts_new = np.einsum("cki,cij->ckj", lam_new, new_mesh.nodes[new_mesh.cells]).reshape(-1, 3)
        back, missed_old = nearest_cells(old_mesh, pts_new, find_cells(old_mesh, pts_new))
        #: samples that lay in no cell of the other mesh and went to its cell of nearest centroid
        self.misses = RemapMisses(missed_new, len(pts), missed_old, len(pts_new))
        if missed_new or missed_old:
            log.warning("remap: %d of %d old-cell samples lie in no new cell and %d of %d new-cell samples in no "
                        "old cell; each went to the cell of nearest centroid (totals are kept)",
                        missed_new, len(pts), missed_old, len(pts_new))
        rows = np.concatenate([new_of, np.repeat(np.arange(m_new), samples)])
        cols = np.concatenate([old_of, back])
        vals = 0.5 * np.concatenate([weight, np.repeat(new_mesh.volumes / samples, samples)])
        #: F[new, old]: the fraction of each old cell in each new one (columns sum to 1, non-negative)
        self.F = scale_columns(sparse.csr_matrix((vals, (rows, cols)), shape=(m_new, m_old)), np.ones(m_old))
        #: W[new, old]: the overlap volumes F · V_old (columns sum to the old cell volumes)
        self.W = (self.F @ sparse.diags(old_mesh.volumes)).tocsr()
        self._W_abs = (self.F @ sparse.diags(np.abs(old_mesh.volumes))).tocsr()
        # fluid to fluid only
        fluid_sample = old_mesh.cell_kind[old_of] == FLUID
        to_solid = fluid_sample & (new_mesh.cell_kind[new_of] != FLUID)
        new_fluid = new_of.copy()
        if to_solid.any() and new_mesh.n_vp:
            _, near = cKDTree(new_mesh.centroids[new_mesh.fluid_cells]).query(pts[to_solid])
            new_fluid[to_solid] = new_mesh.fluid_cells[near]
        vp_new = new_mesh.cell_vp[new_fluid[fluid_sample]]
        vp_old = old_mesh.cell_vp[old_of[fluid_sample]]
        # reverse samples of the new pores, from the nearest old pore
        _, back_vp = cKDTree(old_mesh.centroids[old_mesh.fluid_cells]).query(new_mesh.centroids[new_mesh.fluid_cells])
        rows = np.concatenate([vp_new, np.arange(new_mesh.n_vp)])
        cols = np.concatenate([vp_old, back_vp])
        vals = np.concatenate([weight[fluid_sample], np.abs(new_mesh.volumes[new_mesh.fluid_cells]) / samples])
        W = sparse.csr_matrix((vals, (rows, cols)), shape=(new_mesh.n_vp, old_mesh.n_vp))
        vp_volumes = old_mesh.volumes[old_mesh.fluid_cells]
        self.F_vp = scale_columns(W, np.ones(old_mesh.n_vp))
        self.W_vp = (self.F_vp @ sparse.diags(vp_volumes)).tocsr()
        self._W_vp_abs = (self.F_vp @ sparse.diags(np.abs(vp_volumes))).tocsr()

    def cells_extensive(self, values):
        """An extensive cell quantity (per cell totals, e.g. energy [J]) on the new cells; total kept."""
        return self.F @ np.asarray(values)

    def cells_intensive(self, values):
        """An intensive cell quantity (e.g. temperature) as the overlap-volume mean on the new cells
        (a convex combination of old values: no new extrema)."""
        w = np.asarray(self._W_abs.sum(axis=1)).ravel()
        return (self._W_abs @ np.asarray(values)) / np.maximum(w, 1e-300)

    def vp_extensive(self, values):
        """An extensive pore quantity (e.g. liquid mass [kg]) on the new pores; total kept exactly."""
        return self.F_vp @ np.asarray(values)

    def vp_intensive(self, values):
        """An intensive pore quantity as the overlap-volume mean on the new pores (no new extrema)."""
        w = np.asarray(self._W_vp_abs.sum(axis=1)).ravel()
        return (self._W_vp_abs @ np.asarray(values)) / np.maximum(w, 1e-300)


def remesh(old_mesh: SharedMesh, specimen, positions, radii, orientations=None, resolution=None, seed: int = 0):
    """A new mesh of the packing at its current state, and the :class:`Remap` from the old one
    (built as the old one was: its resolution unless given, and pore points if it had them)."""
    from cosim.mesh.builder import DEFAULT_RESOLUTION, build_mesh

    new = build_mesh(specimen, resolution or old_mesh.resolution or DEFAULT_RESOLUTION, positions=positions,
                     radii=radii, orientations=orientations, seed=seed + old_mesh.epoch + 1, epoch=old_mesh.epoch + 1,
                     pore_points=old_mesh.pore_points)
    return new, Remap(old_mesh, new)
