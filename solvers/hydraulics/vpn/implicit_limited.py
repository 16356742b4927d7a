"""The limited step of the single-phase implicit VPN (``hydraulics.max_refinements``, :mod:`.implicit`, "Limited
solves"): the part correction of a limited update and the part shift that checks it, as methods of
:class:`.implicit.ImplicitPoreNetwork` (:class:`LimitedStep`).

A limited solve (:mod:`.newton_lu`) ends at a refinement step whose residual it has formed: ``R - J delta``, the
affine residual at ``P - delta`` (the linear liquid's residual at the step's fixed conductances is affine in the
pressures, and J is its exact Jacobian). :meth:`LimitedStep._limited_update` takes the part correction from that
residual, so the update needs one residual evaluated in flux form (differences first, as every Newton check),
at the corrected pressures, instead of two (at ``P - delta`` for the line search, and again after the correction):
that residual must be admissible, finite and below the step's start one, and it is the one whose part shift ends
the step (else the step goes on by the line search as without the knob). The corrected pressures differ from the
line search's route by round-off of the correction (the two residuals' difference; measured in
docs/speed-accuracy.md).
"""

from __future__ import annotations

import numpy as np

from .implicit_passes import part_shift


class LimitedStep:
    """The part correction and part shift of :class:`.implicit.ImplicitPoreNetwork` (module docstring)."""

    def _part_shift(self, system, P, R) -> float:
        """The largest uniform pressure change [Pa] that :meth:`_conservative_masses` would give a
        connected part for the residual ``R`` at ``P``: its summed residual over its compliance (the
        channel fluxes cancel in the sum; the boundary fluxes times dt do not, and in a network
        stepped far beyond its pores' relaxation times they turn a small pressure error into a large
        summed residual)."""
        label, parts = self._parts()
        model, T = self._model, self.temperature
        slope = np.ascontiguousarray(model.dpressure_ddensity(model.density(P, T), T), dtype=np.float64)
        return float(part_shift(label, parts, R, system.V_new, slope))  # (one compiled pass, .implicit_passes)

    def _part_shifted(self, matrix, P, R):
        """``P`` moved by one uniform pressure per connected part so that each part's summed affine residual
        ``R - J Z s`` vanishes (:meth:`_part_correction`)."""
        label, parts = self._parts()
        rows = matrix @ np.ones(len(P))
        return P - (np.bincount(label, R, parts) / np.bincount(label, rows, parts))[label]

    def _part_correction(self, system, matrix, P, R, size, norm):
        """``(P', R', size', norm')`` (the residual, flux sizes and scaled residual norm at P'; those given,
        of ``P``, when P' is not admissible): ``P`` moved by one uniform pressure per connected part so that each
        part's summed residual vanishes (the Galerkin correction of the affine residual on the parts'
        indicator vectors Z: ``Z^T J Z`` is diagonal, each part's sum of J's row sums, its compliance plus
        dt times its held faces' conductance, since no channel joins two parts); after a limited solve
        (``hydraulics.max_refinements``) the mass correction of :meth:`_conservative_masses` then moves
        no part's pressure by more than round-off (:mod:`.implicit`, "Limited solves")."""
        P_new = self._part_shifted(matrix, P, R)
        ok, rho = self._admissible_density(P_new)
        R_new, size_new, norm_new, finite = system.residual_norm(P_new, rho)
        if not (np.all(ok) and finite):
            return P, R, size, norm
        return P_new, R_new, size_new, norm_new

    def _limited_update(self, system, matrix, P, delta, norm):
        """``(P', R', size', norm')`` of a limited solve's update ``delta`` at ``P`` with the part correction of
        the solve's own residual ``R - J delta`` (module docstring), or None when P' is not admissible, its
        residual (in flux form) not finite or not below ``norm`` (the step then goes on by the line search)."""
        P_new = self._part_shifted(matrix, P - delta, self._solver.limited_residual)
        ok, rho = self._admissible_density(P_new)
        if not np.all(ok):
            return None
        R_new, size_new, norm_new, finite = system.residual_norm(P_new, rho)
        if not (finite and norm_new < norm):
            return None
        return P_new, R_new, size_new, norm_new
