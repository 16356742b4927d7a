"""Cell-centred finite-volume operators of heat conduction on the shared tetrahedra (the upwind
advection operator: :mod:`solvers.thermal.advection_operator`).

All functions take the mesh arrays and return numpy / scipy.sparse objects. The semi-discrete
energy balance of cell i is

.. math:: C_i \\, dT_i/dt = -(K T)_i + s_i, \\qquad C_i = \\rho_i c_{p,i} V_i \\; [J/K]

with K [W/K] the conduction (and, added to it, advection) matrix and s [W] the boundary sources.

**Two-point flux, harmonic face conductance.** Across the interior face f between cells a and b
(unit normal n from a to b, area A, normal distances of the centroids to the face plane
:math:`d_a = (x_f - x_a)\\cdot n`, :math:`d_b = (x_b - x_f)\\cdot n`):

.. math:: Q_f = G_f (T_a - T_b), \\qquad G_f = \\frac{A}{d_a/\\lambda_a + d_b/\\lambda_b}

i.e. two conductors in series. It is consistent only where the centroid line
:math:`\\delta = x_b - x_a` is parallel to n, which tetrahedra almost never satisfy (on the
Kuhn-split box it is off by O(1) and the error does not vanish under refinement).

**Non-orthogonal correction** (``nonorthogonal_correction=True``): with
:math:`\\nabla T \\cdot n = (T_b - T_a)/(\\delta\\cdot n) + \\nabla T \\cdot k`,
:math:`k = n - \\delta/(\\delta\\cdot n)`, the flux gets the term
:math:`-\\lambda_f A \\, k \\cdot \\overline{\\nabla T}_f` with :math:`\\lambda_f = G_f (d_a+d_b)/A`
and the face gradient interpolated linearly from least-squares cell gradients. The gradients are
linear in T, so the corrected operator is still a sparse matrix (wider stencil), exact for linear
fields, and conservative (each face flux leaves one cell and enters the other). Faces where the
correction would couple too strongly (:func:`correctable`; ~4% of a packing mesh's faces, none
of the Kuhn-split box's) keep the plain two-point flux. Each cell's gradient then enters the
correction with a weight :math:`\\psi_c \\in [0, 1]`
(:func:`~solvers.thermal.dissipative_correction.dissipative_cell_weights`) that keeps the symmetric
part of K positive semi-definite, so the corrected operator has no growing mode (without it the §3
bar at resolution 96 grew to 1e7 K); ψ = 1 in every cell of the Kuhn-split box of cubes.
Measured on the cooled bar of the paper's §3 (2 mm Kuhn cells): 2.9 K error without the
correction, 0.018 K with it, second order.

Boundary faces: ``temperature`` (Dirichlet, the face value enters like a neighbour at distance
:math:`d = (x_f - x_c)\\cdot n`), ``flux`` (a given heat flux q [W/m^2] into the specimen) and
``adiabatic``; ``flux`` and ``adiabatic`` faces also constrain the least-squares gradient to
:math:`\\lambda \\nabla T\\cdot n = q`.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property

import numpy as np
import scipy.sparse as sp
from numba import njit

from solvers.thermal.advection_kernels import geometry_lag_kernel
from solvers.thermal.dissipative_correction import dissipative_cell_weights

ADIABATIC, TEMPERATURE, FLUX = 0, 1, 2
KIND_CODE = {"adiabatic": ADIABATIC, "temperature": TEMPERATURE, "flux": FLUX}


def boundary_face_conditions(mesh, boundary):
    """Per boundary face: kind code (G,) int and value (G,) from ``boundary.items()`` (tag, condition)."""
    from cosim.mesh.geometry import BOUNDARY_TAGS

    kind = np.zeros(len(mesh.boundary_cell), dtype=np.int64)
    value = np.zeros(len(mesh.boundary_cell))
    for tag, cond in boundary.items():
        faces = mesh.boundary_tag == BOUNDARY_TAGS.index(tag)
        kind[faces] = KIND_CODE[cond.kind]
        value[faces] = cond.value
    return kind, value


def face_normal_distances(mesh):
    """Normal distances [m] of the centroids to the face planes: interior ``(d_a, d_b)`` (F,) each,
    boundary ``d`` (G,). Always positive for a tetrahedron (its centroid is inside it)."""
    fa, fb = mesh.face_cells[:, 0], mesh.face_cells[:, 1]
    d_a = np.einsum("ij,ij->i", mesh.face_centroid - mesh.centroids[fa], mesh.face_normal)
    d_b = np.einsum("ij,ij->i", mesh.centroids[fb] - mesh.face_centroid, mesh.face_normal)
    d_bnd = np.einsum("ij,ij->i", mesh.boundary_centroid - mesh.centroids[mesh.boundary_cell], mesh.boundary_normal)
    return d_a, d_b, d_bnd


def cell_heights(nodes, cells):
    """Smallest altitude of each tetrahedron [m], :math:`h_c = 3 V_c / \\max_k A_{c,k}` (the distance of
    a vertex to the plane of the largest face): the shortest length the cell's face geometry
    (normal distances, normals) is measured on. ``nodes`` (N, 3) [m], ``cells`` (M, 4)."""
    out = np.empty(len(cells))
    _cell_heights_kernel(np.ascontiguousarray(nodes, dtype=np.float64), np.ascontiguousarray(cells, dtype=np.int64), out)
    return out


@njit(cache=True)
def _cross(u0, u1, u2, v0, v1, v2):
    return u1 * v2 - u2 * v1, u2 * v0 - u0 * v2, u0 * v1 - u1 * v0


@njit(cache=True)
def _cell_heights_kernel(nodes, cells, out):
    """:func:`cell_heights` per cell: the volume :math:`|((x_1 - x_0) \\times (x_2 - x_0)) \\cdot (x_3 - x_0)| / 6`
    and the four face areas :math:`|(x_b - x_a) \\times (x_c - x_a)| / 2`, in numpy's order of operations."""
    faces = ((1, 2, 3), (0, 2, 3), (0, 1, 3), (0, 1, 2))
    for c in range(cells.shape[0]):
        x = nodes[cells[c, 0]]
        e1, e2, e3 = nodes[cells[c, 1]] - x, nodes[cells[c, 2]] - x, nodes[cells[c, 3]] - x
        n0, n1, n2 = _cross(e1[0], e1[1], e1[2], e2[0], e2[1], e2[2])
        volume = abs(n0 * e3[0] + n1 * e3[1] + n2 * e3[2]) / 6.0
        largest = 0.0
        for a, b, d in faces:
            pa, pb, pd = nodes[cells[c, a]], nodes[cells[c, b]], nodes[cells[c, d]]
            m0, m1, m2 = _cross(pb[0] - pa[0], pb[1] - pa[1], pb[2] - pa[2], pd[0] - pa[0], pd[1] - pa[1], pd[2] - pa[2])
            largest = max(largest, 0.5 * np.sqrt(m0 * m0 + m1 * m1 + m2 * m2))
        out[c] = 3.0 * volume / max(largest, 1e-300)


