r"""Two-phase split of a virtual pore: one pressure shared by liquid and gas (the paper, §2.2.2).

Given the liquid mass m_q [kg], gas mass m_p [kg], pore volume V [m^3] and temperature T [K] of
every pore, find the pressure P [Pa] and liquid fraction alpha [-] with

.. math::

    m_q = \alpha V \rho_q(P, T),\qquad m_p = (1 - \alpha) V \rho_p(P, T),

i.e. the root of the volume balance, written in x = ln P,

.. math::

    g(x) = \frac{m_q}{V \rho_q(e^x, T)} + \frac{m_p}{V \rho_p(e^x, T)} - 1 = 0,\qquad
    \frac{dg}{dx} = -P \left(\frac{m_q}{V \rho_q^2\, \partial_\rho P_q}
                    + \frac{m_p}{V \rho_p^2\, \partial_\rho P_p}\right).

g decreases with P (both densities grow with pressure), so a bracket [lo, hi] in x is kept for
every pore from the evaluated signs of g, and Newton steps that leave it are replaced by
bisection in log space (or by a step of e^3 while one side is still open). All unconverged
pores advance together, one vectorised density evaluation per phase and iteration; when both
phases are Peng–Robinson, the same iteration runs compiled, pore by pore (numba). The start
is the gas filling what the liquid leaves at 0.1 MPa (or, if the liquid alone overfills the
pore at 0.1 MPa, the liquid compressed into the whole pore).

Single-phase pores (one mass exactly 0) are closed form: P = P_q(m_q/V, T), alpha = 1 (or the
gas alone, alpha = 0); the absent phase's density is reported at that P (NaN if P <= 0).

The liquid fraction is returned as m_q/(V rho_q) when the liquid holds at most half the pore and
as 1 − m_p/(V rho_p) otherwise, the better-conditioned of the two.

Note: a Peng–Robinson liquid built with root="stable" turns to vapour below its saturation
pressure (3.0 kPa for PR water at 300 K), where rho_q jumps; if the balance falls into that jump
the split raises ValueError saying so. Build the liquid with root="liquid" for pores that may
fall that low (the VPN has no phase change, so its liquid stays on the liquid branch).
"""

from __future__ import annotations

import logging

import numpy as np

__all__ = ["split_two_phase"]

logger = logging.getLogger(__name__)

_LOG_STEP_LIMIT = 3.0        # largest Newton step in ln P (a factor e^3 ~ 20 in P)
_CLOSURE_TOLERANCE = 1e-9    # |V_q + V_p − V| / V accepted at the end, else ValueError
_LOG_PRESSURE_CEILING = np.log(1e13)   # give up on fitting the masses beyond 10 TPa
#: Peng–Robinson kernel: a Newton step s with s^2 <= _FINAL_STEP2 * rtol is the last: Newton's
#: error after it is ~K s^2 (K = |g''/2g'| in ln P, O(1) here), i.e. 1e-3 K rtol, so it is taken
#: without a further EOS evaluation, the densities moved along their exact slopes (an O(s^2) error
#: as well). Not for the other backends, whose densities carry their own solver noise.
_FINAL_STEP2 = 1e-3


def _first_bad_index(mask: np.ndarray) -> int:
    return int(np.flatnonzero(mask.ravel())[0])


def _validated(liquid_mass, gas_mass, volume, T):
    """Broadcast the inputs to 1-D float arrays; ValueError naming the first bad pore."""
    arrays = np.broadcast_arrays(*(np.asarray(a, float) for a in
                                   (liquid_mass, gas_mass, volume, T)))
    shape = arrays[0].shape
    m_q, m_p, V, T = (np.ascontiguousarray(a).ravel() for a in arrays)
    checks = (
        ("liquid_mass", m_q, ~(np.isfinite(m_q) & (m_q >= 0.0)), "finite and >= 0 kg"),
        ("gas_mass", m_p, ~(np.isfinite(m_p) & (m_p >= 0.0)), "finite and >= 0 kg"),
        ("volume", V, ~(np.isfinite(V) & (V > 0.0)), "finite and > 0 m^3"),
        ("temperature", T, ~(np.isfinite(T) & (T > 0.0)), "finite and > 0 K"),
    )
    for name, values, bad, allowed in checks:
        if bad.any():
            i = _first_bad_index(bad)
            raise ValueError(f"split_two_phase: {name} must be {allowed}; pore {i} has "
                             f"{float(values[i])!r}")
    empty = (m_q == 0.0) & (m_p == 0.0)
    if empty.any():
        i = _first_bad_index(empty)
        raise ValueError(f"split_two_phase: pore {i} holds no fluid (liquid_mass and gas_mass "
                         "both 0); its pressure is undefined")
    return shape, m_q, m_p, V, T


