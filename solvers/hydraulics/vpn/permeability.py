r"""Effective permeability of a pore network, from its steady single-phase flow (as OpenPNM's
``StokesFlow`` + Darcy does).

Two opposite specimen faces are held at ``p_high`` and ``p_low``, the others impervious; at the
steady state (:meth:`.implicit.ImplicitPoreNetwork.solve_steady`) the volume flow Q through a
plane normal to the axis gives Darcy's

.. math:: k = \frac{Q\, \mu\, L}{A\, (p_{high} - p_{low})}

with L the specimen length along the axis and A its cross-section, Q the steady mass flow over
the density at ``p_low``. The fluid is the ``linear`` water (constant viscosity; its density
changes by 5e-5 over the default 0.1 MPa drop), so k is a property of the network alone.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from cosim.fields import FieldStore

__all__ = ["PermeabilityResult", "effective_permeability", "flow_through_plane"]

_AXES = {"x": 0, "y": 1, "z": 2}


@dataclass
class PermeabilityResult:
    """``permeability`` [m^2] from the flow through the mid-plane; ``sections`` [m^2] the same through
    the planes at 1/4, 1/2 and 3/4 of the length (equal at the steady state); ``component``: the
    solved network (its pressures are the steady ones)."""

    permeability: float
    sections: np.ndarray
    component: object


def flow_through_plane(mesh, i, j, flux, axis: int, position: float) -> float:
    """Net mass flow [kg/s] across the plane ``x[axis] = position``, from the channel fluxes ``flux``
    (C,) positive from pore ``i`` to pore ``j``; pores are sided by their centroids."""
    x = mesh.centroids[mesh.fluid_cells, axis]
    xi, xj = x[i], x[j]
    return float(flux[(xi < position) & (xj >= position)].sum() - flux[(xj < position) & (xi >= position)].sum())


def effective_permeability(mesh, axis: str = "x", *, aperture: str = "face", gamma: float = 1.0,
                           p_high: float = 2e5, p_low: float = 1e5, **options) -> PermeabilityResult:
    """Darcy permeability of the network on ``mesh`` along ``axis`` (module docstring).

    ``aperture``, ``gamma`` and any further ``options`` (e.g. ``contact_aperture``) as in
    :class:`.options.VpnOptions`. Raises ``ValueError`` for an
    unknown axis or ``p_high <= p_low``.
    """
    from solvers.hydraulics import create_vpn_implicit

    if axis not in _AXES:
        raise ValueError(f"axis = {axis!r}: allowed: x, y, z")
    if not p_high > p_low > 0:
        raise ValueError(f"need p_high > p_low > 0, got p_high = {p_high}, p_low = {p_low}")
    a = _AXES[axis]
    comp = create_vpn_implicit({"liquid": {"backend": "linear", "fluid": "water"}, "aperture": aperture, "gamma": gamma,
                                "initial_pressure": 0.5 * (p_high + p_low), **options,
                                "boundary": {f"{axis}min": {"kind": "pressure", "value": p_high},
                                             f"{axis}max": {"kind": "pressure", "value": p_low}}})
    comp.initialize(mesh, FieldStore())
    comp.solve_steady()
    flux = comp.channel_fluxes()[0]
    lo, hi = mesh.box[0, a], mesh.box[1, a]
    length = hi - lo
    side = np.delete(mesh.box[1] - mesh.box[0], a)
    rho = float(comp.liquid.density(p_low, comp.options.initial_temperature))
    mu = float(comp.liquid.dynamic_viscosity(p_low, comp.options.initial_temperature))
    scale = mu * length / (float(np.prod(side)) * (p_high - p_low) * rho)
    sections = np.array([flow_through_plane(mesh, comp._i, comp._j, flux, a, lo + f * length) * scale
                         for f in (0.25, 0.5, 0.75)])
    return PermeabilityResult(float(sections[1]), sections, comp)