def geometry_lag(nodes, reference_nodes, cells, heights) -> float:
    """:math:`\\max_c \\max_{n \\in c} |x_n - x_n^{ref}| / h_c` [-]: the largest displacement of a node
    since ``reference_nodes`` relative to the smallest altitude ``heights`` (M,) [m] of a cell it
    belongs to (:func:`cell_heights` at the reference). A face's normal distances and normal change
    by at most about this fraction; past any tolerance for a degenerate reference cell (h = 0: the largest float, inf unmoved)."""
    if len(cells) == 0:
        return 0.0
    return float(geometry_lag_kernel(np.asarray(nodes, dtype=np.float64), np.asarray(reference_nodes, dtype=np.float64),
                                     np.asarray(cells), np.asarray(heights, dtype=np.float64)))  # one compiled pass


def harmonic_face_conductance(area, d_a, d_b, lam_a, lam_b):
    """:math:`G = A / (d_a/\\lambda_a + d_b/\\lambda_b)` [W/K]: two half-cell conductors in series."""
    return area / (d_a / lam_a + d_b / lam_b)


def least_squares_weights(mesh, kind):
    """The weights of the least-squares cell gradients (see :func:`least_squares_gradient`):
    ``w_a`` (F, 3) with ``grad_a += w_a (T_b - T_a)``, ``w_b`` (F, 3) with ``grad_b += w_b (T_a - T_b)``,
    ``w_d`` (G_D, 3) with ``grad_c += w_d (T_f - T_c)`` (Dirichlet faces), ``w_n`` (G_N, 3) with
    ``grad_c += w_n q / lam_c`` (flux and adiabatic faces) [1/m]."""
    m = mesh.n_cells
    fa, fb = mesh.face_cells[:, 0], mesh.face_cells[:, 1]
    delta = mesh.centroids[fb] - mesh.centroids[fa]
    inv_len2 = 1.0 / np.einsum("ij,ij->i", delta, delta)
    bc = mesh.boundary_cell
    dirichlet = kind == TEMPERATURE
    dbd = mesh.boundary_centroid[dirichlet] - mesh.centroids[bc[dirichlet]]
    dbd_inv_len2 = 1.0 / np.einsum("ij,ij->i", dbd, dbd)
    neumann = ~dirichlet
    nn = mesh.boundary_normal[neumann]

    outer = np.einsum("ij,ik->ijk", delta, delta) * inv_len2[:, None, None]
    # the normal matrices: the sums np.add.at gives over fa, fb, the Dirichlet and the other boundary faces
    # in turn; bincount adds in the order of its input, so the same sums in the same order, ~4x faster
    cells = np.concatenate([fa, fb, bc[dirichlet], bc[neumann]])
    terms = np.ascontiguousarray(np.concatenate([outer, outer, np.einsum("ij,ik->ijk", dbd, dbd) * dbd_inv_len2[:, None, None],
                                                 np.einsum("ij,ik->ijk", nn, nn)]).reshape(-1, 9).T)
    normal = np.stack([np.bincount(cells, terms[i], minlength=m) for i in range(9)], axis=1).reshape(m, 3, 3)
    scale = np.trace(normal, axis1=1, axis2=2)
    ninv = np.empty_like(normal)
    good = np.abs(np.linalg.det(normal)) > 1e-9 * np.maximum(scale, 1e-300) ** 3
    ninv[good] = np.linalg.inv(normal[good])
    if not np.all(good):
        ninv[~good] = np.linalg.pinv(normal[~good])

    w_a = np.einsum("ijk,ik->ij", ninv[fa], delta) * inv_len2[:, None]  # grad_a += w_a (T_b - T_a)
    w_b = -np.einsum("ijk,ik->ij", ninv[fb], delta) * inv_len2[:, None]  # grad_b += w_b (T_a - T_b)
    w_d = np.einsum("ijk,ik->ij", ninv[bc[dirichlet]], dbd) * dbd_inv_len2[:, None]  # grad_c += w_d (T_f - T_c)
    w_n = np.einsum("ijk,ik->ij", ninv[bc[neumann]], nn)  # grad_c += w_n q / lam_c
    return w_a, w_b, w_d, w_n


