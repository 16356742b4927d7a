"""Peng–Robinson + Péneloux: against thermo's PR, IAPWS-95 / Lemmon air (CoolProp), itself."""

import numpy as np
import pytest

from solvers.fluids import fluid_model
from solvers.fluids.peng_robinson import (PENG_ROBINSON_CONSTANTS, peneloux_shift_pr_form,
                                          peneloux_shift_srk_form,
                                          peng_robinson_compressibility)


def state_grid(T_low, T_high, n_T, P_low, P_high, n_P):
    """Flattened (P [Pa], T [K]) grid, P log-spaced."""
    T, P = np.meshgrid(np.linspace(T_low, T_high, n_T), np.geomspace(P_low, P_high, n_P))
    return P.ravel(), T.ravel()


def relative_error(value, reference):
    return value / reference - 1.0


@pytest.fixture(scope="module")
def coolprop():
    return {fluid: fluid_model("coolprop", fluid) for fluid in ("water", "air")}


@pytest.fixture(scope="module")
def water_liquid_grid(coolprop):
    """IAPWS-95 (CoolProp HEOS) liquid water at 273.16–373.15 K, 0.1–70 MPa."""
    P, T = state_grid(273.16, 373.15, 51, 1e5, 7e7, 31)
    rho = coolprop["water"].density(P, T)
    liquid = rho > 500.0          # drops 373.15 K, 0.1 MPa: vapour in IAPWS-95 (Psat 0.1014 MPa)
    return P[liquid], T[liquid], rho[liquid]


@pytest.mark.parametrize("fluid", ["water", "air"])
def test_unshifted_density_equals_thermo_pr(fluid):
    """Expected: thermo.eos.PR (V of its more_stable_phase), same Tc, Pc, omega; random states
    through liquid, vapour, three-root and supercritical regions (0.4–3 Tc, 0.1 kPa–1 GPa)
    and around the critical point (0.95–1.05 Tc, 0.8–1.2 Pc)."""
    from thermo.eos import PR

    c = PENG_ROBINSON_CONSTANTS[fluid]
    rng = np.random.default_rng(7)
    T = c.critical_temperature * np.r_[rng.uniform(0.4, 3.0, 150), rng.uniform(0.95, 1.05, 50)]
    P = np.r_[10.0 ** rng.uniform(2.0, 9.0, 150), c.critical_pressure * rng.uniform(0.8, 1.2, 50)]
    model = fluid_model("peng_robinson", fluid, peneloux="none")
    expected = []
    for p, t in zip(P, T):
        eos = PR(Tc=c.critical_temperature, Pc=c.critical_pressure, omega=c.acentric_factor,
                 T=t, P=p)
        phase = eos.more_stable_phase if eos.phase == "l/g" else eos.phase
        expected.append(c.molar_mass / (eos.V_l if phase == "l" else eos.V_g))
    # measured 1.6e-15 away from Tc, 1.5e-13 next to it (6000 states); 1e-8 is the brief's bound
    np.testing.assert_allclose(model.density(P, T), expected, rtol=1e-8)


def test_water_density_vs_iapws95_full_range(water_liquid_grid):
    """Expected: IAPWS-95 via CoolProp over 273.16–373.15 K, 0.1–70 MPa (liquid states)."""
    P, T, reference = water_liquid_grid
    error = relative_error(fluid_model("peng_robinson", "water").density(P, T), reference)
    # measured −2.88 % (373 K, 70 MPa) … +2.87 % (273 K, 0.1 MPa); PR+shift is a 3 % model
    assert -0.030 < error.min() and error.max() < 0.030


def test_water_density_vs_iapws95_paper_range(coolprop):
    """Expected: IAPWS-95 via CoolProp at 293.15–323.15 K, 0.1–10 MPa, the paper's §3 states;
    the paper says the corrected PR overestimates by less than 1.3 %."""
    P, T = state_grid(293.15, 323.15, 31, 1e5, 1e7, 21)
    error = relative_error(fluid_model("peng_robinson", "water").density(P, T),
                           coolprop["water"].density(P, T))
    # measured −0.14 % … +1.54 % (max at 293.15 K, 0.1 MPa; 1.27 % from 298.15 K): the SRK form
    assert -0.002 < error.min() and error.max() < 0.016
    warm = T >= 298.15
    assert error[warm].max() < 0.013            # measured 1.27 %: the paper's "< 1.3 %"


def test_pr_form_shift_underestimates_water(coolprop):
    """Expected: IAPWS-95 via CoolProp; documents why the PR-form shift is not the default."""
    P, T = state_grid(293.15, 323.15, 7, 1e5, 1e7, 5)
    error = relative_error(fluid_model("peng_robinson", "water", peneloux="pr").density(P, T),
                           coolprop["water"].density(P, T))
    assert error.max() < -0.14                  # measured −16.1 % … −15.0 %


def test_air_density_vs_lemmon(coolprop):
    """Expected: Lemmon et al. (2000) pseudo-pure air via CoolProp, 250–400 K, 0.1–70 MPa."""
    P, T = state_grid(250.0, 400.0, 31, 1e5, 7e7, 31)
    error = relative_error(fluid_model("peng_robinson", "air").density(P, T),
                           coolprop["air"].density(P, T))
    # measured −0.76 % … +2.34 % (max at 250 K, 70 MPa) with the PR-form shift (the default)
    assert -0.010 < error.min() and error.max() < 0.025
    low = P <= 1e7
    assert np.abs(error[low]).max() < 0.005     # measured 0.45 % up to 10 MPa


