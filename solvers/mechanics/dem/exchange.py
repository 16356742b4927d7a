"""Compiled passes of the DEM's exchange with the other components (:meth:`DemMechanics.receive`): each is
the numpy expression it replaced, operation for operation, without its temporaries and fancy indexing."""

from __future__ import annotations

from numba import njit


@njit(cache=True)
def external_force(mass, gravity, fluid, out):
    """``out = m g + F_fluid`` (P, 3) [N]: gravity on each sphere's mass [kg] ``gravity`` (3,) [m/s^2] plus the
    fluid's force ``fluid`` (P, 3) [N] (``mass[:, None] * gravity[None, :] + fluid``)."""
    for i in range(mass.shape[0]):
        for k in range(3):
            out[i, k] = mass[i] * gravity[k] + fluid[i, k]
    return out


@njit(cache=True)
def expanding_rest_overlaps(u0, u0_built, radii, pi, pj, radius_sums_built):
    """The persistent pairs' rest overlaps following the radii, in place:
    ``u0[k] = u0_built[k] ((r[pi[k]] + r[pj[k]]) / (r0[pi[k]] + r0[pj[k]]))`` [m] for the first
    ``len(u0_built)`` pairs (options ``bond_reference = "expanding"``)."""
    for k in range(u0_built.shape[0]):
        u0[k] = u0_built[k] * ((radii[pi[k]] + radii[pj[k]]) / radius_sums_built[k])
