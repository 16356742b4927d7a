r"""Laminar flow in the channels of the virtual pore network: pure array functions.

A channel joins the centroids of two virtual pores i, j through their shared face: a slot of
gap (hydraulic aperture) h [m], width b [m] and length L [m] (see
:func:`cosim.mesh.geometry.channel_geometry`). The flow in it is laminar, incompressible and
driven by the pressure gradient :math:`G = (P_i - P_j)/L` [Pa/m]; it is positive from i to j.

Single phase (the paper's eq. 1 times the width b)
--------------------------------------------------

.. math:: M = \rho \, \frac{h^3 b}{12 \mu} \, \frac{P_i - P_j}{L} \quad [\mathrm{kg/s}]

Two phases: stratified plane Poiseuille flow (regime c of the paper, §2.2)
-------------------------------------------------------------------------

Liquid (q, viscosity :math:`\mu_q`) fills :math:`0 < y < a` next to the lower wall, gas (p,
:math:`\mu_p`) fills :math:`a < y < h`, with :math:`a = s h` and s the face liquid fraction.
Fully developed flow, no gravity: in each layer :math:`\mu_k u_k'' = -G`, so the shear stress
:math:`\tau = \mu u'` obeys :math:`d\tau/dy = -G` in both layers. Continuity of the shear
stress at the interface makes :math:`\tau` one straight line across the gap,

.. math:: \tau(y) = G (y_0 - y),

with :math:`y_0` the (unknown) height where the shear vanishes, i.e. the velocity peaks.
Integrating :math:`u' = \tau/\mu(y)` from the lower wall (no slip, :math:`u(0) = 0`) gives a
velocity that is continuous at :math:`y = a` by construction; no slip at the upper wall,
:math:`u(h) = \int_0^h G (y_0 - y)/\mu(y)\,dy = 0`, fixes :math:`y_0`:

.. math::

    \frac{y_0 a - a^2/2}{\mu_q} + \frac{y_0 (h - a) - (h^2 - a^2)/2}{\mu_p} = 0
    \;\Rightarrow\;
    y_0 = \eta h,\qquad \eta(s, m) = \frac{s^2 + m (1 - s^2)}{2\,(s + m (1 - s))},\qquad
    m = \mu_q / \mu_p .

The velocity profiles are :math:`u_q = (G/\mu_q)(y_0 y - y^2/2)` and, with :math:`z = h - y`
measured from the upper wall, :math:`u_p = (G/\mu_p)((h - y_0) z - z^2/2)`. Integrating over
each layer, the volume flow rates per unit width [m^2/s] are

.. math::

    Q_q = \frac{G h^3}{\mu_q}\left(\frac{\eta s^2}{2} - \frac{s^3}{6}\right),\qquad
    Q_p = \frac{G h^3}{\mu_p}\left(\frac{(1 - \eta)(1 - s)^2}{2} - \frac{(1 - s)^3}{6}\right),

the mass flow rates :math:`M_k = \rho_k Q_k b` [kg/s], and the wall shear stresses (on the
fluid's walls, in the direction of the flow) [Pa]

.. math:: \tau_{\mathrm{lower}} = G h \eta,\qquad \tau_{\mathrm{upper}} = G h (1 - \eta),

whose sum :math:`G h` is the force balance of the slot (pressure drop times gap). Limits:
s = 1 or s = 0 gives :math:`\eta = 1/2` and the cubic law of the phase present
(:math:`1/4 - 1/6 = 1/12`); m = 1 gives :math:`\eta = 1/2` and
:math:`Q_q + Q_p = G h^3 / (12 \mu)`, single-phase flow split at the interface.
"""

from __future__ import annotations

import numpy as np
from numba import njit

__all__ = [
    "cubic_law_conductance",
    "cubic_law_mass_flow",
    "two_layer_shear_zero",
    "two_layer_conductances",
    "two_layer_mass_flow",
]


def cubic_law_conductance(aperture, width, length, viscosity):
    r"""Volumetric conductance of a slot, :math:`k = h^3 b / (12 \mu L)` [m^3/(Pa s)].

    ``aperture`` h [m], ``width`` b [m], ``length`` L [m] (> 0), ``viscosity`` mu [Pa s].
    A zero aperture gives a zero conductance.
    """
    h = np.asarray(aperture, dtype=np.float64)
    return h * h * h * np.asarray(width) / (12.0 * np.asarray(viscosity) * np.asarray(length))