def least_squares_gradient(mesh, kind, boundary_gamma, lam, weights=None):
    """Least-squares cell gradients as an affine map ``grad = Gmat @ T + g0``, (3M, M) and (3M,).

    Rows of cell c (each in gradient units, equally weighted): every face neighbour j,
    :math:`\\delta_j\\cdot g/|\\delta_j| = (T_j - T_c)/|\\delta_j|`; every Dirichlet face (value
    ``T_f`` at its centroid) likewise; every flux/adiabatic face :math:`n\\cdot g = q/\\lambda_c`
    (``boundary_gamma`` holds q [W/m^2]). Exact for linear fields. Row index of component k of
    cell c's gradient: ``3 c + k``. Returns ``gmat``, ``g0`` (the flux-face part of the constant),
    and ``w_d`` (G_D, 3), the weights of the Dirichlet face values (the caller adds ``w_d T_f`` to ``g0``).
    ``weights``: :func:`least_squares_weights` if already computed.
    """
    m = mesh.n_cells
    fa, fb = mesh.face_cells[:, 0], mesh.face_cells[:, 1]
    bc = mesh.boundary_cell
    dirichlet = kind == TEMPERATURE
    neumann = ~dirichlet
    w_a, w_b, w_d, w_n = least_squares_weights(mesh, kind) if weights is None else weights
    k3 = np.arange(3)
    rows = np.concatenate([
        (3 * fa[:, None] + k3).ravel(), (3 * fa[:, None] + k3).ravel(),
        (3 * fb[:, None] + k3).ravel(), (3 * fb[:, None] + k3).ravel(),
        (3 * bc[dirichlet][:, None] + k3).ravel(),
    ])
    cols = np.concatenate([
        np.repeat(fb, 3), np.repeat(fa, 3), np.repeat(fa, 3), np.repeat(fb, 3), np.repeat(bc[dirichlet], 3),
    ])
    vals = np.concatenate([w_a.ravel(), -w_a.ravel(), w_b.ravel(), -w_b.ravel(), -w_d.ravel()])
    gmat = sp.csr_matrix((vals, (rows, cols)), shape=(3 * m, m))
    g0 = np.zeros(3 * m)
    cn = bc[neumann]
    np.add.at(g0, (3 * cn[:, None] + k3).ravel(), (w_n * (boundary_gamma[neumann] / lam[cn])[:, None]).ravel())
    return gmat, g0, w_d


