"""Numba kernels of the Peng–Robinson EOS: the cubic's roots, fused density and dP/drho loops.

Formulas in ``peng_robinson``'s docstring; these are per-point loops compiled on first call and
cached on disk (``cache=True``), called by the array functions there.
"""

from __future__ import annotations

import numpy as np
from numba import njit

GAS_CONSTANT = 8.31446261815324          # R [J/(mol K)], CODATA 2018 (exact N_A k)
OMEGA_A = 0.4572355289213821893834601962  # exact roots of the PR critical conditions
OMEGA_B = 0.0777960739038884559718447100
SQRT2 = np.sqrt(2.0)


@njit(cache=True)
def _polished_root(Z, c2, c1, c0):
    """Z after two Newton steps on Z^3 + c2 Z^2 + c1 Z + c0 = 0 (Horner), skipping flat points."""
    for _ in range(2):
        f = ((Z + c2) * Z + c1) * Z + c0
        df = (3.0 * Z + 2.0 * c2) * Z + c1
        if df != 0.0:
            step = f / df
            if abs(step) < 0.5 * abs(Z):
                Z -= step
    return Z


@njit(cache=True)
def _log_fugacity_coefficient(Z, A, B):
    """ln phi of PR at root Z (= reduced residual Gibbs energy); +inf for roots Z <= B."""
    if not Z > B:
        return np.inf
    return (Z - 1.0 - np.log(Z - B) - A / (2.0 * SQRT2 * B)
            * np.log((Z + (1.0 + SQRT2) * B) / (Z + (1.0 - SQRT2) * B)))


@njit(cache=True)
def _tension_root(a, b, c2, c1, c0, p, half_q, discriminant, shift):
    """The liquid root under tension (P < 0, so B < 0): v = Z R T / P > b means Z < B, and the
    smallest such volume (the liquid branch, where P falls from +inf at v = b) is the largest real
    root below B. NaN if there is none (no liquid at this P: below the liquid spinodal the only
    roots left are on the mechanically unstable branch, which the caller rejects by dP/drho <= 0)."""
    best = -np.inf
    if discriminant > 0.0:
        w = -half_q - np.copysign(np.sqrt(discriminant), 2.0 * half_q)
        u = np.copysign(abs(w) ** (1.0 / 3.0), w)
        t = u - p / (3.0 * u) if u != 0.0 else 0.0
        z = _polished_root(t - shift, c2, c1, c0)
        if z < b:
            best = z
    else:
        r = np.sqrt(max(-p / 3.0, 0.0))
        r3 = r * r * r
        cos_arg = min(max(-half_q / r3, -1.0), 1.0) if r3 > 0.0 else 0.0
        phi = np.arccos(cos_arg)
        for k in range(3):
            z = _polished_root(2.0 * r * np.cos((phi - 2.0 * np.pi * k) / 3.0) - shift, c2, c1, c0)
            if z < b and z > best:
                best = z
    return best if best > -np.inf else np.nan


