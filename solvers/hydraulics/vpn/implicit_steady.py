"""The steady state of the single-phase implicit VPN (:meth:`.implicit.ImplicitPoreNetwork.solve_steady`):
Picard iterations of the two-level linear solve (:mod:`.two_level`) with the upwind conductances of
each iterate."""

from __future__ import annotations

import logging

import numpy as np

from .channels import FACE
from .two_level import two_level_solve

log = logging.getLogger(__name__)


def steady_state(net, max_iterations: int | None = None, tolerance: float | None = None) -> int:
    """:meth:`.implicit.ImplicitPoreNetwork.solve_steady` of the network ``net`` (its docstring)."""
    if len(net._held_vp) == 0:
        raise ValueError("hydraulics: a steady state needs a face with prescribed pressure")
    max_iterations = net.options.max_newton_iterations if max_iterations is None else int(max_iterations)
    tol = net.options.newton_tolerance if tolerance is None else float(tolerance)
    n = len(net.volume)
    P = net.pressure.copy()
    g, gb = net._conductances()
    label, _ = net._parts()
    live = np.isin(label, np.unique(label[net._held_vp[gb > 0.0]]))
    inflow = np.broadcast_to(net._inflow(), (n,))
    if np.any(inflow[~live] != 0.0):
        raise ValueError("hydraulics: a mass-flow face feeds pores with no path to a pressure-held face: "
                         "no steady state")
    for iteration in range(1, max_iterations + 1):
        # the two-level solve (.two_level): clusters of face channels joined by contact channels
        # up to 1e12 times weaker defeat a plain LU
        P_new, _ = two_level_solve(n, net._i, net._j, g, net.channels.kind == FACE, net._held_vp, gb,
                                   net._held_pressure, inflow, P, live, tolerance=tol)
        if not np.all(np.isfinite(P_new[live]) & (P_new[live] > 0.0)):
            raise RuntimeError("hydraulics: the steady state has non-positive pressures (more mass flows "
                               "in than the held faces can take at positive pressure?)")
        change = float(np.max(np.abs(P_new - P)))
        log.debug("steady iteration %d: change %.3g", iteration, change)
        P = P_new
        net._set_pressure(P)
        # from the third iterate on, the upwind directions are frozen: in channels across which
        # the pressure hardly differs (pores joined by several channels) they would otherwise
        # flip between iterates and the pressures never settle; with fixed directions the
        # iteration is a contraction in the densities alone
        if iteration < 3:
            directions = (P[net._i] >= P[net._j], P[net._held_vp] >= net._held_pressure)
        g_old, gb_old = g, gb
        g, gb = net._conductances(directions)
        # settled when the pressures, or else the conductances they set, stop changing (pores
        # joined to the rest only through contact channels 1e6 times narrower carry LU round-off
        # of ~0.1 Pa that no further iterate removes, while their conductances are fixed)
        with np.errstate(divide="ignore", invalid="ignore"):
            moved = max(float(np.max(np.abs(g - g_old) / np.abs(g_old), where=g_old > 0, initial=0.0)),
                        float(np.max(np.abs(gb - gb_old) / np.abs(gb_old), where=gb_old > 0, initial=0.0)))
        if change <= tol * max(float(np.max(P)), 1.0) or (iteration >= 2 and moved <= tol):
            break
    else:
        raise RuntimeError(f"hydraulics: the steady state did not settle in {max_iterations} iterations")
    net._reset_average()
    flux = g * (P[net._i] - P[net._j])
    held_out = gb * (P[net._held_vp] - net._held_pressure)
    net._accumulate(net.phases, flux, net._boundary_outflow(held_out, net.phases))
    net._sum_t = 1.0
    return iteration
