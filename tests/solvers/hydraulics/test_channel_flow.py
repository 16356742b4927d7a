"""Channel flow laws: the cubic law (eq. 1 x width) and the two-layer stratified Poiseuille solution.

Expected values come from the closed forms written out in the tests (plane Poiseuille flow) and,
for the two-layer solution, from an independent finite-volume solution of mu(y) u'' = -G.
"""

import numpy as np
import pytest
from scipy.linalg import solve_banded

from solvers.hydraulics.vpn.channel_flow import (cubic_law_mass_flow, two_layer_conductances, two_layer_mass_flow,
                                                 two_layer_shear_zero)

MU_WATER, MU_AIR = 1.0016e-3, 1.82e-5


def test_cubic_law_value():
    # eq. 1 by hand: 1000 kg/m^3 * (1e-4 m)^3 / (12 * 1e-3 Pa s) * (1e4 Pa / 1e-2 m) * 2e-3 m width
    expected = 1000.0 * 1e-12 / 12e-3 * 1e6 * 2e-3
    got = cubic_law_mass_flow(1000.0, 1e-4, 2e-3, 1e-2, 1e-3, 1e4)
    assert got == pytest.approx(expected, rel=1e-15)  # same arithmetic, round-off only


@pytest.mark.parametrize("m", [1e-3, 1.0, MU_WATER / MU_AIR, 1e3])
def test_two_layer_single_phase_limits(m):
    h, b, L, dp = 1e-4, 1e-3, 1e-2, 1e3
    mu_q, mu_p = m * MU_AIR, MU_AIR
    cubic_q = 1000.0 * h**3 * b / (12 * mu_q * L) * dp
    cubic_p = 1.2 * h**3 * b / (12 * mu_p * L) * dp
    Mq, Mp, lo, up = two_layer_mass_flow(1000.0, 1.2, h, b, L, 1.0, mu_q, mu_p, dp)
    assert Mq == pytest.approx(cubic_q, rel=1e-14) and Mp == 0.0  # s = 1: all liquid, 1/4 - 1/6 = 1/12 to round-off
    Mq, Mp, lo, up = two_layer_mass_flow(1000.0, 1.2, h, b, L, 0.0, mu_q, mu_p, dp)
    assert Mp == pytest.approx(cubic_p, rel=1e-14) and Mq == 0.0
    assert lo == pytest.approx(up, rel=1e-14)  # symmetric single-phase profile: equal wall shears


@pytest.mark.parametrize("s", [0.0, 0.1, 0.37, 0.5, 0.9, 1.0])
def test_two_layer_equal_viscosity_is_single_phase(s):
    # m = 1: one parabola u = G y (h - y) / (2 mu); the liquid carries int_0^{sh} u dy = G h^3 (s^2/4 - s^3/6) / mu
    h, b, L, mu = 2e-4, 1.0, 1.0, 1e-3
    kq, kp, eta = two_layer_conductances(h, b, L, s, mu, mu)
    assert eta == pytest.approx(0.5, abs=1e-15)
    assert kq + kp == pytest.approx(h**3 / (12 * mu), rel=1e-13)  # round-off of the 1/4 - 1/6 sums
    assert kq == pytest.approx(h**3 * (s**2 / 4 - s**3 / 6) / mu, rel=1e-13, abs=1e-30)


def _finite_volume_two_layer(s, mu_q, mu_p, h=1.0, G=1.0, n=4000):
    """Solve mu(y) u'' = -G, u(0) = u(h) = 0 on n cells with the interface on a cell face; returns Q_q, Q_p, tau(0), tau(h)."""
    dy = h / n
    mu = np.where((np.arange(n) + 0.5) * dy < s * h, mu_q, mu_p)
    face_mu = np.empty(n + 1)
    face_mu[1:-1] = 2 * mu[1:] * mu[:-1] / (mu[1:] + mu[:-1])
    face_mu[0], face_mu[-1] = mu[0], mu[-1]
    dist = np.full(n + 1, dy)
    dist[0] = dist[-1] = dy / 2
    t = face_mu / dist
    bands = np.zeros((3, n))
    bands[0, 1:], bands[1], bands[2, :-1] = -t[1:-1], t[:-1] + t[1:], -t[1:-1]
    u = solve_banded((1, 1), bands, np.full(n, G * dy))
    liquid = (np.arange(n) + 0.5) * dy < s * h
    return u[liquid].sum() * dy, u[~liquid].sum() * dy, t[0] * u[0], t[-1] * u[-1]


@pytest.mark.parametrize("s", [0.25, 0.5, 0.8])
def test_two_layer_against_numerical_solution(s):
    # water under air (m ~ 55): the closed form vs an independent FV solution of the layered ODE
    kq, kp, eta = two_layer_conductances(1.0, 1.0, 1.0, s, MU_WATER, MU_AIR)
    Qq, Qp, tau0, tauh = _finite_volume_two_layer(s, MU_WATER, MU_AIR)
    assert kq == pytest.approx(Qq, rel=1e-5)  # second-order FV on 4000 cells: error ~ (1/4000)^2 relative, plus midpoint sums
    assert kp == pytest.approx(Qp, rel=1e-5)
    _, _, lo, up = two_layer_mass_flow(1.0, 1.0, 1.0, 1.0, 1.0, s, MU_WATER, MU_AIR, 1.0)
    assert lo == pytest.approx(tau0, rel=1e-3)  # the wall shear from a half-cell gradient is first order
    assert up == pytest.approx(tauh, rel=1e-3)
    assert lo + up == pytest.approx(1.0, rel=1e-14)  # force balance: total wall shear = G h