@njit(cache=True)
def compressibility(a, b, root_code):
    """The chosen PR root Z for A = a, B = b; root_code 0 stable, 1 liquid, 2 vapour. Under tension
    (B < 0, i.e. P < 0) only a liquid exists, whatever the code: :func:`_tension_root`."""
    c2 = b - 1.0
    c1 = a - 3.0 * b * b - 2.0 * b
    c0 = -(a * b - b * b - b * b * b)
    shift = c2 / 3.0                      # Z = t - c2/3 gives t^3 + p t + q = 0
    p = c1 - c2 * shift
    q = (2.0 * shift * shift - c1) * shift + c0   # 2 c2^3/27 - c2 c1/3 + c0
    half_q = 0.5 * q
    discriminant = half_q * half_q + (p / 3.0) ** 3
    if b < 0.0:
        return _tension_root(a, b, c2, c1, c0, p, half_q, discriminant, shift)
    if discriminant > 0.0:                # one real root, Cardano in its stable form
        w = -half_q - np.copysign(np.sqrt(discriminant), q)
        u = np.copysign(abs(w) ** (1.0 / 3.0), w)
        t = u - p / (3.0 * u) if u != 0.0 else 0.0
        return _polished_root(t - shift, c2, c1, c0)
    r = np.sqrt(max(-p / 3.0, 0.0))       # three real roots, trigonometric form
    r3 = r * r * r
    cos_arg = min(max(-half_q / r3, -1.0), 1.0) if r3 > 0.0 else 0.0
    phi = np.arccos(cos_arg)
    if root_code == 1:  # the liquid root, unless it is not physical (Z <= B): only what is returned is polished
        z_small = _polished_root(2.0 * r * np.cos((phi + 2.0 * np.pi) / 3.0) - shift, c2, c1, c0)
        if z_small > b:
            return z_small
        return _polished_root(2.0 * r * np.cos(phi / 3.0) - shift, c2, c1, c0)
    z_large = _polished_root(2.0 * r * np.cos(phi / 3.0) - shift, c2, c1, c0)
    if root_code == 2:
        return z_large
    z_small = _polished_root(2.0 * r * np.cos((phi + 2.0 * np.pi) / 3.0) - shift, c2, c1, c0)
    if not z_small > b:
        return z_large
    if _log_fugacity_coefficient(z_small, a, b) < _log_fugacity_coefficient(z_large, a, b):
        return z_small
    return z_large


@njit(cache=True)
def compressibility_kernel(A, B, root_code, Z):
    """Z[i] = compressibility(A[i], B[i], root_code) for 1-D arrays."""
    for i in range(A.size):
        Z[i] = compressibility(A[i], B[i], root_code)


#: Newton steps from a nearby guess before :func:`near_compressibility` falls back to the closed form
_NEAR_ITERATIONS = 6
#: a Newton step below this fraction of Z is the last one: Newton's error after it is ~K step^2
#: (K = |f''/2f'| Z, O(1) away from a double root), far below an ulp of Z
_NEAR_STEP = 1e-10
#: the other roots must lie this far (relative to the roots' scale) from the one found for the
#: root choice to be read off them (closer: the closed form decides)
_NEAR_SEPARATION = 1e-6


@njit(cache=True)
def near_compressibility(a, b, root_code, guess):
    r"""The PR root Z of :func:`compressibility` for A = a, B = b, found by Newton from ``guess``
    (e.g. the root of a nearby state: the last step's molar volume at the new P and T) and checked
    to be the root :func:`compressibility` chooses; the closed form (:func:`compressibility`) when
    the guess is not finite, under tension (B < 0), when Newton does not converge in
    ``_NEAR_ITERATIONS`` steps or when the choice cannot be read off the other two roots.

    The check: the cubic divided by (Z - z) leaves :math:`Z^2 + e_1 Z + e_0`,
    :math:`e_1 = c_2 + z`, :math:`e_0 = c_1 + z e_1`, whose roots are the other two. If they are
    complex, z is the only real root (every ``root_code`` takes it); else z is accepted as the
    liquid root (code 1) when it is above B and below both, as the vapour root (code 2) when above
    both, each by ``_NEAR_SEPARATION``; the stable root (code 0) of three real ones needs the
    Gibbs energies, so the closed form. Newton stops at a step below ``_NEAR_STEP`` of Z, after
    which its error (~step^2) is below round-off: the same root as the closed form's two polished
    Newton steps to a few ulps."""
    if not (np.isfinite(guess) and b > 0.0):
        return compressibility(a, b, root_code)
    c2 = b - 1.0
    c1 = a - 3.0 * b * b - 2.0 * b
    c0 = -(a * b - b * b - b * b * b)
    z = guess
    converged = False
    for _ in range(_NEAR_ITERATIONS):
        f = ((z + c2) * z + c1) * z + c0
        df = (3.0 * z + 2.0 * c2) * z + c1
        if not (df != 0.0 and np.isfinite(df)):
            break
        step = f / df
        z -= step
        if abs(step) <= _NEAR_STEP * abs(z):
            converged = True
            break
    if not (converged and z > b):
        return compressibility(a, b, root_code)
    e1 = c2 + z
    e0 = c1 + z * e1
    discriminant = e1 * e1 - 4.0 * e0
    width = _NEAR_SEPARATION * (abs(e1) + abs(z) + 1e-300)
    if discriminant < -width * width:
        return z  # the other two roots are complex
    if root_code == 0:
        return compressibility(a, b, root_code)
    root = np.sqrt(max(discriminant, 0.0))
    low, high = 0.5 * (-e1 - root), 0.5 * (-e1 + root)
    if root_code == 1 and z < low - width:
        return z
    if root_code == 2 and z > high + width:
        return z
    return compressibility(a, b, root_code)