def cubic_law_mass_flow(density, aperture, width, length, viscosity, pressure_drop):
    r"""Single-phase mass flow rate, the paper's eq. 1 times the width:
    :math:`M = \rho h^3 b (P_i - P_j) / (12 \mu L)` [kg/s], positive from i to j.

    ``density`` rho [kg/m^3] (of the upwind pore), ``pressure_drop`` P_i − P_j [Pa].
    """
    return np.asarray(density) * cubic_law_conductance(aperture, width, length, viscosity) * np.asarray(pressure_drop)


def two_layer_shear_zero(liquid_fraction, viscosity_ratio):
    r"""Relative height :math:`\eta = y_0/h` [-] of zero shear in the two-layer slot (module docstring):
    :math:`\eta = (s^2 + m(1 - s^2)) / (2 (s + m (1 - s)))`, s the liquid fraction [-],
    m = mu_q / mu_p [-]. Lies in [0, 1]; 1/2 at s = 0, s = 1 and m = 1."""
    s = np.clip(np.asarray(liquid_fraction, dtype=np.float64), 0.0, 1.0)
    m = np.asarray(viscosity_ratio, dtype=np.float64)
    return (s * s + m * (1.0 - s * s)) / (2.0 * (s + m * (1.0 - s)))


def two_layer_conductances(aperture, width, length, liquid_fraction, liquid_viscosity, gas_viscosity):
    r"""Volumetric conductances of the liquid and gas layers, :math:`k_k = Q_k b / (G L)` [m^3/(Pa s)],
    so that the volume flow rate of phase k is :math:`k_k (P_i - P_j)` [m^3/s].

    .. math:: k_q = \frac{h^3 b}{\mu_q L}\left(\frac{\eta s^2}{2} - \frac{s^3}{6}\right),\qquad
              k_p = \frac{h^3 b}{\mu_p L}\left(\frac{(1-\eta)(1-s)^2}{2} - \frac{(1-s)^3}{6}\right)

    Returns ``(k_liquid, k_gas, eta)``; both conductances are >= 0 and vanish with h.
    """
    s = np.clip(np.asarray(liquid_fraction, dtype=np.float64), 0.0, 1.0)
    mu_q = np.asarray(liquid_viscosity, dtype=np.float64)
    mu_p = np.asarray(gas_viscosity, dtype=np.float64)
    eta = two_layer_shear_zero(s, mu_q / mu_p)
    h = np.asarray(aperture, dtype=np.float64)
    scale = h * h * h * np.asarray(width) / np.asarray(length)
    c = 1.0 - s
    k_liquid = scale / mu_q * np.maximum(s * s * (0.5 * eta - s / 6.0), 0.0)
    k_gas = scale / mu_p * np.maximum(c * c * (0.5 * (1.0 - eta) - c / 6.0), 0.0)
    return k_liquid, k_gas, eta


def two_layer_mass_flow(liquid_density, gas_density, aperture, width, length, liquid_fraction,
                        liquid_viscosity, gas_viscosity, pressure_drop):
    r"""Mass flow rates of the two stratified layers and the wall shear stresses.

    ``liquid_density``, ``gas_density`` [kg/m^3] (upwind), ``aperture`` h, ``width`` b,
    ``length`` L [m], ``liquid_fraction`` s (face value, upwind) [-], viscosities [Pa s],
    ``pressure_drop`` P_i − P_j [Pa].

    Returns ``(M_liquid, M_gas, tau_lower, tau_upper)``: :math:`M_k = \rho_k k_k (P_i - P_j)`
    [kg/s] and :math:`\tau_{lower} = G h \eta`, :math:`\tau_{upper} = G h (1 - \eta)` [Pa],
    signed like G = (P_i − P_j)/L. Derivation: module docstring.
    """
    k_q, k_p, eta = two_layer_conductances(aperture, width, length, liquid_fraction, liquid_viscosity, gas_viscosity)
    dp = np.asarray(pressure_drop, dtype=np.float64)
    g_h = dp / np.asarray(length) * np.asarray(aperture)
    return (np.asarray(liquid_density) * k_q * dp, np.asarray(gas_density) * k_p * dp,
            g_h * eta, g_h * (1.0 - eta))


@njit(cache=True)
def upwind_conductance(i, j, h, b, L, P, rho, mu):
    """The channels' upwind mass conductances ``rho_up h^3 b / (12 mu_up L)`` (upwind: pore i where
    P_i >= P_j) in one pass, the products of :func:`cubic_law_conductance` in its order
    (bit-identical)."""
    out = np.empty(i.shape[0])
    for k in range(i.shape[0]):
        u = i[k] if P[i[k]] >= P[j[k]] else j[k]
        out[k] = rho[u] * (h[k] * h[k] * h[k] * b[k] / (12.0 * mu[u] * L[k]))
    return out
