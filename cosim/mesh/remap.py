"""Remesh from the current packing and move cell data from the old mesh to the new one, conservatively.

The overlap of old and new cells is estimated by sampling: ``samples`` barycentric points in every
old cell, each carrying ``V_old / samples`` of its volume, are located in the new mesh. The result
is a sparse matrix ``W[new, old]`` of overlap volumes whose columns sum exactly to the old cell
volumes, so that an extensive quantity (mass, energy) remapped as
``q_new = W @ (q_old / V_old)`` keeps its total to round-off. Fluid quantities move only between
fluid cells: a fluid sample that falls in a new solid cell goes to the nearest new fluid cell.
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
        weight = np.repeat(old_mesh.volumes / samples, samples)
        # reverse samples: every new cell's centroid, located in the old mesh, so that no new cell
        # (however small) is left without a source; then columns are rescaled to the old volumes
        back = locate_points(old_mesh, new_mesh.centroids)
        rows = np.concatenate([new_of, np.arange(new_mesh.n_cells)])
        cols = np.concatenate([old_of, back])
        vals = np.concatenate([weight, new_mesh.volumes / samples])
        W = sparse.csc_matrix((vals, (rows, cols)), shape=(new_mesh.n_cells, m_old))
        colsum = np.asarray(W.sum(axis=0)).ravel()
        self.W = (W @ sparse.diags(old_mesh.volumes / colsum)).tocsr()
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
        vals = np.concatenate([weight[fluid_sample], new_mesh.volumes[new_mesh.fluid_cells] / samples])
        W = sparse.csc_matrix((vals, (rows, cols)), shape=(new_mesh.n_vp, old_mesh.n_vp))
        colsum = np.asarray(W.sum(axis=0)).ravel()
        self.W_vp = (W @ sparse.diags(old_mesh.volumes[old_mesh.fluid_cells] / np.maximum(colsum, 1e-300))).tocsr()

    def cells_extensive(self, values):
        """An extensive cell quantity (per cell totals, e.g. energy [J]) on the new cells; total kept."""
        return self.W @ (np.asarray(values) / self.old_mesh.volumes)

    def cells_intensive(self, values):
        """An intensive cell quantity (e.g. temperature) as the overlap-volume mean on the new cells."""
        w = np.asarray(self.W.sum(axis=1)).ravel()
        return (self.W @ np.asarray(values)) / np.maximum(w, 1e-300)

    def vp_extensive(self, values):
        """An extensive pore quantity (e.g. liquid mass [kg]) on the new pores; total kept exactly."""
        return self.W_vp @ (np.asarray(values) / self.old_mesh.volumes[self.old_mesh.fluid_cells])

    def vp_intensive(self, values):
        w = np.asarray(self.W_vp.sum(axis=1)).ravel()
        return (self.W_vp @ np.asarray(values)) / np.maximum(w, 1e-300)


def remesh(old_mesh: SharedMesh, specimen, positions, radii, orientations=None, resolution=None, seed: int = 0):
    """A new mesh of the packing at its current state, and the :class:`Remap` from the old one
    (built as the old one was: its resolution unless given, and pore points if it had them)."""
    from cosim.mesh.builder import DEFAULT_RESOLUTION, build_mesh

    new = build_mesh(specimen, resolution or getattr(old_mesh, "resolution", DEFAULT_RESOLUTION), positions=positions,
                     radii=radii, orientations=orientations, seed=seed + old_mesh.epoch + 1, epoch=old_mesh.epoch + 1,
                     pore_points=getattr(old_mesh, "pore_points", True))
    return new, Remap(old_mesh, new)