@njit(cache=True)
def _attraction_covolume(T, Tc, Pc, omega):
    kappa = 0.37464 + 1.54226 * omega - 0.26992 * omega * omega
    root_alpha = 1.0 + kappa * (1.0 - np.sqrt(T / Tc))
    a_alpha = OMEGA_A * (GAS_CONSTANT * Tc) ** 2 / Pc * root_alpha * root_alpha
    return a_alpha, OMEGA_B * GAS_CONSTANT * Tc / Pc


@njit(cache=True)
def _root_density(P, T, RT, Z, a_alpha, b, M, shift):
    """rho = M / (Z R T / P − c) of the root Z; under tension (P < 0) only on the mechanically
    stable liquid branch (dP/dv < 0), else NaN."""
    rho = M / (Z * RT / P - shift)
    if P < 0.0:
        v = Z * RT / P
        denominator = v * (v + b) + b * (v - b)
        if not (v > b and -GAS_CONSTANT * T / ((v - b) * (v - b)) + 2.0 * a_alpha * (v + b) / (denominator * denominator) < 0.0):
            rho = np.nan
    return rho


@njit(cache=True)
def density_kernel(P, T, Tc, Pc, omega, M, shift, root_code, rho):
    """rho[i] = M / (Z R T / P − c) at P[i], T[i] (1-D arrays)."""
    for i in range(P.size):
        a_alpha, b = _attraction_covolume(T[i], Tc, Pc, omega)
        RT = GAS_CONSTANT * T[i]
        A = a_alpha * P[i] / (RT * RT)
        B = b * P[i] / RT
        Z = compressibility(A, B, root_code)
        rho[i] = _root_density(P[i], T[i], RT, Z, a_alpha, b, M, shift)


@njit(cache=True, error_model="numpy")  # a zero guess gives an infinite volume: the closed form
def near_density_kernel(P, T, guess, Tc, Pc, omega, M, shift, root_code, rho):
    """rho[i] of :func:`density_kernel`, the root found from the density ``guess[i]`` [kg/m^3] (its
    molar volume at P[i], T[i]: :func:`near_compressibility`; NaN: no guess)."""
    for i in range(P.size):
        a_alpha, b = _attraction_covolume(T[i], Tc, Pc, omega)
        RT = GAS_CONSTANT * T[i]
        A = a_alpha * P[i] / (RT * RT)
        B = b * P[i] / RT
        Z = near_compressibility(A, B, root_code, P[i] * (M / guess[i] + shift) / RT)
        rho[i] = _root_density(P[i], T[i], RT, Z, a_alpha, b, M, shift)


@njit(cache=True)
def dpressure_ddensity_kernel(rho, T, Tc, Pc, omega, M, shift, out):
    """out[i] = (dP/drho)_T at rho[i], T[i]; NaN where v = M/rho + c <= b."""
    for i in range(rho.size):
        a_alpha, b = _attraction_covolume(T[i], Tc, Pc, omega)
        v = M / rho[i] + shift
        if not v > b:
            out[i] = np.nan
            continue
        denominator = v * (v + b) + b * (v - b)
        dP_dv = (-GAS_CONSTANT * T[i] / ((v - b) * (v - b))
                 + 2.0 * a_alpha * (v + b) / (denominator * denominator))
        out[i] = -dP_dv * M / (rho[i] * rho[i])


