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
    #: the channels' ends and the held faces' pores as int32 ``(i, j, held)`` (the network's own arrays, narrower:
    #: less to stream per pass; None: the network's arrays)
    ends: tuple | None = None

    def outflow(self, P):
        """Net outflow of every pore in flux form (differences first: no cancellation of L_ii P)
        and the sum of the magnitudes of its fluxes (the scale of its round-off)."""
        net = self.network
        out, size = _outflow(len(self.V_new), net._i, net._j, net._held_vp, self.g, self.gb,
                             np.ascontiguousarray(P, dtype=np.float64), net._held_pressure)
        return out - self.inflow, size

    def density(self, P):
        """The density at ``P`` [kg/m^3] as :meth:`residual` evaluates it."""
        with np.errstate(invalid="ignore", over="ignore"):
            return self.network._model.density(P, self.network.temperature)

    def residual(self, P):
        """The mass residual (V,) [kg] and the flux magnitudes of :meth:`outflow`."""
        out, size = self.outflow(P)
        density = self.network._model.density
        with np.errstate(invalid="ignore", over="ignore"):
            return self.V_new * density(P, self.network.temperature) - self.m_old + self.dt * out, size

    def residual_norm(self, P, rho):
        """``(R, size, norm, finite)``: :meth:`residual` at ``P`` given its density ``rho = density(P, T)``
        (V,), the scaled norm ``max(|R| / scale(size))`` and whether every entry of R is finite, in one
        compiled pass (:func:`_residual_norm`: the same operations in the same order, bit-identical)."""
        net = self.network
        n = len(self.V_new)
        inflow = self.inflow
        has_inflow = not np.isscalar(inflow)
        if n == 0 or (not has_inflow and inflow != 0.0):
            R, size = self.residual(P)
            return R, size, np.max(np.abs(R) / self.scale(size)), bool(np.all(np.isfinite(R)))
        size_factor = 100.0 * np.finfo(float).eps * self.dt  # scale()'s factor, formed as it forms it
        i, j, hb = (net._i, net._j, net._held_vp) if self.ends is None else self.ends
        return _residual_norm(i, j, hb, self.g, self.gb, np.ascontiguousarray(P, dtype=np.float64),
                              net._held_pressure, np.ascontiguousarray(inflow, dtype=np.float64) if has_inflow else
                              _NO_INFLOW, has_inflow, self.V_new, np.ascontiguousarray(rho, dtype=np.float64), self.m_old,
                              float(self.dt), size_factor, float(net.options.newton_tolerance))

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


_NO_INFLOW = np.zeros(1)


@njit(cache=True)
def _residual_norm(i, j, hb, g, gb, P, held_pressure, inflow, has_inflow, V_new, rho, m_old, dt, size_factor, tol):
    """:meth:`StepSystem.residual` with :func:`_outflow`'s sums, ``norm = max(|R| / scale(size))`` (NaN if any
    entry is NaN, as ``np.max``) and whether every R is finite, in one pass over the pores after the sums: each
    value formed by the operations of the numpy expressions in their order (bit-identical)."""
    n = V_new.shape[0]
    # the six sums of _outflow per pore side by side (out_i, size_i, out_j, size_j, out_b, size_b): a channel's
    # two updates at a pore in one cache line (0.164 against 0.187 ms at 6,450 pores, the same sums)
    acc = np.zeros((n, 6))
    for k in range(i.shape[0]):
        f = g[k] * (P[i[k]] - P[j[k]])
        a, b = i[k], j[k]
        acc[a, 0] += f
        acc[a, 1] += abs(f)
        acc[b, 2] += f
        acc[b, 3] += abs(f)
    for k in range(hb.shape[0]):
        f = gb[k] * (P[hb[k]] - held_pressure[k])
        acc[hb[k], 4] += f
        acc[hb[k], 5] += abs(f)
    R, size = np.empty(n), np.empty(n)
    norm = -np.inf
    finite = True
    for v in range(n):
        out = acc[v, 0] - acc[v, 2] + acc[v, 4]
        if has_inflow:
            out = out - inflow[v]
        s = acc[v, 1] + acc[v, 3] + acc[v, 5]
        r = V_new[v] * rho[v] - m_old[v] + dt * out
        R[v], size[v] = r, s
        scale = m_old[v] + size_factor * s / tol
        if not scale <= 1e-300 and not scale > 1e-300:
            pass  # NaN: np.maximum keeps it
        elif scale < 1e-300:
            scale = 1e-300
        a = abs(r) / scale
        if a != a or norm != norm:
            norm = np.nan
        elif a > norm:
            norm = a
        if not (r - r == 0.0):
            finite = False
    return R, size, norm, finite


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
