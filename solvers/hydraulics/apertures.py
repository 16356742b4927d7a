r"""The hydraulic apertures of the pore network's channels: pure array functions [m].

The mesh gives geometry only (:mod:`cosim.mesh.geometry`, :mod:`cosim.mesh.contacts`); these
functions turn it into the apertures h and widths b of the cubic law
:math:`M = \rho\, h^3 b\, \Delta P / (12 \mu L)`. The reduction factor γ of the paper's eq. 2 is
applied here and nowhere else, to the face and gap apertures (the channels through the cells'
faces); a contact channel's residual aperture h0 is itself the calibrated value, so γ does not
scale it.
"""

from __future__ import annotations

import numpy as np
from numba import njit

__all__ = ["face_aperture", "gap_aperture", "contact_opening", "reference_overlap", "expanded_overlap",
           "contact_aperture", "expanded_contact_aperture", "DEFAULT_CONTACT_APERTURE"]

#: default residual aperture of an intact contact h0 [m]: the intact heat-bar specimen (porosity
#: 0.10) has k = 96 m^-1 * h0^3, so 0.5 um gives k = 1.2e-17 m^2, the middle of the range measured
#: on concrete (1e-18 to 1e-16 m^2); docs/hydraulics_contacts.md gives the measurement
DEFAULT_CONTACT_APERTURE = 5.0e-7


def face_aperture(slot_gap, slot_width, gamma: float):
    r"""Eq. 2 of the paper in 3D: :math:`h = \gamma\, e \cos(90^\circ - \omega)`, its analogue
    :math:`h = \gamma\, 2A_\perp/\ell`, :math:`b = \ell/2` (the slot of the face projected normal to
    the centre line, :func:`cosim.mesh.geometry.channel_geometry`, whose ``slot_gap`` = 2A⊥/ℓ and
    ``slot_width`` = ℓ/2 [m]). Returns ``(h, b)`` [m]."""
    return gamma * np.asarray(slot_gap, dtype=np.float64), np.asarray(slot_width, dtype=np.float64)


def gap_aperture(area_perp, gap, gamma: float):
    r"""Aperture and width of channels through faces of projected area ``area_perp`` [m^2] where the
    pore space has the local ``gap`` [m] (:meth:`cosim.mesh.SharedMesh.channel_gap`):

    .. math:: h = \gamma H, \qquad b = A_\perp / H,

    so the channel's cross-section is the face's and its cubic-law conductance
    :math:`h^3 b / (12 \mu L) = \gamma^3 H^2 A_\perp / (12 \mu L)` is a two-point flux of the local
    permeability :math:`H^2/12`: it does not depend on the cell size. A zero gap (a face centroid
    inside two overlapping spheres) gives a closed channel (h = 0, b = 0).
    """
    gap = np.asarray(gap, dtype=np.float64)
    width = np.divide(area_perp, gap, out=np.zeros_like(gap), where=gap > 0.0)
    return gamma * gap, width


def contact_opening(centres, radii, pairs, reference_overlap):
    r"""Normal opening of contacts beyond their stress-free reference [m] (K,):

    .. math:: w = \max\big(0,\; u_0 - u\big),\qquad u = r_a + r_b - |x_b - x_a|

    with u the current overlap of the spheres ``pairs`` (K, 2) at ``centres`` (P, 3) [m] and
    ``radii`` (P,) [m] (thermal expansion included), and :math:`u_0` the ``reference_overlap`` (K,)
    [m] of the stress-free packing at the current radii (:func:`expanded_overlap`: a bond keeps the
    overlap of its initial state scaled by its thermal strain, as the DEM does; a pair apart there
    has u0 < 0, its reference gap). A contact pressed together (u > u0) has no
    opening; a pair apart opens by the growth of its gap only (:func:`reference_overlap`).
    """
    centres = np.ascontiguousarray(centres, dtype=np.float64)
    radii = np.ascontiguousarray(radii, dtype=np.float64)
    pairs = np.ascontiguousarray(np.asarray(pairs, dtype=np.int64).reshape(-1, 2))
    u0 = np.ascontiguousarray(np.broadcast_to(np.asarray(reference_overlap, dtype=np.float64), (len(pairs),)))
    return _opening(centres, radii, pairs, u0)


@njit(cache=True)
def _opening(centres, radii, pairs, u0):
    """:func:`contact_opening` in one compiled pass: the same products and sums in the same order as
    ``max(0, u0 - (r_a + r_b - norm(x_b - x_a)))`` in numpy (bit-identical; 2 ms of numpy passes per
    move over the 2,273-sphere benchmark's contact channels)."""
    out = np.empty(pairs.shape[0])
    for k in range(pairs.shape[0]):
        a, b = pairs[k, 0], pairs[k, 1]
        dx, dy, dz = centres[b, 0] - centres[a, 0], centres[b, 1] - centres[a, 1], centres[b, 2] - centres[a, 2]
        overlap = radii[a] + radii[b] - np.sqrt(dx * dx + dy * dy + dz * dz)
        out[k] = max(0.0, u0[k] - overlap)
    return out