#: a face keeps its non-orthogonal correction while the correction couples it to its neighbours by at
#: most this multiple of its two-point conductance (see :func:`correctable`)
MAX_CORRECTION_COUPLING = 2.2


def correctable(h_faces, gmat, conductance, max_coupling: float = MAX_CORRECTION_COUPLING):
    """The correction rows ``h_faces`` (faces x 3M) of the faces whose correction is safe, zero elsewhere.

    A face's correction flux is ``(h_faces @ gmat) T``: a sum over the cells of the two gradient
    stencils. Its coupling ratio is :math:`r_f = \\sum_j |(H G)_{fj}| / G_f`, the weight of those
    cells relative to the face's own two-point conductance. On the Kuhn-split box r <= 1.75 on cubes
    and <= 2.17 on 5:1 hexahedra, so every face is corrected there (and the verification holds);
    on a packing mesh (porosity 0.35, 55k cells) 4% of the faces exceed 2.2, up to r = 13 (faces
    nearly tangent to their centroid line, cells with nearly coplanar neighbours); corrected, they
    turned diagonals negative and BiCGSTAB diverged (at a cut of 2.5 still). Those faces keep the
    plain two-point flux, consistent only to the extent they are orthogonal.
    """
    return sp.diags(coupling_ok(h_faces, gmat, conductance, max_coupling).astype(np.float64)) @ h_faces


def coupling_ok(h_faces, gmat, conductance, max_coupling: float = MAX_CORRECTION_COUPLING):
    """Bool (faces,): the coupling ratio of :func:`correctable` is at most ``max_coupling``."""
    ratio = np.asarray(abs(h_faces @ gmat).sum(axis=1)).ravel() / conductance
    return ratio <= max_coupling


