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

With two phases each phase k is corrected on its own flux and its own upwind cell (liquid and gas may
cross a channel in opposite directions): :math:`\\Phi_c = \\sum_k |\\dot m_{k,c}| c_{p,k,u_k}
(T_{f,k} - T_{u_k})`, the face temperature :math:`T_{f,k}` from phase k's ratio r, as the upwind
part (:func:`solvers.thermal.advection_operator.phase_advection_operator`) is.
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
    """``(source (M,), face_flux (F,))`` of the limited correction at a temperature (see the module docstring).

    ``phases``: ``(mass_flux (C,) [kg/s], specific_heat (M,) [J/(kg K)])`` per advected phase (one:
    the mixture with the total flux), each limited on its own upwind direction; the gradient is shared."""

    def __init__(self, mesh, phases, gradient, limiter: str):
        faces = mesh.face_cells[mesh.channel_face]
        self.phases = []
        for mass_flux, specific_heat in phases:
            mdot = np.asarray(mass_flux, dtype=np.float64)
            forward = mdot >= 0
            up = np.where(forward, faces[:, 0], faces[:, 1])
            down = np.where(forward, faces[:, 1], faces[:, 0])
            sign = np.where(forward, 1.0, -1.0)  # the flux out of face_cells[., 0] is sign * Phi
            g = np.abs(mdot) * np.asarray(specific_heat, dtype=np.float64)[up]
            self.phases.append((up, down, sign, g, mesh.centroids[down] - mesh.centroids[up]))
        self.gmat, self.g0 = gradient
        self.faces = mesh.channel_face
        self.n_faces = len(mesh.face_cells)
        self.n_cells = mesh.n_cells
        self.limiter = limiter
        flux_limiter(0.0, limiter)  # checks the name

    def __call__(self, t):
        grad = (self.gmat @ t + self.g0).reshape(-1, 3)
        scale = max(float(np.ptp(t)) if len(t) else 0.0, 1e-300)
        source, face_flux = None, np.zeros(self.n_faces)
        for up, down, sign, g, d in self.phases:
            delta = t[down] - t[up]
            flat = np.abs(delta) <= 1e-12 * scale
            r = np.where(flat, 1.0, 2.0 * np.einsum("ij,ij->i", grad[up], d) / np.where(flat, 1.0, delta) - 1.0)
            phi = 0.5 * g * flux_limiter(r, self.limiter) * delta
            part = np.bincount(down, phi, self.n_cells) - np.bincount(up, phi, self.n_cells)
            if source is None:
                source = part
                face_flux[self.faces] = sign * phi
            else:
                source = source + part
                face_flux[self.faces] += sign * phi
        return (np.zeros(self.n_cells) if source is None else source), face_flux