def _density_where_positive(model, P, T):
    out = np.full(P.shape, np.nan)
    positive = P > 0.0
    if positive.any():
        out[positive] = model.density(P[positive], T[positive])
    return out


def _solve_log_pressure(liquid_model, gas_model, m_q, m_p, V, T, rtol, max_iterations,
                        pore_index, pressure_guess=None, density_guess=None):
    """Safeguarded Newton on g(ln P) = 0 for two-phase pores, from ``pressure_guess`` [Pa] where
    given (finite, positive), else from the gas pressure in the volume the liquid leaves at 0.1 MPa.

    Returns P, rho_q, rho_p and ``unbounded``: no pressure tried made the phases fit (g < 0
    never seen), i.e. the masses exceed what the EOS can pack into V.
    """
    n = m_q.size
    lo = np.full(n, -np.inf)
    hi = np.full(n, np.inf)
    if pressure_guess is not None and np.all(np.isfinite(pressure_guess) & (pressure_guess > 0)):
        x = np.log(pressure_guess)  # warm start (e.g. the previous step's pressures)
    else:
        with np.errstate(invalid="ignore", divide="ignore"):
            v_liquid = m_q / liquid_model.density(np.full(n, 1e5), T)
            p_guess = np.where(v_liquid < V, gas_model.pressure(m_p / (V - v_liquid), T),
                               liquid_model.pressure(m_q / V, T))
            x = np.log(np.where(p_guess > 0.0, p_guess, 1e5))
        x = np.where(np.isfinite(x), x, np.log(1e5))
    if _both_peng_robinson(liquid_model, gas_model):
        return _solve_log_pressure_pr(liquid_model, gas_model, m_q, m_p, V, T, x, rtol, max_iterations, pore_index,
                                      density_guess)
    P = np.exp(x)
    rho_q = np.empty(n)
    rho_p = np.empty(n)
    active = np.arange(n)
    for iteration in range(1, max_iterations + 1):
        xa, Ta = x[active], T[active]
        Pa = np.exp(xa)
        rq = liquid_model.density(Pa, Ta)
        rp = gas_model.density(Pa, Ta)
        P[active], rho_q[active], rho_p[active] = Pa, rq, rp
        vq = m_q[active] / (V[active] * rq)
        vp = m_p[active] / (V[active] * rp)
        g = vq + vp - 1.0
        slope = -Pa * (vq / (rq * liquid_model.dpressure_ddensity(rq, Ta))
                       + vp / (rp * gas_model.dpressure_ddensity(rp, Ta)))
        lo_a = np.where(g > 0.0, xa, lo[active])
        hi_a = np.where(g < 0.0, xa, hi[active])
        with np.errstate(invalid="ignore", divide="ignore"):
            step = np.clip(-g / slope, -_LOG_STEP_LIMIT, _LOG_STEP_LIMIT)
            x_new = xa + step
            outside = ~np.isfinite(x_new) | (x_new <= lo_a) | (x_new >= hi_a)
            both = np.isfinite(lo_a) & np.isfinite(hi_a)
            fallback = np.where(both, 0.5 * (lo_a + hi_a),
                                np.where(np.isfinite(lo_a), lo_a + _LOG_STEP_LIMIT,
                                         hi_a - _LOG_STEP_LIMIT))
        x_new = np.where(outside, fallback, x_new)
        done = ((np.abs(x_new - xa) <= rtol) | (g == 0.0)
                | (hi_a - lo_a <= rtol) | (np.abs(g) <= 4.0 * np.finfo(float).eps)
                | (np.isinf(hi_a) & (xa > _LOG_PRESSURE_CEILING)))
        lo[active], hi[active] = lo_a, hi_a
        x[active] = np.where(done, xa, x_new)
        active = active[~done]
        if active.size == 0:
            logger.debug("split_two_phase: %d two-phase pores converged in %d iterations",
                         n, iteration)
            break
    else:
        i = int(active[0])
        raise RuntimeError(f"split_two_phase: no convergence in {max_iterations} iterations "
                           f"for {active.size} pores, first pore {pore_index[i]} (liquid_mass "
                           f"{float(m_q[i])!r}, gas_mass {float(m_p[i])!r}, volume "
                           f"{float(V[i])!r}, T {float(T[i])!r})")
    return P, rho_q, rho_p, ~np.isfinite(hi)