@njit(cache=True, error_model="numpy")
def _density_and_slope(P, T, a_alpha, b, M, shift, root_code, guess):
    """rho and (dP/drho)_T at P, T in one pass (as density_kernel and dpressure_ddensity_kernel),
    given a alpha(T) and b of :func:`_attraction_covolume`; the root found from the density
    ``guess`` [kg/m^3] (:func:`near_compressibility`; NaN: the closed form)."""
    RT = GAS_CONSTANT * T
    Z = near_compressibility(a_alpha * P / (RT * RT), b * P / RT, root_code, P * (M / guess + shift) / RT)
    rho = M / (Z * RT / P - shift)
    v = M / rho + shift
    if not v > b:
        return rho, np.nan
    denominator = v * (v + b) + b * (v - b)
    dP_dv = -RT / ((v - b) * (v - b)) + 2.0 * a_alpha * (v + b) / (denominator * denominator)
    return rho, -dP_dv * M / (rho * rho)


@njit(cache=True, error_model="numpy")  # x/0 gives inf/nan (then the safeguards), as in numpy
def split_log_pressure_kernel(m_q, m_p, V, T, x0, liquid, liquid_root, gas, gas_root, rtol, final_step2,
                              max_iterations, step_limit, ceiling, P, rho_q, rho_p, unbounded, converged,
                              guess_q, guess_p):
    """The safeguarded Newton on g(ln P) of :mod:`solvers.fluids.two_phase`, pore by pore, for two
    Peng–Robinson phases (``liquid``, ``gas``: arrays Tc, Pc, omega, M, shift). Each pore iterates
    on its own, so a pore stops as soon as it has converged, with no array bookkeeping. The cubic's
    roots are found from the densities ``guess_q, guess_p`` [kg/m^3] at the first iterate (NaN: none)
    and from the last iterate's at the next (:func:`near_compressibility`)."""
    eps4 = 4.0 * np.finfo(np.float64).eps
    for i in range(m_q.size):
        x, lo, hi = x0[i], -np.inf, np.inf
        converged[i] = False
        aq, bq = _attraction_covolume(T[i], liquid[0], liquid[1], liquid[2])
        ap, bp = _attraction_covolume(T[i], gas[0], gas[1], gas[2])
        rq, rp = guess_q[i], guess_p[i]
        for _ in range(max_iterations):
            Pi = np.exp(x)
            rq, sq = _density_and_slope(Pi, T[i], aq, bq, liquid[3], liquid[4], liquid_root, rq)
            rp, sp = _density_and_slope(Pi, T[i], ap, bp, gas[3], gas[4], gas_root, rp)
            P[i], rho_q[i], rho_p[i] = Pi, rq, rp
            vq = m_q[i] / (V[i] * rq)
            vp = m_p[i] / (V[i] * rp)
            g = vq + vp - 1.0
            slope = -Pi * (vq / (rq * sq) + vp / (rp * sp))
            if g > 0.0:
                lo = x
            if g < 0.0:
                hi = x
            step = -g / slope
            if step > step_limit:  # clipped as np.clip does (NaN stays NaN)
                step = step_limit
            elif step < -step_limit:
                step = -step_limit
            x_new = x + step
            newton = np.isfinite(x_new) and x_new > lo and x_new < hi
            if not newton:
                if np.isfinite(lo) and np.isfinite(hi):
                    x_new = 0.5 * (lo + hi)
                elif np.isfinite(lo):
                    x_new = lo + step_limit
                else:
                    x_new = hi - step_limit
            if (abs(x_new - x) <= rtol or g == 0.0 or hi - lo <= rtol or abs(g) <= eps4
                    or (hi == np.inf and x > ceiling)):
                converged[i] = True
                break
            if newton and (x_new - x) ** 2 <= final_step2:
                # a last Newton step this small leaves ~(step)^2 << rtol: take it, with the
                # densities carried along their slopes (d rho / d ln P = P / (dP/drho))
                s = x_new - x
                P[i], rho_q[i], rho_p[i] = np.exp(x_new), rq + s * Pi / sq, rp + s * Pi / sp
                converged[i] = True
                break
            x = x_new
        unbounded[i] = hi == np.inf
