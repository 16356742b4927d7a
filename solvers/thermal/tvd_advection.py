"""Second-order limited (TVD) upwind advection through the channels, as a deferred correction.

The upwind face temperature of channel c (upwind cell u, downwind w, :math:`\\Delta = T_w - T_u`,
:math:`d = x_w - x_u`) is raised to second order with a flux limiter :math:`\\psi(r)` (Sweby 1984;
the unstructured ratio of Darwish & Moukalled 2003, from the upwind cell's least-squares gradient):

.. math:: T_f = T_u + \\tfrac12 \\psi(r) \\Delta, \\qquad r = \\frac{2 \\nabla T_u \\cdot d}{\\Delta} - 1,

``minmod`` :math:`\\psi = \\max(0, \\min(1, r))`, ``van_leer`` :math:`\\psi = (r + |r|)/(1 + |r|)`.
The correction flux :math:`\\Phi_c = |\\dot m_c| c_{p,u} (T_f - T_u)` [W] leaves u and enters w,
evaluated at the step's start (the upwind part stays implicit); with the monotone correction it is
part of the high-order step that the limiter bounds, so it creates no new extrema either.
Contact channels keep plain upwinding (they have no face and no geometry for a gradient).
"""

from __future__ import annotations

import numpy as np

LIMITERS = ("minmod", "van_leer")


def flux_limiter(r, name: str):
    """:math:`\\psi(r)` of the named TVD limiter (0 for r <= 0, 1 at r = 1)."""
    r = np.asarray(r, dtype=np.float64)
    if name == "minmod":
        return np.maximum(0.0, np.minimum(1.0, r))
    if name == "van_leer":
        return (r + np.abs(r)) / (1.0 + np.abs(r))
    raise ValueError(f"thermal.advection_scheme = {name!r}: allowed: upwind, {', '.join(LIMITERS)}")


class TvdCorrection:
    """``(source (M,), face_flux (F,))`` of the limited correction at a temperature (see the module docstring)."""

    def __init__(self, mesh, mass_flux, specific_heat, gradient, limiter: str):
        faces = mesh.face_cells[mesh.channel_face]
        mdot = np.asarray(mass_flux, dtype=np.float64)
        forward = mdot >= 0
        self.up = np.where(forward, faces[:, 0], faces[:, 1])
        self.down = np.where(forward, faces[:, 1], faces[:, 0])
        self.sign = np.where(forward, 1.0, -1.0)  # the flux out of face_cells[., 0] is sign * Phi
        self.g = np.abs(mdot) * specific_heat[self.up]
        self.d = mesh.centroids[self.down] - mesh.centroids[self.up]
        self.gmat, self.g0 = gradient
        self.faces = mesh.channel_face
        self.n_faces = len(mesh.face_cells)
        self.n_cells = mesh.n_cells
        self.limiter = limiter
        flux_limiter(0.0, limiter)  # checks the name

    def __call__(self, t):
        grad = (self.gmat @ t + self.g0).reshape(-1, 3)
        delta = t[self.down] - t[self.up]
        flat = np.abs(delta) <= 1e-12 * max(float(np.ptp(t)) if len(t) else 0.0, 1e-300)
        r = np.where(flat, 1.0, 2.0 * np.einsum("ij,ij->i", grad[self.up], self.d) / np.where(flat, 1.0, delta) - 1.0)
        phi = 0.5 * self.g * flux_limiter(r, self.limiter) * delta
        source = np.bincount(self.down, phi, self.n_cells) - np.bincount(self.up, phi, self.n_cells)
        face_flux = np.zeros(self.n_faces)
        face_flux[self.faces] = self.sign * phi
        return source, face_flux
