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
meets fluid cells, and closed elsewhere (edges on the box or against a third sphere). It is
discretised by linear finite elements on the sheet's triangles (the cotangent stiffness
:math:`K_{ab} = e_a \cdot e_b / (4A)` per triangle, e the edge opposite each node, A its area:
consistent on any triangulation, unlike two-point fluxes between triangle centroids, which are off
by 6% on a Kuhn-split plane). A *rim node* (a sheet node on an edge of the sheet's boundary that a
fluid cell contains) takes the mean pressure of the pores around it, :math:`p_{rim} = W p`.

The sheet nodes off the rim carry no volume, so they are eliminated exactly (Kron reduction: the
Schur complement :math:`S = K_{rr} - K_{ri} K_{ii}^{-1} K_{ir}` onto the rim nodes), and the sheet's
dimensionless Laplacian between its rim pores is :math:`G = W^T S W` (rows summing to zero). Its
off-diagonal entries :math:`-G_{rs}` are the contact channels: one channel per pair of rim pores
(r, s) of a contact, cubic-law conductance :math:`h^3 S_{rs} / (12\mu)` with
:math:`S_{rs} = \max(0, -G_{rs})` (a negative coupling, from obtuse triangles, is dropped). This is
the sheet's own flux at any uniform aperture h. A channel's ``length`` is the distance between the
two pores' centroids and its ``width`` :math:`b = S_{rs} L` (so that :math:`h^3 b / (12 \mu L)` is
its conductance), at most the length of the sheet's boundary: no strip across a sheet is wider than
the sheet's whole edge. The bound holds on sound meshes by itself (b at most 0.75 of it on the §4
bar's first mesh), and it caps the sheets of a mesh with flat cells, whose flat triangles have
cotangent weights without bound (S up to 5e4 and b up to 262 m measured on a remeshed cracked bar).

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

__all__ = ["ContactSheets", "contact_sheets", "contact_channel_geometry", "attach_contact_channels", "sheet_stiffness",
           "sheet_perimeters"]

_EDGES = np.array([[0, 1], [1, 2], [2, 0]])
_TET_EDGES = np.array([[0, 1], [0, 2], [0, 3], [1, 2], [1, 3], [2, 3]])


@dataclass(frozen=True)
class ContactSheets:
    """The topology of the contact sheets of a mesh (fixed until remesh); S contacts.

    ``pairs`` (S, 2) the two spheres of each contact (a < b); ``sheet_face`` (n,) interior faces of
    the sheets, grouped by contact (``face_start`` (S + 1,) offsets); ``sheet_node`` the nodes of
    each contact's sheet (``node_start`` offsets) and ``face_local`` (n, 3) each face's nodes among
    them; rim links ``link_node`` / ``link_pore`` (positions among the contact's sheet nodes and
    rim pores, ``link_start`` offsets) with ``link_weight`` (1 / pores around the node);
    ``rim_pores`` the distinct rim pores of each contact (``rim_start`` offsets); the channels
    ``channel_contact`` (K,), ``channel_vp`` (K, 2) and their pores' positions among the contact's
    rim pores ``channel_local`` (K, 2).
    """

    pairs: np.ndarray
    sheet_face: np.ndarray
    face_start: np.ndarray
    sheet_node: np.ndarray
    node_start: np.ndarray
    face_local: np.ndarray
    link_node: np.ndarray
    link_pore: np.ndarray
    link_weight: np.ndarray
    link_start: np.ndarray
    rim_pores: np.ndarray
    rim_start: np.ndarray
    channel_contact: np.ndarray
    channel_vp: np.ndarray
    channel_local: np.ndarray

    @property
    def n_channels(self) -> int:
        return len(self.channel_contact)


def _edge_keys(a, b, n):
    lo, hi = np.minimum(a, b), np.maximum(a, b)
    return lo * n + hi