def reference_overlap(centres, radii, pairs):
    r"""Overlap :math:`u_0 = r_a + r_b - |x_b - x_a|` [m] of ``pairs`` in the reference packing
    (the specimen as built), signed: a pair apart there has :math:`u_0 < 0`, minus its gap.

    The intact network (the mesh's pores and h0, calibrated on that packing) already carries the
    pore space of the reference, so a channel opens only by what the spheres have separated since:
    a bond by its opening beyond the overlap in which it is stress-free, a pair apart by the growth
    of its gap. A contact sheet also joins spheres that do not touch (solid cells of two spheres
    sharing a face across a pore the mesh does not resolve; after a remesh, flat cells on the box
    faces join spheres up to 6.6 mm apart): with its whole gap as the opening, its aperture was
    that gap at rest (docs/paper_comparison.md §4)."""
    centres = np.asarray(centres, dtype=np.float64)
    radii = np.asarray(radii, dtype=np.float64)
    pairs = np.asarray(pairs, dtype=np.int64).reshape(-1, 2)
    return radii[pairs[:, 0]] + radii[pairs[:, 1]] - np.linalg.norm(centres[pairs[:, 1]] - centres[pairs[:, 0]], axis=1)


def expanded_overlap(reference_overlap, radii, reference_radii, pairs):
    r"""The reference overlaps at the current radii [m] (K,):
    :math:`u_0\,(r_a + r_b) / (r_{0a} + r_{0b})` (the packing as built, scaled by the pair's thermal
    strain, is stress-free: the DEM's ``mechanics.bond_reference = "expanding"``), so that a uniform
    thermal strain opens no contact; ``radii`` (P,) the current radii, ``reference_radii`` (P,) those of
    the reference packing [m]."""
    radii = np.asarray(radii, dtype=np.float64)
    reference_radii = np.asarray(reference_radii, dtype=np.float64)
    pairs = np.asarray(pairs, dtype=np.int64).reshape(-1, 2)
    a, b = pairs[:, 0], pairs[:, 1]
    return np.asarray(reference_overlap, dtype=np.float64) * ((radii[a] + radii[b]) / (reference_radii[a] + reference_radii[b]))


def contact_aperture(residual_aperture: float, opening):
    r"""Aperture of a contact channel :math:`h = h_0 + \max(0, w)` [m]: the residual aperture
    ``residual_aperture`` h0 of the intact contact (the matrix's micro-porosity,
    ``hydraulics.contact_aperture``) plus the normal ``opening`` w [m] (:func:`contact_opening`)."""
    if not residual_aperture >= 0.0:
        raise ValueError(f"hydraulics.contact_aperture = {residual_aperture!r}: must be >= 0 [m]")
    return residual_aperture + np.maximum(0.0, np.asarray(opening, dtype=np.float64))


def expanded_contact_aperture(residual_aperture: float, centres, radii, reference_radii, pairs, reference_overlap,
                              out=None):
    r"""``contact_aperture(residual_aperture, contact_opening(centres, radii, pairs, expanded_overlap(
    reference_overlap, radii, reference_radii, pairs)))`` [m] (K,) in one compiled pass: the same
    operations in the same order (bit-identical), without the (K,) temporaries of the fancy indexing
    (0.4 ms a move at the coupled benchmark's 41,515 contact channels). ``out``: a C-ordered (K,) float64
    array to write into (returned), else a new one."""
    if not residual_aperture >= 0.0:
        raise ValueError(f"hydraulics.contact_aperture = {residual_aperture!r}: must be >= 0 [m]")
    f64 = lambda x: np.ascontiguousarray(x, dtype=np.float64)  # noqa: E731
    pairs = np.ascontiguousarray(np.asarray(pairs, dtype=np.int64).reshape(-1, 2))
    u0 = np.ascontiguousarray(np.broadcast_to(np.asarray(reference_overlap, dtype=np.float64), (len(pairs),)))
    result = np.empty(pairs.shape[0]) if out is None else out
    _expanded_aperture(float(residual_aperture), f64(centres), f64(radii), f64(reference_radii), pairs, u0, result)
    return result


@njit(cache=True)
def _expanded_aperture(h0, centres, radii, reference_radii, pairs, u0, out):
    """:func:`expanded_contact_aperture`'s pass: per pair the expression of :func:`expanded_overlap`, then
    :func:`_opening`'s, then ``h0 + np.maximum(0, w)`` (NaN kept, as numpy's maximum keeps it). A channel
    with the pair and reference overlap of the one before it (a contact sheet's channels come in a row:
    41,515 channels of 3,670 pairs at the coupled benchmark's 2,273 spheres) takes that one's aperture,
    the same expression of the same inputs (0.13 ms a move less in the coupled step; evaluating only each
    row's first channel from a kept list of row starts was slower there, 0.37 against 0.13 ms: its jumps
    through the pairs defeat the prefetch that the whole sequential pass gets)."""
    for k in range(pairs.shape[0]):
        a, b = pairs[k, 0], pairs[k, 1]
        if k > 0 and a == pairs[k - 1, 0] and b == pairs[k - 1, 1] and u0[k] == u0[k - 1]:
            out[k] = out[k - 1]
            continue
        expanded = u0[k] * ((radii[a] + radii[b]) / (reference_radii[a] + reference_radii[b]))
        dx, dy, dz = centres[b, 0] - centres[a, 0], centres[b, 1] - centres[a, 1], centres[b, 2] - centres[a, 2]
        overlap = radii[a] + radii[b] - np.sqrt(dx * dx + dy * dy + dz * dz)
        w = max(0.0, expanded - overlap)
        out[k] = h0 + (w if (w >= 0.0 or w != w) else 0.0)