def _both_peng_robinson(liquid_model, gas_model) -> bool:
    from .peng_robinson import PengRobinsonFluid

    return isinstance(liquid_model, PengRobinsonFluid) and isinstance(gas_model, PengRobinsonFluid)


def _solve_log_pressure_pr(liquid_model, gas_model, m_q, m_p, V, T, x0, rtol, max_iterations, pore_index,
                           density_guess=None):
    """:func:`_solve_log_pressure` for two Peng–Robinson phases: the same iteration compiled pore by
    pore (:func:`.cubic_roots.split_log_pressure_kernel`): each pore stops when it has converged,
    with no array bookkeeping, and takes its last small Newton step without another EOS call
    (``_FINAL_STEP2``); measured 2x faster than the vectorised loop from a cold start on 2e5
    random pores, 1.2x from a warm start (BENCHMARKS.md, fluids). The cubic's roots come by Newton
    from ``density_guess`` = (rho_q, rho_p) [kg/m^3] at the first iterate (e.g. the last state's;
    None: the closed form) and from the last iterate's after it (:func:`.cubic_roots.near_compressibility`,
    the same roots to a few ulps)."""
    from .cubic_roots import split_log_pressure_kernel
    from .peng_robinson import _ROOT_CODES

    def constants(model):
        c = model.constants
        return np.array([c.critical_temperature, c.critical_pressure, c.acentric_factor, c.molar_mass, c.shift])

    n = m_q.size
    P, rho_q, rho_p = np.empty(n), np.empty(n), np.empty(n)
    unbounded, converged = np.empty(n, dtype=np.bool_), np.empty(n, dtype=np.bool_)
    guesses = ((np.full(n, np.nan), np.full(n, np.nan)) if density_guess is None
               else tuple(np.ascontiguousarray(np.broadcast_to(g, (n,)), dtype=np.float64) for g in density_guess))
    split_log_pressure_kernel(m_q, m_p, V, T, np.ascontiguousarray(x0, dtype=np.float64),
                              constants(liquid_model), _ROOT_CODES[liquid_model.root],
                              constants(gas_model), _ROOT_CODES[gas_model.root], float(rtol),
                              _FINAL_STEP2 * float(rtol), int(max_iterations),
                              _LOG_STEP_LIMIT, float(_LOG_PRESSURE_CEILING), P, rho_q, rho_p, unbounded, converged,
                              *guesses)
    if not converged.all():
        i = int(np.flatnonzero(~converged)[0])
        raise RuntimeError(f"split_two_phase: no convergence in {max_iterations} iterations "
                           f"for {int((~converged).sum())} pores, first pore {pore_index[i]} (liquid_mass "
                           f"{float(m_q[i])!r}, gas_mass {float(m_p[i])!r}, volume "
                           f"{float(V[i])!r}, T {float(T[i])!r})")
    return P, rho_q, rho_p, unbounded


