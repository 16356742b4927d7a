r"""The whole channel set of the pore network, from one function (:func:`network_channels`).

Every backend (explicit, implicit, two-phase) takes its channels from here, so that they all see
the same network: the *face* channels through the faces between two fluid cells (aperture from
eq. 2 or the pore gap, :mod:`solvers.hydraulics.apertures`, times γ) followed by the *contact*
channels through the contact sheets of touching spheres (:mod:`cosim.mesh.contacts`, aperture
h0 + opening). A contact channel's width is its sheet's dimensionless conductance S times its
length, so that the cubic law :math:`h^3 b / (12 \mu L) = h^3 S / (12 \mu)` is the sheet's.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from solvers.hydraulics.apertures import contact_aperture, expanded_contact_aperture, face_aperture, gap_aperture

__all__ = ["ChannelSet", "FACE", "CONTACT", "network_channels"]

FACE, CONTACT = 0, 1


@dataclass(frozen=True)
class ChannelSet:
    """Channels (C + K,) from pore ``i`` to pore ``j``: ``length``, ``aperture``, ``width`` [m] and
    ``kind`` (:data:`FACE` or :data:`CONTACT`); the first ``n_face`` are the face channels in the
    order of ``SharedMesh.channel_vp``, the rest the contact channels in the order of
    ``SharedMesh.contact_channel_vp``."""

    i: np.ndarray
    j: np.ndarray
    length: np.ndarray
    aperture: np.ndarray
    width: np.ndarray
    kind: np.ndarray
    n_face: int

    @property
    def n_contact(self) -> int:
        return len(self.i) - self.n_face

    def split(self, values):
        """``values`` (C + K,) as (face part (C,), contact part (K,))."""
        return values[: self.n_face], values[self.n_face:]


def contact_channel_aperture(mesh, residual_aperture: float, reference=None, overlap0=None, out=None):
    """Aperture (K,) [m] of the mesh's contact channels: h0 plus the opening of their contact
    against ``reference = (centres, radii)`` (the stress-free packing; None or a mesh without
    spheres: no opening); ``overlap0`` (K,): the reference's overlaps of the channels' sphere pairs
    (:func:`~solvers.hydraulics.apertures.reference_overlap`), if already known; ``out``: a C-ordered (K,)
    float64 array to write into (returned), else a new one."""
    k = len(mesh.contact_channel_vp)
    if reference is None or mesh.sphere_centres is None or k == 0:
        h = contact_aperture(residual_aperture, np.zeros(k))
        if out is not None:
            out[:] = h
        return h if out is None else out
    from solvers.hydraulics.apertures import reference_overlap

    pairs = mesh.contact_channel_pair
    u0 = reference_overlap(reference[0], reference[1], pairs) if overlap0 is None else overlap0
    # contact_aperture(h0, contact_opening(centres, radii, pairs, expanded_overlap(u0, radii, radii0, pairs))), one pass
    return expanded_contact_aperture(residual_aperture, mesh.sphere_centres, mesh.sphere_radii, reference[1], pairs, u0,
                                     out)


def network_channels(mesh, options, reference=None, kept: ChannelSet | None = None, overlap0=None) -> ChannelSet:
    """The channel set of ``mesh`` under ``options`` (:class:`.options.VpnOptions`: ``gamma``,
    ``aperture`` = "face" | "gap", ``contact_aperture`` h0; ``contact_channels`` off: all closed, h = 0)
    with contact openings against ``reference`` (see :func:`contact_channel_aperture`; ``overlap0`` its
    overlaps, if known).

    ``kept``: a channel set of the same mesh at nearby nodes whose geometry is kept (the lag of
    ``hydraulics.geometry_tolerance``): its lengths and widths, and with ``aperture = "face"`` its face
    apertures, are reused; only what the spheres' positions set is recomputed (the contact channels'
    openings, and with ``"gap"`` the face channels' gaps)."""
    gamma = options.gamma
    n_face = mesh.n_channels
    if kept is not None and options.aperture == "face" and len(kept.i) == n_face + len(mesh.contact_channel_vp):
        # only the contact openings move: the kept arrays themselves, a new aperture array (the contact
        # part written in place)
        aperture = np.empty(len(kept.aperture))
        aperture[:n_face] = kept.aperture[:n_face]
        if kept.n_contact and options.contact_channels:
            contact_channel_aperture(mesh, options.contact_aperture, reference, overlap0, aperture[n_face:])
        else:
            aperture[n_face:] = 0.0
        return ChannelSet(kept.i, kept.j, kept.length, aperture, kept.width, kept.kind, n_face)
    if kept is not None and options.aperture == "face":
        h, b = kept.aperture[:n_face], kept.width[:n_face]
    elif options.aperture == "gap":
        if mesh.sphere_centres is None:
            raise ValueError("hydraulics.aperture = 'gap' needs a mesh built from a sphere packing; this one "
                             "has no spheres (a structured mesh?): use aperture = 'face'")
        h, b = gap_aperture(mesh.channel_aperture * mesh.channel_width, mesh.channel_gap(), gamma)
    else:
        h, b = face_aperture(mesh.channel_aperture, mesh.channel_width, gamma)
    i, j = mesh.channel_vp[:, 0], mesh.channel_vp[:, 1]
    L = kept.length[:n_face] if kept is not None else mesh.channel_length
    parts = [(i, j, L, h, b, np.full(len(i), FACE, np.int8))]
    if len(mesh.contact_channel_vp):
        from cosim.mesh.contacts import contact_channel_geometry

        sheets = mesh.contact_sheets
        if kept is not None:
            Lc, bc = kept.length[n_face:], kept.width[n_face:]
        elif sheets is not None:
            Lc, _, bc = contact_channel_geometry(mesh, sheets)  # at the current nodes
        else:
            Lc, bc = mesh.contact_channel_length, mesh.contact_channel_width
        hc = contact_channel_aperture(mesh, options.contact_aperture, reference, overlap0)
        if not options.contact_channels:
            hc = np.zeros_like(hc)  # closed: the rows stay (one per mesh contact channel), carrying nothing
        vp = mesh.contact_channel_vp
        parts.append((vp[:, 0], vp[:, 1], Lc, hc, bc, np.full(len(vp), CONTACT, np.int8)))
    cat = [np.ascontiguousarray(np.concatenate(x)) for x in zip(*parts)]
    return ChannelSet(cat[0].astype(np.int64), cat[1].astype(np.int64), cat[2].astype(np.float64),
                      cat[3].astype(np.float64), cat[4].astype(np.float64), cat[5], len(i))