def test_two_layer_velocity_continuous_at_interface():
    s, h, G = 0.3, 1.0, 1.0
    m = MU_WATER / MU_AIR
    y0 = two_layer_shear_zero(s, m) * h
    a = s * h
    u_liquid = G / MU_WATER * (y0 * a - a * a / 2)
    z = h - a
    u_gas = G / MU_AIR * ((h - y0) * z - z * z / 2)
    assert u_liquid == pytest.approx(u_gas, rel=1e-13)  # continuity imposed by the derivation


def test_two_layer_conductances_nonnegative_and_zero_aperture():
    s = np.linspace(0, 1, 101)[:, None]
    m = np.logspace(-3, 3, 13)[None, :]
    kq, kp, eta = two_layer_conductances(1e-4, 1e-3, 1e-2, s, m * 1e-5, 1e-5)
    assert np.all(kq >= 0) and np.all(kp >= 0) and np.all((eta >= 0) & (eta <= 1))
    Mq, Mp, lo, up = two_layer_mass_flow(1000.0, 1.0, 0.0, 1e-3, 1e-2, s, 1e-3, 1e-5, 1e5)
    assert np.all(Mq == 0) and np.all(Mp == 0) and np.all(np.isfinite(lo)) and np.all(lo == 0)


def test_compiled_two_phase_rates_equal_the_array_formulas():
    """network.two_phase_rates (one compiled pass) against the same fluxes assembled from
    two_layer_conductances with numpy: upwind conductance times density times pressure drop."""
    from solvers.hydraulics.vpn.network import net_outflow, two_phase_rates

    rng = np.random.default_rng(5)
    n, c, g = 50, 200, 10
    i, j = rng.integers(0, n, c), rng.integers(0, n, c)
    h, b, L = rng.uniform(1e-5, 1e-4, c), rng.uniform(1e-4, 1e-3, c), rng.uniform(1e-4, 1e-3, c)
    P, a = rng.uniform(1e5, 1e6, n), rng.uniform(0.0, 1.0, n)
    a[:3] = [0.0, 1.0, 0.5]
    rq, rp = rng.uniform(990, 1010, n), rng.uniform(1, 10, n)
    mq, mp = rng.uniform(8e-4, 1.2e-3, n), rng.uniform(1.7e-5, 1.9e-5, n)
    hv = rng.integers(0, n, g)
    held = (hv, rng.uniform(1e-5, 1e-4, g), rng.uniform(1e-4, 1e-3, g), rng.uniform(1e-4, 1e-3, g),
            rng.uniform(1e5, 1e6, g), rng.uniform(0, 1, g), np.full(g, 1000.0), np.full(g, 2.0),
            np.full(g, 1e-3), np.full(g, 1.8e-5))
    fq, fp, oq, op, s = two_phase_rates(i, j, h, b, L, P, a, rq, rp, mq, mp, held)

    kq_i, kp_i, _ = two_layer_conductances(h, b, L, a[i], mq[i], mp[i])
    kq_j, kp_j, _ = two_layer_conductances(h, b, L, a[j], mq[j], mp[j])
    dp = P[i] - P[j]
    up = dp >= 0
    _, hh, hb, hL, hP, ha, hrq, hrp, hmq, hmp = held
    bq_i, bp_i, _ = two_layer_conductances(hh, hb, hL, a[hv], mq[hv], mp[hv])
    bq_r, bp_r, _ = two_layer_conductances(hh, hb, hL, ha, hmq, hmp)
    dpb = P[hv] - hP
    for flux, out, r, k_i, k_j, kb_i, kb_r, hr in ((fq, oq, rq, kq_i, kq_j, bq_i, bq_r, hrq),
                                                   (fp, op, rp, kp_i, kp_j, bp_i, bp_r, hrp)):
        expected = np.where(up, r[i] * k_i, r[j] * k_j) * dp
        bflux = np.where(dpb >= 0, r[hv] * kb_i, hr * kb_r) * dpb
        scale = np.abs(expected).max()
        # the same formulas in the same order; the net sums are accumulated in another order
        np.testing.assert_allclose(flux, expected, rtol=1e-13, atol=1e-15 * scale)
        np.testing.assert_allclose(out, net_outflow(n, i, j, expected, hv, bflux), rtol=1e-12, atol=1e-13 * scale)
    s_expected = (np.bincount(i, np.maximum(rq[i] * kq_i, rq[j] * kq_j) / rq[i] + np.maximum(rp[i] * kp_i, rp[j] * kp_j) / rp[i], n)
                  + np.bincount(j, np.maximum(rq[i] * kq_i, rq[j] * kq_j) / rq[j] + np.maximum(rp[i] * kp_i, rp[j] * kp_j) / rp[j], n)
                  + np.bincount(hv, np.maximum(rq[hv] * bq_i, hrq * bq_r) / rq[hv] + np.maximum(rp[hv] * bp_i, hrp * bp_r) / rp[hv], n))
    np.testing.assert_allclose(s, s_expected, rtol=1e-12)