def split_two_phase(liquid_model, gas_model, liquid_mass, gas_mass, volume, T, *,
                    rtol: float = 1e-13, max_iterations: int = 100, pressure_guess=None, density_guess=None):
    """Pressure and liquid fraction of pores holding liquid and gas at one pressure.

    Parameters
    ----------
    liquid_model, gas_model : FluidModel
        Equations of state of the liquid (q) and gas (p) phases.
    liquid_mass, gas_mass : array_like
        m_q, m_p [kg] per pore, >= 0, not both 0.
    volume : array_like
        V [m^3] per pore, > 0.
    T : array_like
        Temperature [K] per pore, > 0.
    rtol : float
        Convergence of ln P (the Newton step or the bracket width) [-].
    max_iterations : int
        RuntimeError naming the first unconverged pore beyond this.
    pressure_guess : array_like, optional
        Starting pressures [Pa] (e.g. the previous step's), same shape as the masses; the
        safeguarded Newton then needs a few iterations instead of ~10. The answer does not depend
        on it (same tolerance).
    density_guess : tuple of array_like, optional
        (rho_q, rho_p) [kg/m^3] of a nearby state (e.g. the previous step's), same shape as the
        masses: two Peng–Robinson phases then find the cubic's roots by Newton from them instead of
        the closed form (the same roots to a few ulps, checked; :func:`.cubic_roots.near_compressibility`).

    Raises
    ------
    ValueError
        Negative or non-finite masses, non-positive volume or temperature, an empty pore, or
        masses no finite pressure fits into the volume (beyond the EOS's co-volume), naming
        the input and the first bad pore.

    Returns
    -------
    P : ndarray         pressure [Pa]
    liquid_fraction : ndarray   alpha [-] in [0, 1]
    rho_liquid : ndarray        rho_q(P, T) [kg/m^3]
    rho_gas : ndarray           rho_p(P, T) [kg/m^3]

    All have the broadcast shape of the inputs; pore indices in error messages are flat
    (C-order) indices into it. Formulas and method: module docstring.
    """
    shape, m_q, m_p, V, T = _validated(liquid_mass, gas_mass, volume, T)
    n = m_q.size
    P = np.empty(n)
    alpha = np.empty(n)
    rho_q = np.empty(n)
    rho_p = np.empty(n)

    only_liquid = m_p == 0.0
    if only_liquid.any():
        rq = m_q[only_liquid] / V[only_liquid]
        P[only_liquid] = liquid_model.pressure(rq, T[only_liquid])
        rho_q[only_liquid] = rq
        rho_p[only_liquid] = _density_where_positive(gas_model, P[only_liquid], T[only_liquid])
        alpha[only_liquid] = 1.0
    only_gas = m_q == 0.0
    if only_gas.any():
        rp = m_p[only_gas] / V[only_gas]
        P[only_gas] = gas_model.pressure(rp, T[only_gas])
        rho_p[only_gas] = rp
        rho_q[only_gas] = _density_where_positive(liquid_model, P[only_gas], T[only_gas])
        alpha[only_gas] = 0.0
    both = ~(only_liquid | only_gas)
    unbounded = np.zeros(n, dtype=bool)      # two-phase pores no pressure could fit
    if both.any():
        guess = densities = None
        if pressure_guess is not None:
            guess = np.broadcast_to(np.asarray(pressure_guess, dtype=np.float64), shape).ravel()[both]
        if density_guess is not None:
            densities = tuple(np.broadcast_to(np.asarray(d, dtype=np.float64), shape).ravel()[both]
                              for d in density_guess)
        Pb, rq, rp, unbounded[both] = _solve_log_pressure(
            liquid_model, gas_model, m_q[both], m_p[both], V[both], T[both], rtol,
            max_iterations, np.flatnonzero(both), guess, densities)
        liquid_volume = m_q[both] / (V[both] * rq)
        gas_volume = m_p[both] / (V[both] * rp)
        P[both], rho_q[both], rho_p[both] = Pb, rq, rp
        alpha[both] = np.clip(np.where(liquid_volume <= 0.5, liquid_volume, 1.0 - gas_volume),
                              0.0, 1.0)
    with np.errstate(invalid="ignore"):
        closure = np.abs(m_q / (V * rho_q) + m_p / (V * rho_p) - 1.0)
    bad = ~np.isfinite(P) | ~np.isfinite(alpha) | (both & ~(closure <= _CLOSURE_TOLERANCE))
    if bad.any():
        i = _first_bad_index(bad)
        state = (f"pore {i} (liquid_mass {float(m_q[i])!r}, gas_mass {float(m_p[i])!r}, "
                 f"volume {float(V[i])!r}, T {float(T[i])!r})")
        if np.isfinite(P[i]) and not unbounded[i]:
            raise ValueError(f"split_two_phase: no pressure balances the volumes of {state}: "
                             f"a phase density jumps at P = {float(P[i]):.6g} Pa (a root "
                             "change of the EOS; build the liquid with root='liquid')")
        raise ValueError(f"split_two_phase: no finite pressure fits {state}: the masses exceed "
                         "what the equations of state can hold in that volume")
    return (P.reshape(shape), alpha.reshape(shape), rho_q.reshape(shape),
            rho_p.reshape(shape))
