"""The Peng–Robinson density from a nearby state's root (solvers/fluids/cubic_roots.py
``near_compressibility``, peng_robinson.py ``peng_robinson_density_near``, the split's
``density_guess``).

Expected values: the closed form (:func:`solvers.fluids.peng_robinson.peng_robinson_density`,
Cardano / trigonometric roots polished by two Newton steps), which picks the root by the same rule
(liquid: the smallest root above B; vapour: the largest; stable: the lowest Gibbs energy). Newton
from a guess converges to the same root to round-off, so the densities agree to a few ulps; where
the guess leads Newton to another root (or there is none, or the state is under tension) the closed
form is taken, so the value is the closed form's bit for bit.
"""

import numpy as np
import pytest

from solvers.fluids import fluid_model, split_two_phase
from solvers.fluids.cubic_roots import GAS_CONSTANT, compressibility, near_compressibility
from solvers.fluids.peng_robinson import peng_robinson_attraction_covolume

#: Newton's last step from the guess and the closed form's two polishing steps each end within a
#: few ulps of the root where it is well conditioned (the cubic's value is known to ~1 ulp of its
#: largest term); measured <= 5 for the liquid at 275-400 K
ULPS = 16


def _ulps(a, b):
    return np.max(np.abs(a - b) / np.spacing(np.abs(b)))


def _root_condition(model, P, T, rho):
    r"""The relative condition number of the PR root behind ``rho``: :math:`\kappa = (|Z|^3 +
    |c_2| Z^2 + |c_1| |Z| + |c_0|) / (|Z|\,|f'(Z)|)`, the cubic's round-off over its slope (large
    next to a double root, e.g. water's liquid near its PR spinodal at ~600 K)."""
    c = model.constants
    a, b = peng_robinson_attraction_covolume(T, c.critical_temperature, c.critical_pressure, c.acentric_factor)
    RT = GAS_CONSTANT * T
    A, B = a * P / RT**2, b * P / RT
    c2, c1, c0 = B - 1.0, A - 3 * B**2 - 2 * B, -(A * B - B**2 - B**3)
    Z = P * (c.molar_mass / rho + c.shift) / RT
    slope = (3 * Z + 2 * c2) * Z + c1
    return (np.abs(Z) ** 3 + np.abs(c2) * Z**2 + np.abs(c1 * Z) + np.abs(c0)) / np.abs(Z * slope)


@pytest.mark.parametrize("fluid, root", [("water", "liquid"), ("water", "stable"), ("air", "stable"),
                                         ("water", "vapour")])
def test_near_density_is_the_closed_form_to_round_off(fluid, root):
    model = fluid_model("peng_robinson", fluid, root=root)
    rng = np.random.default_rng(11)
    n = 4000
    P = 10.0 ** rng.uniform(3.0, 8.0, n)  # 1 kPa - 100 MPa: liquid, vapour and three-root states
    T = rng.uniform(275.0, 600.0, n)
    exact = model.density(P, T)
    # both roots carry the cubic's round-off, a few ulps times its condition number (the density
    # adds ~1: rho = M / (v - c)); measured: at most 20 ulps, next to a double root where kappa ~ 60
    bound = 8.0 * np.finfo(float).eps * (_root_condition(model, P, T, exact) + 1.0)
    # guesses of a nearby state (a step's change: 1e-4 in P, 0.01 K) and of a far one (x3 in P, 20 K)
    for dP, dT in ((1e-4, 0.01), (2.0, 20.0)):
        guess = model.density(P * (1.0 + dP * rng.standard_normal(n)).clip(0.1), T + dT)
        near = model.density_near(P, T, guess)
        assert np.all(np.abs(near / exact - 1.0) <= bound)
    liquid_range = T <= 400.0  # the pore network's liquid (273-373 K): a few ulps
    assert _ulps(model.density_near(P, T, exact)[liquid_range], exact[liquid_range]) <= ULPS


