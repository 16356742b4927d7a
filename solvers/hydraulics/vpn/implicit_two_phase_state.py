r"""Pore states of the fully implicit two-phase network: the split of the new masses finished from
an evaluated state, without another equation-of-state call.

After Newton has converged at :math:`y^* = (P^*, \alpha^*)`, the step's masses are set in flux
form and the pores' state comes from those masses by the two-phase split
(:func:`solvers.fluids.split_two_phase`). The masses differ from :math:`m(y^*)` only by Newton's
residual (below ``newton_tolerance`` of the pore's mass), and the densities and their slopes at
:math:`P^*` are already known from the last residual evaluation. The split's safeguarded Newton on

.. math:: g(x) = \frac{m_q}{V \rho_q(e^x)} + \frac{m_p}{V \rho_p(e^x)} - 1,\qquad
          g'(x) = -P \Big(\frac{v_q}{\rho_q\, \partial_\rho P_q} + \frac{v_p}{\rho_p\, \partial_\rho P_p}\Big)

started at :math:`x = \ln P^*` therefore takes one step :math:`s = -g/g'` with :math:`s^2` at or
below its last-step threshold, which it accepts without a further evaluation, moving the densities
along their slopes, :math:`\rho_k \leftarrow \rho_k + s P / \partial_\rho P_k` (its error is
:math:`O(s^2)`, ~1e-20 here). :func:`finish_split` does that step for every pore where the split
would; the others (single-phase pores, larger steps) go through the split itself. The liquid
fraction is taken as the split takes it (the better conditioned of :math:`v_q` and
:math:`1 - v_p`).

When a pore's temperature changes by :math:`\Delta T` at fixed masses and volume (a received
``cell.temperature``), the split starts from the first-order pressure change
(:func:`temperature_predicted_pressure`): with :math:`\beta_k = (\partial P/\partial T)_{\rho,k}`
and :math:`c_k = (\partial P/\partial\rho)_{T,k}`, the volume balance
:math:`\sum_k m_k/\rho_k = V` held to first order gives

.. math:: \Delta P = \frac{\sum_k w_k \beta_k}{\sum_k w_k}\,\Delta T,\qquad w_k = \frac{m_k}{\rho_k^2 c_k},

whose error is :math:`O(\Delta T^2)`: at the millisecond steps of a cooling scene (mK per step)
the split's first step from it is already its last (one equation-of-state evaluation per phase
instead of two). The split's answer does not depend on its start (same tolerance).
"""

from __future__ import annotations

import numpy as np

from solvers.fluids import split_two_phase
from solvers.fluids.derivatives import thermal_pressure_coefficient
from solvers.fluids.two_phase import _CLOSURE_TOLERANCE, _FINAL_STEP2

__all__ = ["finish_split", "temperature_predicted_pressure", "SPLIT_RTOL"]

#: the split's default tolerance on ln P (:func:`solvers.fluids.split_two_phase`)
SPLIT_RTOL = 1e-13


def finish_split(liquid, gas, m_q, m_p, V, T, P, rho_q, rho_p, c2_q, c2_p):
    r"""Pressure, liquid fraction and densities ``(P, alpha, rho_q, rho_p)`` of the masses
    ``m_q, m_p`` [kg] in volumes V [m^3] at T [K], given the densities [kg/m^3] and
    :math:`\partial_\rho P` [Pa m^3/kg] of both phases at the pressures P [Pa] near the answer
    (module docstring). Pores where one closing Newton step is not enough, or holding one phase,
    are split by :func:`solvers.fluids.split_two_phase` from P. Raises as the split does."""
    with np.errstate(invalid="ignore", divide="ignore"):
        vq = m_q / (V * rho_q)
        vp = m_p / (V * rho_p)
        g = vq + vp - 1.0
        slope = -P * (vq / (rho_q * c2_q) + vp / (rho_p * c2_p))
        s = -g / slope
    usable = ((m_q > 0.0) & (m_p > 0.0) & (P > 0.0) & np.isfinite(s) & np.isfinite(rho_q) & np.isfinite(rho_p)
              & (rho_q > 0.0) & (rho_p > 0.0) & (c2_q > 0.0) & (c2_p > 0.0) & np.isfinite(c2_q) & np.isfinite(c2_p))
    # the split stops without a step when g is at round-off or the step below its tolerance, and
    # takes a last step without an evaluation when its square is below _FINAL_STEP2 * rtol
    stay = usable & ((np.abs(s) <= SPLIT_RTOL) | (g == 0.0) | (np.abs(g) <= 4.0 * np.finfo(float).eps))
    move = usable & ~stay & (s * s <= _FINAL_STEP2 * SPLIT_RTOL)
    s = np.where(move, s, 0.0)
    P_new = np.where(move, P * np.exp(s), P)
    with np.errstate(invalid="ignore", divide="ignore"):
        rq = np.where(move, rho_q + s * P / c2_q, rho_q)
        rp = np.where(move, rho_p + s * P / c2_p, rho_p)
        lv, gv = m_q / (V * rq), m_p / (V * rp)
    alpha = np.clip(np.where(lv <= 0.5, lv, 1.0 - gv), 0.0, 1.0)
    done = (stay | move) & (np.abs(lv + gv - 1.0) <= _CLOSURE_TOLERANCE)
    if not np.all(done):
        rest = ~done
        P_new, alpha, rq, rp = P_new.copy(), alpha.copy(), rq.copy(), rp.copy()
        P_new[rest], alpha[rest], rq[rest], rp[rest] = split_two_phase(liquid, gas, m_q[rest], m_p[rest], V[rest],
                                                                       T[rest], pressure_guess=P[rest])
    return P_new, alpha, rq, rp


def temperature_predicted_pressure(liquid, gas, m_q, m_p, P, rho_q, rho_p, T_old, T_new):
    r"""The pressures [Pa] of pores of masses ``m_q, m_p`` [kg] at pressures P [Pa], densities
    ``rho_q, rho_p`` [kg/m^3] and temperatures ``T_old`` [K] after their temperature changes to
    ``T_new`` at fixed masses and volumes, to first order in :math:`\Delta T` (module docstring;
    :math:`\beta_k` by :func:`solvers.fluids.derivatives.thermal_pressure_coefficient`). A start
    for the split; pores where the prediction is not a finite positive pressure keep P."""
    with np.errstate(invalid="ignore", divide="ignore"):
        weights, shifts = [], []
        for model, m, rho in ((liquid, m_q, rho_q), (gas, m_p, rho_p)):
            w = np.where(m > 0.0, m / (rho * rho * model.dpressure_ddensity(rho, T_old)), 0.0)
            beta = np.where(m > 0.0, thermal_pressure_coefficient(model, rho, T_old), 0.0)
            weights.append(w)
            shifts.append(w * beta)
        predicted = P + (shifts[0] + shifts[1]) / (weights[0] + weights[1]) * (T_new - T_old)
    return np.where(np.isfinite(predicted) & (predicted > 0.0), predicted, P)