@dataclass
class ConductionParts:
    """The conduction operator as face fluxes, for the linear and the limited (monotone) assembly.

    Interior face f (from cell a to cell b): two-point flux :math:`G_f (T_a - T_b)` plus the
    non-orthogonal correction flux :math:`(H_i T + h_i)_f` [W]; Dirichlet face j of cell c (held
    at :math:`T_{f,j}`): :math:`g_j (T_c - T_{f,j}) + (H_b T + h_b)_j` leaving c; ``flux_source``
    (M,) [W] the given heat flux q A into the cells. ``correction_int`` / ``correction_bnd`` are
    None without the correction.
    """

    div: sp.csr_matrix  #: (F, M) +1 at a, -1 at b
    select: sp.csr_matrix  #: (D, M) 1 at the cell of each Dirichlet face
    conductance: np.ndarray  #: G_f (F,) [W/K]
    boundary_conductance: np.ndarray  #: g_j (D,) [W/K]
    held: np.ndarray  #: T_f,j (D,) [K]
    dirichlet: np.ndarray  #: boundary-face indices of the Dirichlet faces (D,)
    flux_source: np.ndarray  #: (M,) [W]
    correction_int: tuple | None = None  #: (H_i (F, M) csr [W/K], h_i (F,) [W])
    correction_bnd: tuple | None = None  #: (H_b (D, M) csr [W/K], h_b (D,) [W])
    cell_weight: np.ndarray | None = None  #: psi_c (M,) of each cell's gradient in the correction (1: unlimited)

    def two_point_matrix(self, conductance, boundary_conductance):
        """K (M, M) csr [W/K] and s (M,) [W] of a two-point flux with the given face conductances."""
        k_mat = self.div.T @ sp.diags(conductance) @ self.div + self.select.T @ sp.diags(boundary_conductance) @ self.select
        return k_mat.tocsr(), self.flux_source + self.select.T @ (boundary_conductance * self.held)

    @cached_property
    def plain(self):
        """K, s of the plain two-point flux (:meth:`two_point_matrix` of the face conductances), built once."""
        return self.two_point_matrix(self.conductance, self.boundary_conductance)

    @cached_property
    def _linear(self):
        k_mat, s = self.plain
        if self.correction_int is not None:
            (h_i, c_i), (h_b, c_b) = self.correction_int, self.correction_bnd
            k_mat = (k_mat + self.div.T @ h_i + self.select.T @ h_b).tocsr()
            s = s - self.div.T @ c_i - self.select.T @ c_b
        return k_mat, s

    def linear_matrix(self):
        """K and s of the two-point flux plus the (unlimited, linear) correction (built once; not to be
        changed in place)."""
        return self._linear


def _face_rows(p_a, p_b, cells_a, cells_b, n_cells):
    """(faces, 3M) csr: row f holds ``p_a[f]`` at the gradient of ``cells_a[f]`` and (if given) ``p_b[f]``
    at that of ``cells_b[f]``, so that ``rows @ gmat @ T`` is the faces' correction flux."""
    k3 = np.arange(3)
    nf = len(cells_a)
    if p_b is None:
        rows, cols, vals = np.repeat(np.arange(nf), 3), (3 * cells_a[:, None] + k3).ravel(), p_a.ravel()
    else:
        rows = np.repeat(np.arange(nf), 6)
        cols = np.concatenate([3 * cells_a[:, None] + k3, 3 * cells_b[:, None] + k3], axis=1).ravel()
        vals = np.concatenate([p_a, p_b], axis=1).ravel()
    return sp.csr_matrix((vals, (rows, cols)), shape=(nf, 3 * n_cells))


