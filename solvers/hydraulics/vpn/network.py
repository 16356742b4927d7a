r"""Array functions of the pore network: boundary half-channels, pore balances, stability limit, forces.

Conventions: V pores (virtual pores = fluid cells), C channels ``(i, j)`` with fluxes positive
from i to j, boundary half-channels from a pore to a face where the pressure is held.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from cosim.mesh import FLUID
from cosim.mesh.geometry import channel_geometry, tet_node_gradient
from solvers.hydraulics.apertures import face_aperture, gap_aperture

__all__ = [
    "boundary_arrays",
    "boundary_half_channels",
    "gap_apertures",
    "boundary_face_outflow",
    "net_outflow",
    "two_phase_rates",
    "pore_capacitance",
    "pressure_step_limit",
    "interface_faces",
    "particle_fluid_forces",
    "channel_shear_owners",
]


def boundary_arrays(mesh, options, phases: str) -> dict:
    """The boundary conditions of ``options.boundary`` on the fluid boundary faces of ``mesh``.

    Pressure faces: ``held_faces`` (indices into the boundary faces), ``held_pressure`` [Pa],
    ``held_liquid_fraction`` [-] and ``held_temperature`` [K] of the fluid behind them (defaults:
    the initial ones). Mass-flow faces: ``rate_vp`` (their pores), ``rate_value`` [kg/s] into the
    specimen (the face's total shared by area) and ``rate_liquid`` (inflow is liquid).
    """
    fluid_boundary = np.flatnonzero(mesh.cell_vp[mesh.boundary_cell] >= 0)
    parts = {k: [] for k in ("held_faces", "held_pressure", "held_liquid_fraction", "held_temperature",
                             "rate_vp", "rate_faces", "rate_value", "rate_liquid")}
    for tag, bc in options.boundary.items():
        faces = np.intersect1d(mesh.boundary_faces(tag), fluid_boundary)
        ones = np.ones(len(faces))
        if bc.kind == "pressure":
            a = options.initial_liquid_fraction if bc.liquid_fraction is None else bc.liquid_fraction
            t = options.initial_temperature if bc.temperature is None else bc.temperature
            parts["held_faces"].append(faces)
            parts["held_pressure"].append(bc.value * ones)
            parts["held_liquid_fraction"].append({"liquid": 1.0, "gas": 0.0}.get(phases, a) * ones)
            parts["held_temperature"].append(t * ones)
        elif bc.kind == "mass_flow":
            if bc.value > 0 and phases in ("liquid", "gas") and bc.phase != phases:
                raise ValueError(f"hydraulics.boundary.{tag}: {bc.phase} inflow into a single-phase {phases} "
                                 "network; set hydraulics.phases = 'two_phase' (or 'auto')")
            if len(faces) == 0:
                raise ValueError(f"hydraulics.boundary.{tag}: mass_flow on a face that touches no pore")
            area = mesh.boundary_area[faces]
            parts["rate_vp"].append(mesh.cell_vp[mesh.boundary_cell[faces]])
            parts["rate_faces"].append(faces)
            parts["rate_value"].append(bc.value * area / area.sum())
            parts["rate_liquid"].append(np.full(len(faces), bc.phase == "liquid"))
    dtypes = {"held_faces": np.int64, "rate_vp": np.int64, "rate_faces": np.int64, "rate_liquid": bool}
    return {k: (np.concatenate(v) if v else np.zeros(0)).astype(dtypes.get(k, np.float64)) for k, v in parts.items()}


def boundary_half_channels(mesh, faces, gamma: float, aperture: str = "face"):
    r"""Half-channels from each pore to its boundary face (indices ``faces`` into the boundary faces).

    The reservoir behind a face is a ghost pore mirrored through the face centroid f, at
    :math:`c_g = 2 f - c`; the aperture and width are those of the channel c → c_g through the face
    (:func:`cosim.mesh.geometry.channel_geometry`; with ``aperture = "gap"`` as in
    :func:`gap_apertures`), the length is the half :math:`|f - c|`, since the pressure is held on
    the face itself. Returns ``(vp, length, aperture, width)`` [-, m, m, m].
    """
    cells = mesh.boundary_cell[faces]
    c = mesh.centroids[cells]
    f = mesh.boundary_centroid[faces]
    length, gap, span = channel_geometry(mesh.nodes, mesh.boundary_nodes[faces], c, 2.0 * f - c)
    if aperture == "gap":  # the face's projected area from the geometric slot
        h, b = gap_aperture(gap * span, mesh.boundary_gap()[faces], gamma)
    else:
        h, b = face_aperture(gap, span, gamma)
    return mesh.cell_vp[cells], 0.5 * length, h, b


#: the gap aperture of :func:`solvers.hydraulics.apertures.gap_aperture` (its former name here)
gap_apertures = gap_aperture


def net_outflow(n_pores: int, i, j, flux, boundary_vp=None, boundary_flux=None):
    r"""Net mass outflow of every pore, :math:`\sum_f M_f` over its channels and boundary faces [kg/s].

    ``flux`` (C,) is positive from ``i`` to ``j``; ``boundary_flux`` positive out of ``boundary_vp``.
    """
    out = np.bincount(i, weights=flux, minlength=n_pores) - np.bincount(j, weights=flux, minlength=n_pores)
    if boundary_vp is not None and len(boundary_vp):
        out += np.bincount(boundary_vp, weights=boundary_flux, minlength=n_pores)
    return out


def boundary_face_outflow(n_faces: int, held_faces, held_outflow, rate_faces=None, rate_outflow=None):
    """Outflow of one phase through every boundary face (G,) [kg/s], positive OUT of the specimen:
    ``held_outflow`` on the pressure faces ``held_faces``, ``rate_outflow`` on the mass-flow faces
    ``rate_faces`` (indices into the boundary faces), 0 on all others (solid and impervious faces)."""
    out = np.zeros(n_faces)
    np.add.at(out, np.asarray(held_faces, dtype=np.int64), held_outflow)
    if rate_faces is not None and len(rate_faces):
        np.add.at(out, np.asarray(rate_faces, dtype=np.int64), rate_outflow)
    return out


def pore_capacitance(volume, liquid_fraction, liquid_density, liquid_sound2, gas_density, gas_sound2):
    r"""Volume change of the pore fluid per unit pressure at fixed masses [m^3/Pa]:

    .. math:: C = V\left(\frac{\alpha}{\rho_q\, \partial_\rho P_q} + \frac{1 - \alpha}{\rho_p\, \partial_\rho P_p}\right)

    (``*_sound2`` = (dP/drho)_T [Pa m^3/kg]); a phase with zero fraction contributes nothing.
    Linearising the pore balance :math:`m_q/\rho_q + m_p/\rho_p = V` gives
    :math:`C\, dP/dt = \sum_k \dot m_k / \rho_k - \dot V`.
    """
    a = np.asarray(liquid_fraction)
    with np.errstate(invalid="ignore", divide="ignore"):
        liquid = np.where(a > 0.0, a / (liquid_density * liquid_sound2), 0.0)
        gas = np.where(a < 1.0, (1.0 - a) / (gas_density * gas_sound2), 0.0)
    return volume * (liquid + gas)


def pressure_step_limit(capacitance, conductance_sum):
    r"""Largest explicit step of the linearised pressure equation [s]:

    .. math:: \Delta t \le \min_i C_i / S_i ,

    with :math:`S_i = \sum_j \sum_k \rho_{k,up} k_{k,ij} / \rho_{k,i}` [m^3/(Pa s)] the volumetric
    conductance around pore i. The explicit update :math:`P_i' = (1 - \Delta t S_i / C_i) P_i +
    \Delta t \sum_j (\ldots) P_j` is then a convex combination of the old pressures (a discrete
    maximum principle, no oscillation), and by Gershgorin the step is below the Euler stability
    bound :math:`2/\lambda_{max}`. ``inf`` when nothing flows.
    """
    with np.errstate(divide="ignore", invalid="ignore"):
        ratio = np.where(conductance_sum > 0.0, capacitance / conductance_sum, np.inf)
    return float(ratio.min()) if ratio.size else np.inf


def interface_faces(mesh):
    r"""The interior faces between a pore and a particle's solid cell.

    Returns ``(face, vp, particle, sign)``: ``sign * face_normal`` points from the fluid cell into
    the solid one, the direction in which pressure pushes the solid.
    """
    kind = mesh.cell_kind[mesh.face_cells]
    fluid_first = (kind[:, 0] == FLUID) & (kind[:, 1] != FLUID)
    fluid_second = (kind[:, 1] == FLUID) & (kind[:, 0] != FLUID)
    face = np.concatenate([np.flatnonzero(fluid_first), np.flatnonzero(fluid_second)])
    fluid_cell = np.concatenate([mesh.face_cells[fluid_first, 0], mesh.face_cells[fluid_second, 1]])
    solid_cell = np.concatenate([mesh.face_cells[fluid_first, 1], mesh.face_cells[fluid_second, 0]])
    sign = np.concatenate([np.ones(int(fluid_first.sum())), -np.ones(int(fluid_second.sum()))])
    return face, mesh.cell_vp[fluid_cell], mesh.cell_particle[solid_cell], sign


def particle_fluid_forces(n_particles, mesh, faces, excess_pressure, channel_shear_force, owners=None):
    r"""Force of the pore fluid on every particle (P, 3) [N].

    Pressure: :math:`F = (P - P_{ref}) A\, n_{f \to s}` on each face between a pore and a solid
    cell (``faces`` from :func:`interface_faces`; ``excess_pressure`` (V,) [Pa]).

    Wall shear: a channel of gap h, width b and length L carries on its walls the total shear
    :math:`(\tau_{lower} + \tau_{upper}) b L = (P_i - P_j) h b` along its centre line
    (``channel_shear_force`` (C, 3) [N]); it is shared equally by the particles its face's nodes
    ride on (a face all of whose nodes sit on the box gives its shear to the box, not to a particle;
    ``owners``: :func:`channel_shear_owners` of the mesh, computed here when None).
    """
    face, vp, particle, sign = faces
    force = np.zeros((n_particles, 3))
    if len(face):
        add_pressure_forces(force, mesh.nodes, mesh.face_nodes, face, vp, particle, sign, excess_pressure)
    if channel_shear_force is not None and len(channel_shear_force) and n_particles:
        for sel, owner, share in (channel_shear_owners(mesh) if owners is None else owners):
            add_by_owner(force, owner, channel_shear_force[sel] * share[:, None])
    return force


def add_volume_work_forces(force, mesh, excess_pressure, cells=None):
    r"""The pores' pressure forces as the transpose of their volume rates, added to ``force`` (P, 3) [N]:
    :math:`F_o \mathrel{+}= \sum_c (P_c - P_{ref}) \sum_{k \in c,\ \mathrm{owner}(k) = o} \partial V_c/\partial x_k`
    over the fluid cells c and their nodes k riding on particle o (a box node carries nothing;
    :math:`\partial V/\partial x_k` by :func:`cosim.mesh.geometry.tet_node_gradient`). A rigid
    translation ``v`` of the particles then does the power :math:`\sum_o F_o \cdot v_o = \sum_c (P_c - P_{ref})
    \dot V_c`, the pressure-volume work of the network (``hydraulics.pressure_force = "volume_work"``).
    ``cells``: ``mesh.cells[mesh.fluid_cells]`` as C-ordered int64, if the caller keeps it (it changes only
    with the mesh's connectivity)."""
    if not (len(force) and mesh.n_vp):
        return
    if cells is None:
        cells = fluid_cell_nodes(mesh)
    _volume_work_kernel(force, np.ascontiguousarray(mesh.nodes, dtype=np.float64), cells,
                        np.ascontiguousarray(mesh.node_particle, dtype=np.int64),
                        np.ascontiguousarray(excess_pressure, dtype=np.float64))


def fluid_cell_nodes(mesh) -> np.ndarray:
    """The fluid cells' nodes (V, 4) as C-ordered int64, as :func:`add_volume_work_forces` reads them."""
    return np.ascontiguousarray(mesh.cells[mesh.fluid_cells], dtype=np.int64)


@njit(cache=True)
def _volume_work_kernel(force, x, cells, node_particle, excess):
    """:func:`add_volume_work_forces` in one pass: the products ``excess[c] * dV_c/dx_k`` summed per owner from 0
    in the order cell, node (the sums of ``add_by_owner`` over the riding nodes), then added to ``force``."""
    n = force.shape[0]
    tmp = np.zeros((n, 3))
    for c in range(cells.shape[0]):
        for k in range(4):
            o = node_particle[cells[c, k]]
            if 0 <= o < n:
                g0, g1, g2 = tet_node_gradient(x, cells, c, k)
                tmp[o, 0] += excess[c] * g0
                tmp[o, 1] += excess[c] * g1
                tmp[o, 2] += excess[c] * g2
    for p in range(n):
        for a in range(3):
            force[p, a] += tmp[p, a]


def channel_shear_owners(mesh):
    """For each of a channel face's three nodes, ``(channels, particle, share)``: the channels whose node
    rides on a particle, that particle and the channel's share of its shear (1 / the riding nodes) for
    :func:`particle_fluid_forces`; it changes only with the mesh's connectivity."""
    owners = mesh.node_particle[mesh.face_nodes[mesh.channel_face]]  # (C, 3)
    riding = owners >= 0
    count = riding.sum(axis=1)
    share = np.where(count > 0, 1.0 / np.maximum(count, 1), 0.0)
    out = []
    for k in range(3):
        sel = np.flatnonzero(riding[:, k])
        if len(sel):
            out.append((sel, np.ascontiguousarray(owners[sel, k], dtype=np.int64), share[sel]))
    return out


@njit(cache=True)
def add_pressure_forces(force, nodes, face_nodes, face, vp, particle, sign, excess_pressure):
    """``add_by_owner(force, particle, (excess_pressure[vp] * sign)[:, None] * A)`` with ``A`` the area
    vectors ``0.5 (x1 - x0) x (x2 - x0)`` of the faces ``face`` (:func:`cosim.mesh.geometry.triangle_area_vectors`):
    the same products and sums in the same order, in one pass without the (F, 3) temporaries."""
    n = force.shape[0]
    tmp = np.zeros((n, 3))
    a = np.empty(3)
    for e in range(face.shape[0]):
        o = particle[e]
        if o >= n:
            continue
        f = face[e]
        k0, k1, k2 = face_nodes[f, 0], face_nodes[f, 1], face_nodes[f, 2]
        ux, uy, uz = nodes[k1, 0] - nodes[k0, 0], nodes[k1, 1] - nodes[k0, 1], nodes[k1, 2] - nodes[k0, 2]
        vx, vy, vz = nodes[k2, 0] - nodes[k0, 0], nodes[k2, 1] - nodes[k0, 1], nodes[k2, 2] - nodes[k0, 2]
        a[0] = 0.5 * (uy * vz - uz * vy)
        a[1] = 0.5 * (uz * vx - ux * vz)
        a[2] = 0.5 * (ux * vy - uy * vx)
        p = excess_pressure[vp[e]] * sign[e]
        for c in range(3):
            tmp[o, c] += p * a[c]
    for q in range(n):
        for c in range(3):
            force[q, c] += tmp[q, c]


def packed_shear_owners(owners):
    """:func:`channel_shear_owners`' groups as ``(channels, particle, share, starts)`` for
    :func:`add_channel_shear` (group g: entries ``starts[g]:starts[g + 1]``)."""
    starts = np.cumsum([0] + [len(sel) for sel, _, _ in owners]).astype(np.int64)
    if not owners:
        return np.zeros(0, np.int64), np.zeros(0, np.int64), np.zeros(0), starts
    return (np.concatenate([o[0] for o in owners]).astype(np.int64), np.concatenate([o[1] for o in owners]).astype(np.int64),
            np.concatenate([o[2] for o in owners]).astype(np.float64), starts)


@njit(cache=True)
def add_channel_shear(force, P, i, j, h, b, direction, n_face, sel, owner, share, starts, pair0, pair1):
    """The channels' wall shear ``(P_i - P_j) h b`` along ``direction`` (C + K, 3) added to ``force``: a face
    channel's to the particles of :func:`packed_shear_owners` times their share, a contact channel's half
    to each sphere of its pair (``pair0``, ``pair1`` (K,), of the same length). The same products and sums in the
    same order as ``add_by_owner`` per owner group and side of :func:`particle_fluid_forces`, in one pass."""
    n = force.shape[0]
    tmp = np.zeros((n, 3))
    for g in range(starts.shape[0] - 1):
        tmp[:] = 0.0
        for e in range(starts[g], starts[g + 1]):
            o = owner[e]
            if o < n:
                c = sel[e]
                s = (P[i[c]] - P[j[c]]) * h[c] * b[c]
                for a in range(3):
                    tmp[o, a] += (s * direction[c, a]) * share[e]
        force += tmp
    # both spheres of the contact channels in one pass (a channel's shear computed once), each side's
    # sums kept apart and added as before; a sphere's running sum is held in registers over a row of
    # channels of that sphere (a contact sheet's channels come in a row: the same additions in the same
    # order as into memory, without the store-to-load wait of each: 0.1 ms less at 41,515 channels)
    tmp[:] = 0.0
    other = np.zeros((n, 3))
    cur0, cur1 = -1, -1
    x0 = y0 = z0 = x1 = y1 = z1 = 0.0
    for k in range(pair0.shape[0]):
        o0, o1 = pair0[k], pair1[k]
        if o0 < n or o1 < n:
            c = n_face + k
            s = (P[i[c]] - P[j[c]]) * h[c] * b[c]
            vx, vy, vz = 0.5 * (s * direction[c, 0]), 0.5 * (s * direction[c, 1]), 0.5 * (s * direction[c, 2])
            if o0 < n:
                if o0 != cur0:
                    if cur0 >= 0:
                        tmp[cur0, 0], tmp[cur0, 1], tmp[cur0, 2] = x0, y0, z0
                    cur0 = o0
                    x0, y0, z0 = tmp[o0, 0], tmp[o0, 1], tmp[o0, 2]
                x0 += vx
                y0 += vy
                z0 += vz
            if o1 < n:
                if o1 != cur1:
                    if cur1 >= 0:
                        other[cur1, 0], other[cur1, 1], other[cur1, 2] = x1, y1, z1
                    cur1 = o1
                    x1, y1, z1 = other[o1, 0], other[o1, 1], other[o1, 2]
                x1 += vx
                y1 += vy
                z1 += vz
    if cur0 >= 0:
        tmp[cur0, 0], tmp[cur0, 1], tmp[cur0, 2] = x0, y0, z0
    if cur1 >= 0:
        other[cur1, 0], other[cur1, 1], other[cur1, 2] = x1, y1, z1
    force += tmp
    force += other


@njit(cache=True)
def add_by_owner(force, owner, weights):
    """``force[:, a] += np.bincount(owner, weights[:, a], minlength=P)[:P]`` for the three axes a (P the
    rows of ``force``; ``owner`` >= 0): the same sums, each from 0 in the order of the entries, in one
    pass."""
    n = force.shape[0]
    tmp = np.zeros((n, 3))
    for e in range(owner.shape[0]):
        o = owner[e]
        if o < n:
            for a in range(3):
                tmp[o, a] += weights[e, a]
    for p in range(n):
        for a in range(3):
            force[p, a] += tmp[p, a]


@njit(cache=True, error_model="numpy")
def _layers(h, b, L, a, mu_q, mu_p):
    """Scalar :func:`.channel_flow.two_layer_conductances` (same formulas, same order)."""
    s = min(max(a, 0.0), 1.0)
    m = mu_q / mu_p
    eta = (s * s + m * (1.0 - s * s)) / (2.0 * (s + m * (1.0 - s)))
    scale = h * h * h * b / L
    c = 1.0 - s
    return (scale / mu_q * max(s * s * (0.5 * eta - s / 6.0), 0.0),
            scale / mu_p * max(c * c * (0.5 * (1.0 - eta) - c / 6.0), 0.0))


@njit(cache=True, error_model="numpy")  # x/0 gives inf/nan as numpy does (then nan_to_num), not an exception
def _two_phase_rates_kernel(i, j, h, b, L, P, a, rho_q, rho_p, mu_q, mu_p,
                            hv, hh, hb, hL, hP, ha, hrho_q, hrho_p, hmu_q, hmu_p,
                            flux_q, flux_p, out_q, out_p, s, held_q, held_p):
    for f in range(i.size):
        u, v = i[f], j[f]
        dp = P[u] - P[v]
        kq_u, kp_u = _layers(h[f], b[f], L[f], a[u], mu_q[u], mu_p[u])
        kq_v, kp_v = _layers(h[f], b[f], L[f], a[v], mu_q[v], mu_p[v])
        gq_u, gq_v, gp_u, gp_v = rho_q[u] * kq_u, rho_q[v] * kq_v, rho_p[u] * kp_u, rho_p[v] * kp_v
        if dp >= 0.0:
            fq, fp = gq_u * dp, gp_u * dp
        else:
            fq, fp = gq_v * dp, gp_v * dp
        flux_q[f], flux_p[f] = fq, fp
        out_q[u] += fq
        out_q[v] -= fq
        out_p[u] += fp
        out_p[v] -= fp
        gq, gp = max(gq_u, gq_v), max(gp_u, gp_v)
        s[u] += gq / rho_q[u] + gp / rho_p[u]
        s[v] += gq / rho_q[v] + gp / rho_p[v]
    for f in range(hv.size):
        u = hv[f]
        dp = P[u] - hP[f]  # > 0: out of the pore
        kq_u, kp_u = _layers(hh[f], hb[f], hL[f], a[u], mu_q[u], mu_p[u])
        kq_r, kp_r = _layers(hh[f], hb[f], hL[f], ha[f], hmu_q[f], hmu_p[f])
        gq_u, gp_u, gq_r, gp_r = rho_q[u] * kq_u, rho_p[u] * kp_u, hrho_q[f] * kq_r, hrho_p[f] * kp_r
        if dp >= 0.0:
            bq, bp = gq_u * dp, gp_u * dp
        else:
            bq, bp = gq_r * dp, gp_r * dp
        held_q[f], held_p[f] = bq, bp
        out_q[u] += bq
        out_p[u] += bp
        s[u] += max(gq_u, gq_r) / rho_q[u] + max(gp_u, gp_r) / rho_p[u]


def two_phase_rates(i, j, h, b, L, P, a, rho_q, rho_p, mu_q, mu_p, held, with_held: bool = False):
    r"""Two-phase channel fluxes and pore balances in one compiled pass over the channels.

    Channels (C,) from pore ``i`` to ``j`` with aperture ``h``, width ``b``, length ``L``; pore
    (V,) pressure ``P``, liquid fraction ``a``, densities and viscosities. ``held``: the pressure
    faces as ``(vp, h, b, L, pressure, liquid_fraction, rho_q, rho_p, mu_q, mu_p)``. Per channel
    the two-layer conductances (:func:`.channel_flow.two_layer_conductances`) of both ends, the
    upwind one times its density and the pressure drop gives each phase's mass flux; a held
    face's reservoir is upwind when flow enters. Returns ``(flux_q, flux_p, out_q, out_p, s, held_q,
    held_p)``: fluxes (C,) [kg/s], net outflows (V,) [kg/s], the volumetric conductance sums (V,)
    :math:`S_i` of :func:`pressure_step_limit` (larger upwind choice, both phases) and, with
    ``with_held``, the held faces' outflows of each phase [kg/s] (else the first five only).
    """
    n, c = len(P), len(i)
    flux_q, flux_p = np.empty(c), np.empty(c)
    out_q, out_p, s = np.zeros(n), np.zeros(n), np.zeros(n)
    held_q, held_p = np.empty(len(held[0])), np.empty(len(held[0]))
    f64 = lambda x: np.ascontiguousarray(x, dtype=np.float64)  # noqa: E731
    hv, hh, hb, hL, hP, ha, hrq, hrp, hmq, hmp = held
    _two_phase_rates_kernel(np.ascontiguousarray(i, dtype=np.int64), np.ascontiguousarray(j, dtype=np.int64),
                            f64(h), f64(b), f64(L), f64(P), f64(a), f64(rho_q), f64(rho_p), f64(mu_q), f64(mu_p),
                            np.ascontiguousarray(hv, dtype=np.int64), f64(hh), f64(hb), f64(hL), f64(hP), f64(ha),
                            f64(hrq), f64(hrp), f64(hmq), f64(hmp), flux_q, flux_p, out_q, out_p, s, held_q, held_p)
    return (flux_q, flux_p, out_q, out_p, s, held_q, held_p) if with_held else (flux_q, flux_p, out_q, out_p, s)