def _grouped_unique(group, value, n_groups):
    """Distinct ``value`` per ``group`` (both int arrays): ``(start (n_groups + 1,), values, local)``
    with ``local`` the position of each input among its group's distinct values."""
    if len(group) == 0:
        return np.zeros(n_groups + 1, np.int64), np.zeros(0, np.int64), np.zeros(0, np.int64)
    big = int(value.max()) + 1
    key = group.astype(np.int64) * big + value
    uniq, inverse = np.unique(key, return_inverse=True)
    start = np.searchsorted(uniq // big, np.arange(n_groups + 1)).astype(np.int64)
    local = inverse.ravel() - start[group]
    return start, (uniq % big).astype(np.int64), local.astype(np.int64)


def contact_sheets(mesh) -> ContactSheets:
    """The contact sheets of ``mesh`` and the channels they give (module docstring); vectorised."""
    n_nodes = len(mesh.nodes)
    fc = mesh.face_cells
    kind, part = mesh.cell_kind[fc], mesh.cell_particle[fc]
    sheet = (kind[:, 0] == SOLID) & (kind[:, 1] == SOLID) & (part[:, 0] != part[:, 1])
    faces = np.flatnonzero(sheet)
    pa, pb = np.minimum(part[faces, 0], part[faces, 1]), np.maximum(part[faces, 0], part[faces, 1])
    n_p = max(int(mesh.cell_particle.max(initial=-1)) + 1, 1)
    pair_key = pa * n_p + pb
    order = np.argsort(pair_key, kind="stable")
    faces, pair_key = faces[order], pair_key[order]
    keys, face_contact = np.unique(pair_key, return_inverse=True)
    face_contact = face_contact.ravel().astype(np.int64)
    pairs = np.stack([keys // n_p, keys % n_p], axis=1).astype(np.int64)
    n_contacts = len(keys)
    face_start = np.searchsorted(face_contact, np.arange(n_contacts + 1)).astype(np.int64)
    tri = mesh.face_nodes[faces]
    node_start, sheet_node, local = _grouped_unique(np.repeat(face_contact, 3), tri.ravel(), n_contacts)
    face_local = local.reshape(-1, 3)

    # rim edges: edges of one face only of their sheet; the fluid cells containing them
    ea, eb = tri[:, _EDGES[:, 0]].ravel(), tri[:, _EDGES[:, 1]].ravel()
    e_face = np.repeat(np.arange(len(faces)), 3)
    ce = face_contact[e_face]
    e_key = _edge_keys(ea, eb, n_nodes)
    _, inverse, counts = np.unique(ce * (n_nodes * n_nodes) + e_key, return_inverse=True, return_counts=True) \
        if len(ce) else (None, np.zeros(0, np.int64), np.zeros(0, np.int64))
    rim = counts[inverse.ravel()] == 1 if len(ce) else np.zeros(0, bool)
    fluid = np.flatnonzero(mesh.cell_kind == FLUID)
    tet = mesh.cells[fluid]
    f_key = _edge_keys(tet[:, _TET_EDGES[:, 0]].ravel(), tet[:, _TET_EDGES[:, 1]].ravel(), n_nodes)
    f_vp = np.repeat(mesh.cell_vp[fluid], 6)
    o = np.argsort(f_key, kind="stable")
    f_key, f_vp = f_key[o], f_vp[o]
    occ = np.flatnonzero(rim)
    lo = np.searchsorted(f_key, e_key[occ], side="left")
    n_around = np.searchsorted(f_key, e_key[occ], side="right") - lo
    rep = np.repeat(np.arange(len(occ)), n_around)
    pos = lo[rep] + (np.arange(int(n_around.sum())) - np.repeat(np.cumsum(n_around) - n_around, n_around))
    # each rim edge's pores, for both of its nodes: (contact, node, pore), distinct
    link_contact = np.concatenate([ce[occ[rep]]] * 2)
    link_node_global = np.concatenate([ea[occ[rep]], eb[occ[rep]]])
    link_vp = np.concatenate([f_vp[pos]] * 2).astype(np.int64)
    if len(link_contact):
        trip = np.unique(np.stack([link_contact, link_node_global, link_vp], axis=1), axis=0)
    else:
        trip = np.zeros((0, 3), np.int64)
    link_contact, link_node_global, link_vp = trip[:, 0], trip[:, 1], trip[:, 2]
    link_start = np.searchsorted(link_contact, np.arange(n_contacts + 1)).astype(np.int64)
    # position of each link's node among its contact's sheet nodes (sheet_node is sorted per contact)
    link_node = np.empty(len(trip), np.int64)
    if len(trip):
        big = n_nodes
        link_node = np.searchsorted(np.repeat(np.arange(n_contacts), np.diff(node_start)) * big + sheet_node,
                                    link_contact * big + link_node_global) - node_start[link_contact]
    per_node = np.unique(link_contact * n_nodes + link_node_global, return_inverse=True, return_counts=True) \
        if len(trip) else (None, np.zeros(0, np.int64), np.zeros(0, np.int64))
    link_weight = 1.0 / per_node[2][per_node[1].ravel()] if len(trip) else np.zeros(0)
    rim_start, rim_pores, link_pore = _grouped_unique(link_contact, link_vp, n_contacts)
    # the channels: every pair of distinct rim pores of a contact
    n_rim = np.diff(rim_start)
    channel_contact = np.repeat(np.arange(n_contacts), n_rim * (n_rim - 1) // 2).astype(np.int64)
    channel_local = _pair_indices(n_rim)
    base = rim_start[channel_contact]
    channel_vp = np.stack([rim_pores[base + channel_local[:, 0]], rim_pores[base + channel_local[:, 1]]], axis=1)
    return ContactSheets(pairs, faces.astype(np.int64), face_start, sheet_node, node_start,
                         np.ascontiguousarray(face_local), link_node.astype(np.int64), link_pore, link_weight,
                         link_start, rim_pores, rim_start, channel_contact, channel_vp.astype(np.int64),
                         np.ascontiguousarray(channel_local))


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
def _reduce_kernel(face_start, node_start, face_local, stiffness, link_start, link_node, link_pore, link_weight,
                   rim_start, channel_start, channel_local, shape):
    """Per contact: the sheet's P1 stiffness, its Schur complement onto the rim nodes, mapped to
    the rim pores (G = W^T S W); writes max(0, -G_rs) of each channel (r, s) into ``shape``."""
    for c in range(face_start.size - 1):
        nr = rim_start[c + 1] - rim_start[c]
        if nr < 2:
            continue
        nn = node_start[c + 1] - node_start[c]
        K = np.zeros((nn, nn))
        for f in range(face_start[c], face_start[c + 1]):
            for a in range(3):
                for b in range(3):
                    K[face_local[f, a], face_local[f, b]] += stiffness[f, a, b]
        is_rim = np.zeros(nn, dtype=np.bool_)
        for k in range(link_start[c], link_start[c + 1]):
            is_rim[link_node[k]] = True
        n_dir = 0
        pos = np.empty(nn, dtype=np.int64)
        for u in range(nn):
            if is_rim[u]:
                pos[u] = n_dir
                n_dir += 1
        n_int = 0
        for u in range(nn):
            if not is_rim[u]:
                pos[u] = n_int
                n_int += 1
        Krr = np.zeros((n_dir, n_dir))
        Kri = np.zeros((n_dir, n_int))
        Kii = np.zeros((n_int, n_int))
        for u in range(nn):
            for v in range(nn):
                if is_rim[u] and is_rim[v]:
                    Krr[pos[u], pos[v]] = K[u, v]
                elif is_rim[u]:
                    Kri[pos[u], pos[v]] = K[u, v]
                elif not is_rim[v]:
                    Kii[pos[u], pos[v]] = K[u, v]
        if n_int > 0:
            scale = 0.0
            for u in range(n_int):
                scale = max(scale, abs(Kii[u, u]))
            for u in range(n_int):  # sheet pieces with no rim are singular; they carry nothing
                Kii[u, u] += 1e-12 * scale + 1e-300
            S = Krr - Kri @ np.linalg.solve(Kii, np.ascontiguousarray(Kri.T))
        else:
            S = Krr
        W = np.zeros((n_dir, nr))
        for k in range(link_start[c], link_start[c + 1]):
            W[pos[link_node[k]], link_pore[k]] += link_weight[k]
        G = W.T @ S @ W
        for k in range(channel_start[c], channel_start[c + 1]):
            shape[k] = max(-G[channel_local[k, 0], channel_local[k, 1]], 0.0)


def sheet_stiffness(nodes, triangles):
    r"""P1 stiffness of triangles in 3D (n, 3, 3) [-]: :math:`K_{ab} = e_a \cdot e_b / (4A)` with
    :math:`e_a` the edge vector opposite node a and A the area (the cotangent formula)."""
    p = nodes[triangles]
    e = np.stack([p[:, 2] - p[:, 1], p[:, 0] - p[:, 2], p[:, 1] - p[:, 0]], axis=1)
    area = 0.5 * np.linalg.norm(np.cross(e[:, 0], e[:, 1]), axis=1)
    return np.einsum("fai,fbi->fab", e, e) / np.maximum(4.0 * area, 1e-300)[:, None, None]


def sheet_perimeters(nodes, face_nodes, sheets: ContactSheets) -> np.ndarray:
    """Length of each contact sheet's boundary (S,) [m]: its edges that belong to one of its faces only."""
    tri = face_nodes[sheets.sheet_face]
    contact = np.repeat(np.repeat(np.arange(len(sheets.pairs)), np.diff(sheets.face_start)), 3)
    a, b = tri.ravel(), tri[:, [1, 2, 0]].ravel()
    n = len(nodes)
    _, inverse, counts = np.unique((contact * n + np.minimum(a, b)) * n + np.maximum(a, b), return_inverse=True,
                                   return_counts=True)
    once = counts[inverse.ravel()] == 1
    edge = np.linalg.norm(nodes[a[once]] - nodes[b[once]], axis=1)
    return np.bincount(contact[once], edge, minlength=len(sheets.pairs))


def contact_channel_geometry(mesh, sheets: ContactSheets):
    """Length L [m], dimensionless conductance factor S [-] and width b = S L [m], at most the length
    of the sheet's boundary, of the contact channels (K,) at the mesh's current nodes (module docstring)."""
    stiffness = sheet_stiffness(mesh.nodes, mesh.face_nodes[sheets.sheet_face])
    channel_start = np.searchsorted(sheets.channel_contact, np.arange(len(sheets.pairs) + 1)).astype(np.int64)
    shape = np.zeros(sheets.n_channels)
    _reduce_kernel(sheets.face_start, sheets.node_start, sheets.face_local, np.ascontiguousarray(stiffness),
                   sheets.link_start, sheets.link_node, sheets.link_pore, sheets.link_weight, sheets.rim_start,
                   channel_start, sheets.channel_local, shape)
    c = mesh.centroids[mesh.fluid_cells]
    length = np.linalg.norm(c[sheets.channel_vp[:, 1]] - c[sheets.channel_vp[:, 0]], axis=1) \
        if sheets.n_channels else np.zeros(0)
    width = np.minimum(shape * length, sheet_perimeters(mesh.nodes, mesh.face_nodes, sheets)[sheets.channel_contact])
    return length, shape, width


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