@pytest.mark.parametrize("fluid", ["water", "air"])
def test_pressure_density_round_trip(fluid):
    """Expected: construction, pressure(density(P, T), T) = P over 250–900 K, 0.1–70 MPa."""
    P, T = state_grid(250.0, 900.0, 66, 1e5, 7e7, 60)
    model = fluid_model("peng_robinson", fluid)
    # measured 4.0e-11 (7e-11 over 1e6 random states): liquid water at 0.1 MPa, K/P ~ 8e4
    # amplifies the round-off of rho and the cancellation in P(rho)
    np.testing.assert_allclose(model.pressure(model.density(P, T), T), P, rtol=1e-10)


@pytest.mark.parametrize("fluid", ["water", "air"])
def test_dpressure_ddensity_matches_finite_difference(fluid):
    """Expected: central difference of pressure(rho, T) in rho (construction)."""
    P, T = state_grid(280.0, 800.0, 9, 1e5, 7e7, 9)
    model = fluid_model("peng_robinson", fluid)
    rho = model.density(P, T)
    h = 1e-6 * rho
    numeric = (model.pressure(rho + h, T) - model.pressure(rho - h, T)) / (2.0 * h)
    # central difference: truncation ~ h^2, cancellation ~ eps P / h; measured 6e-10
    np.testing.assert_allclose(model.dpressure_ddensity(rho, T), numeric, rtol=1e-6)


@pytest.mark.parametrize("fluid", ["water", "air"])
def test_supercritical_states_finite_and_monotone(fluid):
    """Expected: construction: T from Tc to 3 Tc, P up to 1 GPa give finite, positive densities
    increasing with P (one stable branch above the critical point)."""
    c = PENG_ROBINSON_CONSTANTS[fluid]
    T = np.linspace(1.0001, 3.0, 40) * c.critical_temperature
    P = np.geomspace(1e5, 1e9, 200)[:, None]
    rho = fluid_model("peng_robinson", fluid).density(P, T)
    assert np.isfinite(rho).all() and (rho > 0).all()
    assert (np.diff(rho, axis=0) > 0).all()


def test_root_choice_switches_at_pr_saturation_pressure():
    """Expected: thermo's PR saturation pressure Psat(T); just above it the stable root is the
    liquid, just below it the vapour (the Gibbs-energy choice)."""
    from thermo.eos import PR

    c = PENG_ROBINSON_CONSTANTS["water"]
    model = fluid_model("peng_robinson", "water")
    for T in (300.0, 400.0, 550.0):
        eos = PR(Tc=c.critical_temperature, Pc=c.critical_pressure, omega=c.acentric_factor,
                 T=T, P=1e5)
        p_sat = eos.Psat(T)
        above, below = model.density(np.array([p_sat * 1.001, p_sat * 0.999]), T)
        assert above > 300.0 > below


def test_liquid_and_vapour_roots_on_request():
    """Expected: construction: at 300 K, 1 kPa (below Psat) root='liquid' stays on the liquid
    branch near the 0.1 MPa liquid density, root='vapour' is the ideal-gas-like one."""
    liquid = fluid_model("peng_robinson", "water", root="liquid").density(1e3, 300.0)
    vapour = fluid_model("peng_robinson", "water", root="vapour").density(1e3, 300.0)
    reference = fluid_model("peng_robinson", "water").density(1e5, 300.0)
    assert abs(liquid / reference - 1.0) < 1e-4
    assert abs(vapour / (1e3 * 0.018015268 / (8.314462618 * 300.0)) - 1.0) < 1e-3


def test_compressibility_three_roots_is_a_root():
    """Expected: construction: every returned Z solves the PR cubic."""
    A = np.array([0.5, 2.0, 10.0, 0.01])
    B = np.array([0.05, 0.1, 0.02, 0.001])
    for root in ("stable", "liquid", "vapour"):
        Z = peng_robinson_compressibility(A, B, root)
        residual = Z**3 - (1 - B) * Z**2 + (A - 3 * B**2 - 2 * B) * Z - (A * B - B**2 - B**3)
        np.testing.assert_allclose(residual, 0.0, atol=1e-15)


def test_constants_overridable_and_shift_formulas():
    """Expected: the Péneloux formulas by hand; volume_shift=0 equals peneloux='none'."""
    Tc, Pc, omega = 647.096, 22.064e6, 0.3443
    z_ra = 0.29056 - 0.08775 * omega
    R = 8.31446261815324
    assert peneloux_shift_srk_form(Tc, Pc, omega) == pytest.approx(
        0.40768 * (0.29441 - z_ra) * R * Tc / Pc, rel=1e-14)
    assert peneloux_shift_pr_form(Tc, Pc, omega) == pytest.approx(
        0.50033 * (0.25969 - z_ra) * R * Tc / Pc, rel=1e-14)
    P, T = np.array([1e5, 1e7]), np.array([300.0, 350.0])
    np.testing.assert_array_equal(
        fluid_model("peng_robinson", "water", volume_shift=0.0).density(P, T),
        fluid_model("peng_robinson", "water", peneloux="none").density(P, T))
    heavier = fluid_model("peng_robinson", "water", molar_mass=2 * 0.018015268)
    np.testing.assert_allclose(heavier.density(P, T),
                               2 * fluid_model("peng_robinson", "water").density(P, T),
                               rtol=1e-14)       # rho = M / (v_e − c), v_e independent of M
