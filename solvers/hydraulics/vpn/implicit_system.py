"""The nonlinear system of one step of the single-phase implicit VPN (:mod:`.implicit`)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numba import njit


@dataclass(frozen=True)
class StepSystem:
    r"""The nonlinear system of one backward-Euler step (module docstring): the residual
    :math:`R(P) = V^{n+1}\rho(P, T) - m^n + \Delta t\,(\text{outflow})` at fixed conductances
    ``g`` (C,), ``gb`` (H,) [kg/(Pa s)] and prescribed ``inflow`` [kg/s], and its scale."""

    network: object  #: the :class:`.implicit.ImplicitPoreNetwork` (channels, held faces, model, temperature)
    dt: float  #: the step [s]
    m_old: np.ndarray  #: pore masses at the start of the step (V,) [kg]
    V_new: np.ndarray  #: pore volumes at the end of the step (V,) [m^3]
    g: np.ndarray  #: channel mass conductances (C,) [kg/(Pa s)]
    gb: np.ndarray  #: held-face mass conductances (H,) [kg/(Pa s)]
    inflow: np.ndarray | float  #: prescribed mass inflow per pore (V,) [kg/s]

    def outflow(self, P):
        """Net outflow of every pore in flux form (differences first: no cancellation of L_ii P)
        and the sum of the magnitudes of its fluxes (the scale of its round-off)."""
        net = self.network
        out, size = _outflow(len(self.V_new), net._i, net._j, net._held_vp, self.g, self.gb,
                             np.ascontiguousarray(P, dtype=np.float64), net._held_pressure)
        return out - self.inflow, size

    def residual(self, P):
        """The mass residual (V,) [kg] and the flux magnitudes of :meth:`outflow`."""
        out, size = self.outflow(P)
        density = self.network._model.density
        with np.errstate(invalid="ignore", over="ignore"):
            return self.V_new * density(P, self.network.temperature) - self.m_old + self.dt * out, size

    def scale(self, size):
        """What a residual is measured against [kg]: what the pore holds, or (if larger) the
        round-off of its flux sum (100 ulps of the fluxes through it over the step), reached when dt
        is far beyond the pore's own relaxation time V / (g dP/drho)."""
        tol = self.network.options.newton_tolerance
        return np.maximum(self.m_old + 100.0 * np.finfo(float).eps * self.dt * size / tol, 1e-300)


@njit(cache=True)
def _outflow(n, i, j, hb, g, gb, P, held_pressure):
    """``(bincount(i, f) - bincount(j, f) + bincount(hb, fb), bincount(i, |f|) + bincount(j, |f|) +
    bincount(hb, |fb|))`` with ``f = g (P_i - P_j)``, ``fb = gb (P_hb - held_pressure)``: the sums of
    :meth:`StepSystem.outflow` in numpy's order (each from 0 in the order of the entries), in one
    pass without the temporaries (bit-identical)."""
    out_i, out_j, out_b = np.zeros(n), np.zeros(n), np.zeros(n)
    size_i, size_j, size_b = np.zeros(n), np.zeros(n), np.zeros(n)
    for k in range(i.shape[0]):
        f = g[k] * (P[i[k]] - P[j[k]])
        out_i[i[k]] += f
        out_j[j[k]] += f
        size_i[i[k]] += abs(f)
        size_j[j[k]] += abs(f)
    for k in range(hb.shape[0]):
        f = gb[k] * (P[hb[k]] - held_pressure[k])
        out_b[hb[k]] += f
        size_b[hb[k]] += abs(f)
    out, size = np.empty(n), np.empty(n)
    for v in range(n):
        out[v] = out_i[v] - out_j[v] + out_b[v]
        size[v] = size_i[v] + size_j[v] + size_b[v]
    return out, size


@njit(cache=True)
def _laplacian_diagonal(n, i, j, g, hb, gb):
    """``bincount(i, g, n) + bincount(j, g, n) + bincount(hb, gb, n)`` in one pass (each sum from 0 in the
    order of the entries, then added as numpy adds them: bit-identical)."""
    d_i, d_j, d_b = np.zeros(n), np.zeros(n), np.zeros(n)
    for k in range(i.shape[0]):
        d_i[i[k]] += g[k]
        d_j[j[k]] += g[k]
    for k in range(hb.shape[0]):
        d_b[hb[k]] += gb[k]
    out = np.empty(n)
    for v in range(n):
        out[v] = d_i[v] + d_j[v] + d_b[v]
    return out