def conduction_parts(mesh, lam, kind, value, correction: bool = True, max_coupling: float = MAX_CORRECTION_COUPLING,
                     dissipative: bool = True):
    """The :class:`ConductionParts` of the conduction operator (see :func:`conduction_operator`).

    ``dissipative``: weigh each cell's gradient in the correction by
    :func:`~solvers.thermal.dissipative_correction.dissipative_cell_weights` (the symmetric part of K
    then is positive semi-definite: no growing mode); False gives the correction filtered by
    :func:`correctable` alone."""
    m = mesh.n_cells
    fa, fb = mesh.face_cells[:, 0], mesh.face_cells[:, 1]
    d_a, d_b, d_bnd = face_normal_distances(mesh)
    g_face = harmonic_face_conductance(mesh.face_area, d_a, d_b, lam[fa], lam[fb])
    nf = len(fa)
    div = sp.csr_matrix((np.r_[np.ones(nf), -np.ones(nf)], (np.r_[np.arange(nf), np.arange(nf)], np.r_[fa, fb])), shape=(nf, m))

    bc = mesh.boundary_cell
    dirichlet = np.flatnonzero(kind == TEMPERATURE)
    cd = bc[dirichlet]
    g_bnd = lam[cd] * mesh.boundary_area[dirichlet] / d_bnd[dirichlet]
    nd = len(dirichlet)
    sel = sp.csr_matrix((np.ones(nd), (np.arange(nd), cd)), shape=(nd, m))
    s = np.zeros(m)
    flux = np.flatnonzero(kind == FLUX)
    np.add.at(s, bc[flux], value[flux] * mesh.boundary_area[flux])
    parts = ConductionParts(div, sel, g_face, g_bnd, value[dirichlet].astype(np.float64), dirichlet, s)
    if not correction:
        return parts

    gamma = np.where(kind == FLUX, value, 0.0)
    weights = least_squares_weights(mesh, kind)
    gmat, g0, w_d = least_squares_gradient(mesh, kind, gamma, lam, weights)
    k3 = np.arange(3)
    np.add.at(g0, (3 * cd[:, None] + k3).ravel(), (w_d * value[dirichlet][:, None]).ravel())
    # interior faces: correction flux -lambda_f A k . (beta_a psi_a g_a + beta_b psi_b g_b)
    delta = mesh.centroids[fb] - mesh.centroids[fa]
    dn = d_a + d_b
    kvec = mesh.face_normal - delta / dn[:, None]
    coef = -(g_face * dn)[:, None] * kvec  # lambda_f A = G_f (d_a + d_b)
    p_a, p_b = coef * (d_b / dn)[:, None], coef * (d_a / dn)[:, None]  # beta_a = d_b / dn, beta_b = d_a / dn
    # Dirichlet faces: -lambda_c A k . psi_c g_c with k = n - delta_f / (delta_f . n)
    dbd = mesh.boundary_centroid[dirichlet] - mesh.centroids[cd]
    kb = mesh.boundary_normal[dirichlet] - dbd / d_bnd[dirichlet][:, None]
    p_d = -(lam[cd] * mesh.boundary_area[dirichlet])[:, None] * kb
    # first filter: faces whose correction couples too strongly keep the two-point flux
    keep_i = coupling_ok(_face_rows(p_a, p_b, fa, fb, m), gmat, g_face, max_coupling)
    keep_b = coupling_ok(_face_rows(p_d, None, cd, None, m), gmat, g_bnd, max_coupling)
    p_a, p_b, p_d = p_a * keep_i[:, None], p_b * keep_i[:, None], p_d * keep_b[:, None]
    psi = np.ones(m)
    if dissipative:  # then the cell weights that keep the operator dissipative (solvers.thermal.dissipative_correction)
        w_a, w_b, w_dd = weights[0], weights[1], weights[2]
        psi = dissipative_cell_weights(m, (fa, fb, w_a, w_b, p_a, p_b, g_face), (cd, w_dd, p_d, g_bnd))
    parts.cell_weight = psi
    h_int = _face_rows(p_a * psi[fa][:, None], p_b * psi[fb][:, None], fa, fb, m)
    h_bnd = _face_rows(p_d * psi[cd][:, None], None, cd, None, m)
    parts.correction_int = ((h_int @ gmat).tocsr(), h_int @ g0)
    parts.correction_bnd = ((h_bnd @ gmat).tocsr(), h_bnd @ g0)
    return parts


def conduction_operator(mesh, lam, kind, value, correction: bool = True, max_coupling: float = MAX_CORRECTION_COUPLING,
                        dissipative: bool = True):
    """Conduction matrix K (M, M) csr [W/K] and boundary source s (M,) [W] (two-point flux plus the
    linear non-orthogonal correction): the net heat leaving cell i by conduction is ``(K @ T - s)[i]``.

    ``lam`` (M,) cell conductivities; ``kind``, ``value`` per boundary face (see
    :func:`boundary_face_conditions`; temperature [K] or heat flux into the specimen [W/m^2]).
    """
    return conduction_parts(mesh, lam, kind, value, correction, max_coupling, dissipative).linear_matrix()
