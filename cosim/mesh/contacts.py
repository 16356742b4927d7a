r"""Contact channels: which virtual pores each sphere–sphere contact joins, and through what geometry.

Geometry only (no aperture, no viscosity): the pore network multiplies the dimensionless
``shape`` factor of a channel by the cubic law of its aperture (``solvers.hydraulics.apertures``).

Construction (grain-boundary sheets condensed onto their rim pores)
-------------------------------------------------------------------
Two spheres a, b in contact meet on their radical plane; on the shared mesh that contact surface
is the set of interior faces between a SOLID cell of a and a SOLID cell of b (the *sheet* of the
contact; the cells are classified by power distance, so the sheet is the discretised radical plane,
and the part of a contact buried in a third sphere c is not in it). The sheet is a slot of uniform
aperture h; its flow is the 2D Reynolds (lubrication) equation
:math:`\nabla\cdot(h^3/(12\mu)\,\nabla p) = 0` on the sheet, fed through its rim, where the sheet
meets fluid cells. Discretised by two-point fluxes on the sheet's triangles:

* between two sheet faces sharing an edge of length e, at centroid distance d: :math:`s = e/d`;
* from a sheet face to a fluid cell that contains one of its rim edges (an edge of this sheet
  shared with no other face of it), at distance d from the face centroid to the edge midpoint:
  :math:`s = e/d` divided among the fluid cells around that edge (the rim edge is taken at the
  pressure of the pores it touches).

The sheet faces have no volume, so their pressures are eliminated exactly (Kron reduction, the
Schur complement :math:`S = C - B^T A^{-1} B` of the sheet's dimensionless Laplacian onto its rim
pores). The reduced Laplacian's off-diagonal entries :math:`S_{rs} \ge 0` are the contact channels:
one channel per pair of rim pores (r, s) of a contact, with cubic-law conductance
:math:`h^3 S_{rs} / (12\mu)`. This is exact for the discretised sheet at any uniform aperture h:
every contact carries exactly the flux its sheet would. A channel's ``length`` is the distance
between the two pores' centroids and its ``width`` :math:`b = S_{rs} L` (so that
:math:`h^3 b / (12 \mu L)` is its conductance).

The other construction, one pipe per contact joining the fluid cells around its rim (PFC's
domain–pipe model), needs a chosen pipe width and a chosen graph among the rim pores (a ring? a
star? all pairs?) and matches a slot's flow only by calibration. The sheets come from the mesh the
other components share, their conductances are the slot's, and a crack of opening w made of many
contacts carries the parallel-plate flux of w (tests/solvers/hydraulics/test_contact_channels.py).
Contacts whose spheres only touch (no sheet faces) carry no channel; sheets or sheet pieces with no
fluid cell on their rim carry none either.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numba import njit

from cosim.mesh.shared_mesh import FLUID, SOLID

__all__ = ["ContactSheets", "contact_sheets", "contact_channel_geometry", "attach_contact_channels"]

_EDGES = np.array([[0, 1], [1, 2], [2, 0]])
_TET_EDGES = np.array([[0, 1], [0, 2], [0, 3], [1, 2], [1, 3], [2, 3]])


@dataclass(frozen=True)
class ContactSheets:
    """The topology of the contact sheets of a mesh (fixed until remesh).

    ``pairs`` (S, 2) the two spheres of each contact (a < b); ``sheet_face`` (n,) interior faces of the
    sheets, grouped by contact (``face_start`` (S + 1,) offsets); face–face links ``inner`` (l, 2)
    (positions in ``sheet_face``) through edges ``inner_edge`` (l, 2) node pairs; rim links
    ``rim_face`` (r,), ``rim_vp`` (r,), ``rim_edge`` (r, 2) and ``rim_share`` (r,) (1 / fluid cells
    around the edge); the channels ``channel_contact`` (K,), ``channel_vp`` (K, 2) and the
    positions of their two pores among the contact's rim pores, ``channel_local`` (K, 2).
    """

    pairs: np.ndarray
    sheet_face: np.ndarray
    face_start: np.ndarray
    inner: np.ndarray
    inner_edge: np.ndarray
    rim_face: np.ndarray
    rim_vp: np.ndarray
    rim_edge: np.ndarray
    rim_share: np.ndarray
    rim_start: np.ndarray  #: (S + 1,) offsets of each contact's distinct rim pores in ``rim_pores``
    rim_pores: np.ndarray
    rim_local: np.ndarray  #: (r,) position of each rim link's pore among its contact's rim pores
    channel_contact: np.ndarray
    channel_vp: np.ndarray
    channel_local: np.ndarray

    @property
    def n_channels(self) -> int:
        return len(self.channel_contact)


def _edge_keys(a, b, n):
    lo, hi = np.minimum(a, b), np.maximum(a, b)
    return lo * n + hi


def contact_sheets(mesh) -> ContactSheets:
    """The contact sheets of ``mesh`` and the channels they give (module docstring); vectorised."""
    n_nodes = len(mesh.nodes)
    fc = mesh.face_cells
    kind, part = mesh.cell_kind[fc], mesh.cell_particle[fc]
    sheet = (kind[:, 0] == SOLID) & (kind[:, 1] == SOLID) & (part[:, 0] != part[:, 1])
    faces = np.flatnonzero(sheet)
    pa, pb = np.minimum(part[faces, 0], part[faces, 1]), np.maximum(part[faces, 0], part[faces, 1])
    n_p = int(mesh.cell_particle.max(initial=-1)) + 1
    pair_key = pa * max(n_p, 1) + pb
    order = np.argsort(pair_key, kind="stable")
    faces, pair_key = faces[order], pair_key[order]
    keys, face_contact = np.unique(pair_key, return_inverse=True)
    pairs = np.stack([keys // max(n_p, 1), keys % max(n_p, 1)], axis=1).astype(np.int64)
    n_contacts = len(keys)
    face_start = np.searchsorted(face_contact, np.arange(n_contacts + 1)).astype(np.int64)

    # every edge of every sheet face, keyed by (contact, edge)
    tri = mesh.face_nodes[faces]
    ea = tri[:, _EDGES[:, 0]].ravel()
    eb = tri[:, _EDGES[:, 1]].ravel()
    e_face = np.repeat(np.arange(len(faces)), 3)
    e_key = _edge_keys(ea, eb, n_nodes)
    ce = face_contact[e_face].astype(np.int64)
    uniq, inv, counts = np.unique(np.stack([ce, e_key], axis=1), axis=0, return_inverse=True, return_counts=True)
    inv = inv.ravel()
    order = np.argsort(inv, kind="stable")
    starts = np.searchsorted(inv[order], np.arange(len(uniq)))
    first = order[starts]
    shared = np.flatnonzero(counts >= 2)  # (> 2 would be a non-manifold sheet: its first two faces are linked)
    second = order[starts[shared] + 1]
    inner = np.stack([e_face[first[shared]], e_face[second]], axis=1)
    inner_edge = np.stack([ea[first[shared]], eb[first[shared]]], axis=1)

    # rim edges (one face of this sheet) and the fluid cells containing them
    rim = np.flatnonzero(counts == 1)
    rim_occ = first[rim]
    fluid = np.flatnonzero(mesh.cell_kind == FLUID)
    tet = mesh.cells[fluid]
    f_key = _edge_keys(tet[:, _TET_EDGES[:, 0]].ravel(), tet[:, _TET_EDGES[:, 1]].ravel(), n_nodes)
    f_vp = np.repeat(mesh.cell_vp[fluid], 6)
    o = np.argsort(f_key, kind="stable")
    f_key, f_vp = f_key[o], f_vp[o]
    lo = np.searchsorted(f_key, e_key[rim_occ], side="left")
    hi = np.searchsorted(f_key, e_key[rim_occ], side="right")
    n_around = hi - lo
    has = n_around > 0
    rim_occ, lo, n_around = rim_occ[has], lo[has], n_around[has]
    rep = np.repeat(np.arange(len(rim_occ)), n_around)
    pos = lo[rep] + (np.arange(int(n_around.sum())) - np.repeat(np.cumsum(n_around) - n_around, n_around))
    rim_face = e_face[rim_occ[rep]]
    rim_vp = f_vp[pos].astype(np.int64)
    rim_edge = np.stack([ea[rim_occ[rep]], eb[rim_occ[rep]]], axis=1) if len(rep) else np.zeros((0, 2), np.int64)
    rim_share = 1.0 / n_around[rep].astype(np.float64)
    # order rim links by contact, then the distinct rim pores of each contact
    rim_contact = face_contact[rim_face].astype(np.int64)
    o = np.lexsort((rim_vp, rim_contact))
    rim_face, rim_vp, rim_edge, rim_share, rim_contact = rim_face[o], rim_vp[o], rim_edge[o], rim_share[o], rim_contact[o]
    cv = np.unique(np.stack([rim_contact, rim_vp], axis=1), axis=0) if len(o) else np.zeros((0, 2), np.int64)
    rim_pores = cv[:, 1].astype(np.int64)
    rim_start = np.searchsorted(cv[:, 0], np.arange(n_contacts + 1)).astype(np.int64)
    rim_local = (np.searchsorted(cv[:, 0] * (mesh.n_vp + 1) + cv[:, 1], rim_contact * (mesh.n_vp + 1) + rim_vp)
                 - rim_start[rim_contact]).astype(np.int64)
    # the channels: every pair of distinct rim pores of a contact
    n_rim = np.diff(rim_start)
    n_pairs = n_rim * (n_rim - 1) // 2
    channel_contact = np.repeat(np.arange(n_contacts), n_pairs)
    channel_local = _pair_indices(n_rim)
    base = rim_start[channel_contact]
    channel_vp = np.stack([rim_pores[base + channel_local[:, 0]], rim_pores[base + channel_local[:, 1]]], axis=1) \
        if len(channel_contact) else np.zeros((0, 2), np.int64)
    return ContactSheets(pairs, faces.astype(np.int64), face_start, inner.astype(np.int64), inner_edge.astype(np.int64),
                         rim_face.astype(np.int64), rim_vp, rim_edge.astype(np.int64), rim_share, rim_start, rim_pores,
                         rim_local, channel_contact.astype(np.int64), channel_vp.astype(np.int64),
                         channel_local.astype(np.int64))


def _pair_indices(n_rim):
    """(r, s) with r < s for each contact's ``n_rim`` pores, contact after contact, (K, 2)
    (row-major upper triangle, from each pair's running index t by the closed form)."""
    n_rim = np.asarray(n_rim, dtype=np.int64)
    n_pairs = n_rim * (n_rim - 1) // 2
    n = np.repeat(n_rim, n_pairs)
    t = np.arange(int(n_pairs.sum())) - np.repeat(np.cumsum(n_pairs) - n_pairs, n_pairs)
    r = n - 2 - np.floor(np.sqrt(-8.0 * t + 4.0 * n * (n - 1) - 7.0) / 2.0 - 0.5).astype(np.int64)
    s = t + r + 1 - n * (n - 1) // 2 + (n - r) * (n - r - 1) // 2
    return np.stack([r, s], axis=1).astype(np.int64)


@njit(cache=True)
def _reduce_kernel(face_start, rim_start, inner_start, inner, inner_s, rimlink_start, rim_face, rim_local, rim_s,
                   channel_start, channel_local, shape):
    """Per contact: the Schur complement of the sheet Laplacian onto its rim pores; writes the
    off-diagonal entries -S_rs of each channel (r, s) into ``shape``."""
    for c in range(face_start.size - 1):
        f0, nf = face_start[c], face_start[c + 1] - face_start[c]
        nr = rim_start[c + 1] - rim_start[c]
        if nr < 2:
            continue
        A = np.zeros((nf, nf))
        B = np.zeros((nf, nr))
        for k in range(inner_start[c], inner_start[c + 1]):
            u, v, s = inner[k, 0] - f0, inner[k, 1] - f0, inner_s[k]
            A[u, u] += s
            A[v, v] += s
            A[u, v] -= s
            A[v, u] -= s
        Cd = np.zeros(nr)
        for k in range(rimlink_start[c], rimlink_start[c + 1]):
            u, r, s = rim_face[k] - f0, rim_local[k], rim_s[k]
            A[u, u] += s
            B[u, r] -= s
            Cd[r] += s
        scale = 0.0
        for u in range(nf):
            scale = max(scale, A[u, u])
        for u in range(nf):  # sheet pieces with no rim are singular; they carry nothing
            A[u, u] += 1e-12 * scale + 1e-300
        X = np.linalg.solve(A, B)
        for k in range(channel_start[c], channel_start[c + 1]):
            r, s = channel_local[k, 0], channel_local[k, 1]
            val = 0.0
            for u in range(nf):
                val += B[u, r] * X[u, s]
            shape[k] = max(val, 0.0)  # -(C - B^T A^-1 B)_rs = (B^T A^-1 B)_rs (C is diagonal)


def contact_channel_geometry(mesh, sheets: ContactSheets):
    """Length L [m], dimensionless conductance factor S [-] and width b = S L [m] of the contact
    channels (K,) at the mesh's current nodes (module docstring)."""
    x = mesh.nodes
    fc = mesh.face_centroid[sheets.sheet_face]
    e = x[sheets.inner_edge[:, 1]] - x[sheets.inner_edge[:, 0]]
    d = np.linalg.norm(fc[sheets.inner[:, 1]] - fc[sheets.inner[:, 0]], axis=1)
    inner_s = np.linalg.norm(e, axis=1) / np.maximum(d, 1e-300)
    mid = 0.5 * (x[sheets.rim_edge[:, 0]] + x[sheets.rim_edge[:, 1]])
    er = np.linalg.norm(x[sheets.rim_edge[:, 1]] - x[sheets.rim_edge[:, 0]], axis=1)
    dr = np.linalg.norm(mid - fc[sheets.rim_face], axis=1)
    rim_s = er / np.maximum(dr, 1e-300) * sheets.rim_share
    n_contacts = len(sheets.pairs)
    face_contact = np.repeat(np.arange(n_contacts), np.diff(sheets.face_start))
    inner_contact = face_contact[sheets.inner[:, 0]] if len(sheets.inner) else np.zeros(0, np.int64)
    o = np.argsort(inner_contact, kind="stable")
    inner, inner_s = sheets.inner[o], inner_s[o]
    inner_start = np.searchsorted(inner_contact[o], np.arange(n_contacts + 1))
    rim_contact = face_contact[sheets.rim_face] if len(sheets.rim_face) else np.zeros(0, np.int64)
    rimlink_start = np.searchsorted(rim_contact, np.arange(n_contacts + 1))  # rim links are sorted by contact
    channel_start = np.searchsorted(sheets.channel_contact, np.arange(n_contacts + 1))
    shape = np.zeros(sheets.n_channels)
    _reduce_kernel(sheets.face_start, sheets.rim_start, inner_start.astype(np.int64), np.ascontiguousarray(inner),
                   inner_s, rimlink_start.astype(np.int64), sheets.rim_face, sheets.rim_local, rim_s,
                   channel_start.astype(np.int64), np.ascontiguousarray(sheets.channel_local), shape)
    c = mesh.centroids[mesh.fluid_cells]
    length = np.linalg.norm(c[sheets.channel_vp[:, 1]] - c[sheets.channel_vp[:, 0]], axis=1) \
        if sheets.n_channels else np.zeros(0)
    return length, shape, shape * length


def attach_contact_channels(mesh) -> ContactSheets:
    """Build the contact sheets of ``mesh`` and fill its ``contact_channel_*`` arrays
    (``_vp``, ``_pair``, ``_length``, ``_shape``, ``_width``; see :class:`~cosim.mesh.SharedMesh`)."""
    sheets = contact_sheets(mesh)
    mesh.contact_sheets = sheets
    mesh.contact_channel_vp = sheets.channel_vp
    mesh.contact_channel_pair = sheets.pairs[sheets.channel_contact] if sheets.n_channels else np.zeros((0, 2), np.int64)
    mesh.contact_channel_length, mesh.contact_channel_shape, mesh.contact_channel_width = \
        contact_channel_geometry(mesh, sheets)
    return sheets
