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
the new volumes). Fluid quantities move only between fluid cells:
a fluid sample that falls in a new solid cell goes to the nearest new fluid cell; the pore
matrix ``W_vp`` keeps the old fluid volumes as column sums (the pore space changes volume
when it is re-discretised, so its rows cannot also match).
"""

from __future__ import annotations

import numpy as np
from scipy import sparse
from scipy.spatial import cKDTree

from cosim.mesh.shared_mesh import FLUID, SharedMesh


def locate_points(mesh: SharedMesh, points: np.ndarray, candidates: int = 24) -> np.ndarray:
    """Index of a cell of ``mesh`` containing each point (barycentric test over the cells with the
    nearest centroids); the nearest centroid's cell where none of the candidates contains it."""
    tree = cKDTree(mesh.centroids)
    k = min(candidates, mesh.n_cells)
    _, idx = tree.query(points, k=list(range(1, k + 1)))
    found = idx[:, 0].copy()
    done = np.zeros(len(points), dtype=bool)
    p = mesh.nodes[mesh.cells]  # (M, 4, 3)
    t = np.transpose(p[:, 1:] - p[:, :1], (0, 2, 1))
    inv = np.linalg.inv(t)
    for j in range(k):  # a handful of candidate rounds, each vectorised over all points
        c = idx[:, j]
        lam = np.einsum("nij,nj->ni", inv[c], points - p[c, 0])
        ok = ~done & (lam >= -1e-10).all(axis=1) & (lam.sum(axis=1) <= 1 + 1e-10)
        found[ok] = c[ok]
        done |= ok
        if done.all():
            break
    return found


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


class Remap:
    """Moves cell and virtual-pore data from ``old_mesh`` to ``new_mesh`` (see module docstring)."""

    def __init__(self, old_mesh: SharedMesh, new_mesh: SharedMesh, samples: int = 16, seed: int = 0):
        self.old_mesh, self.new_mesh = old_mesh, new_mesh
        rng = np.random.default_rng(seed)
        m_old = old_mesh.n_cells
        lam = rng.dirichlet(np.ones(4), size=(m_old, samples))
        pts = np.einsum("cki,cij->ckj", lam, old_mesh.nodes[old_mesh.cells]).reshape(-1, 3)
        old_of = np.repeat(np.arange(m_old), samples)
        new_of = locate_points(new_mesh, pts)
        # |V|: an old cell inverted by the motion still hands all its content on (see fractions below)
        weight = np.repeat(np.abs(old_mesh.volumes) / samples, samples)
        # and the same from the new cells into the old mesh, so that no new cell (however small)
        # is left without a source: the overlap estimate is the mean of the two sampled ones
        m_new = new_mesh.n_cells
        lam_new = rng.dirichlet(np.ones(4), size=(m_new, samples))
        pts_new = np.einsum("cki,cij->ckj", lam_new, new_mesh.nodes[new_mesh.cells]).reshape(-1, 3)
        back = locate_points(old_mesh, pts_new)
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