def test_a_guess_on_another_root_gives_the_chosen_root():
    """Water at 300 K and 1 kPa (below PR's saturation pressure, three real roots): the liquid root
    asked for from the vapour's density, the vapour root from the liquid's, the stable (vapour)
    root from the liquid's: each the closed form's choice, not the root Newton starts next to."""
    P, T = np.array([1e3]), np.array([300.0])
    liquid, vapour, stable = (fluid_model("peng_robinson", "water", root=r) for r in ("liquid", "vapour", "stable"))
    rho_l, rho_v = liquid.density(P, T), vapour.density(P, T)
    assert rho_l[0] > 900.0 and rho_v[0] < 0.1  # the two roots the guesses sit on
    assert _ulps(liquid.density_near(P, T, rho_v), rho_l) <= ULPS
    assert _ulps(vapour.density_near(P, T, rho_l), rho_v) <= ULPS
    assert _ulps(stable.density_near(P, T, rho_l), stable.density(P, T)) <= ULPS
    assert stable.density_near(P, T, rho_l)[0] < 0.1


def test_no_guess_or_tension_is_the_closed_form_bit_for_bit():
    water = fluid_model("peng_robinson", "water", root="liquid")
    P = np.array([1e5, 2e5, -5e6, -1e5, 3e5])  # two states under tension (B < 0)
    T = np.full(5, 320.0)
    guess = np.array([np.nan, 0.0, 990.0, 990.0, np.inf])
    np.testing.assert_array_equal(water.density_near(P, T, guess), water.density(P, T))


def test_near_compressibility_solves_the_cubic():
    """Construction: every Z returned solves Z^3 - (1 - B) Z^2 + (A - 3B^2 - 2B) Z - (AB - B^2 - B^3) = 0."""
    for a, b in ((0.5, 0.05), (2.0, 0.1), (10.0, 0.02), (0.01, 0.001)):
        for code in (0, 1, 2):
            z0 = compressibility(a, b, code)
            z = near_compressibility(a, b, code, z0 * (1.0 + 1e-3))
            assert abs(z - z0) <= 8 * np.spacing(z0)
            residual = z**3 - (1 - b) * z**2 + (a - 3 * b**2 - 2 * b) * z - (a * b - b**2 - b**3)
            assert abs(residual) <= 1e-15


def test_split_from_density_guesses_is_the_same_split():
    """split_two_phase with the densities of a nearby state (the last step's, after a temperature
    change) gives the split without them: both converge to rtol 1e-13 in ln P from the same start."""
    liquid, gas = fluid_model("peng_robinson", "water", root="liquid"), fluid_model("peng_robinson", "air")
    rng = np.random.default_rng(5)
    n = 3000
    P = 10.0 ** rng.uniform(4.5, 7.5, n)
    alpha = rng.uniform(1e-6, 1.0 - 1e-6, n)
    V, T = rng.uniform(1e-12, 1e-9, n), rng.uniform(280.0, 360.0, n)
    m_q, m_p = alpha * V * liquid.density(P, T), (1.0 - alpha) * V * gas.density(P, T)
    T_old = T + 0.05  # the last state: 50 mK warmer
    guesses = (liquid.density(P, T_old), gas.density(P, T_old))
    plain = split_two_phase(liquid, gas, m_q, m_p, V, T, pressure_guess=P * (1 + 1e-6))
    warm = split_two_phase(liquid, gas, m_q, m_p, V, T, pressure_guess=P * (1 + 1e-6), density_guess=guesses)
    # the same Newton path up to the roots' last bits: the same answer to well within its tolerance
    np.testing.assert_allclose(warm[0], plain[0], rtol=1e-12)
    np.testing.assert_allclose(warm[1], plain[1], rtol=1e-12, atol=1e-15)
    np.testing.assert_allclose(warm[2], liquid.density(warm[0], T), rtol=1e-14)
    np.testing.assert_allclose(warm[0], P, rtol=1e-9)  # and the construction's pressure
