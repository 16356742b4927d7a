"""The factory, the CoolProp / thermo / linear backends and the transport properties."""

import numpy as np
import pytest

from solvers.fluids import BACKENDS, FluidModel, fluid_model
from solvers.fluids.model import DEFAULT_TRANSPORT, ConstantTransport

STATES_P = np.array([1e5, 1e6, 1e7, 7e7])
STATES_T = np.array([280.0, 300.0, 330.0, 370.0])


@pytest.mark.parametrize("backend", BACKENDS)
@pytest.mark.parametrize("fluid", ["water", "air"])
def test_every_backend_satisfies_the_interface(backend, fluid):
    """Expected: construction: the FluidModel protocol; array shapes follow broadcasting."""
    model = fluid_model(backend, fluid)
    assert isinstance(model, FluidModel)
    assert model.name == backend and model.fluid == fluid
    P = STATES_P.reshape(2, 2)
    rho = model.density(P, 300.0)
    assert rho.shape == (2, 2) and np.isfinite(rho).all()
    for method in (model.dynamic_viscosity, model.thermal_conductivity,
                   model.isobaric_heat_capacity):
        assert method(P, 300.0).shape == (2, 2)
    assert model.pressure(rho, 300.0).shape == (2, 2)
    assert model.dpressure_ddensity(rho, 300.0).shape == (2, 2)


def test_unknown_names_give_one_line_value_errors():
    """Expected: construction: the message names the allowed values."""
    with pytest.raises(ValueError, match="allowed: coolprop, linear, peng_robinson, thermo") as e:
        fluid_model("srk", "water")
    assert "\n" not in str(e.value)
    with pytest.raises(ValueError, match="allowed: water, air"):
        fluid_model("peng_robinson", "methane")
    with pytest.raises(ValueError, match="'linear'.*colour"):
        fluid_model("linear", "water", colour="blue")
    with pytest.raises(ValueError, match="tabular"):
        fluid_model("coolprop", "water", tabular="spline")
    with pytest.raises(ValueError, match="transport"):
        fluid_model("peng_robinson", "air", transport="sutherland")
    with pytest.raises(ValueError, match="root"):
        fluid_model("peng_robinson", "air", root="middle")


@pytest.mark.parametrize("fluid", ["water", "air"])
def test_coolprop_matches_propssi_and_round_trips(fluid):
    """Expected: CoolProp's PropsSI (IAPWS-95 / Lemmon 2000) point by point; construction for
    the round trip and the finite-difference derivative."""
    from CoolProp.CoolProp import PropsSI

    model = fluid_model("coolprop", fluid)
    name = {"water": "Water", "air": "Air"}[fluid]
    rho = model.density(STATES_P, STATES_T)
    expected = [PropsSI("Dmass", "P", p, "T", t, name) for p, t in zip(STATES_P, STATES_T)]
    np.testing.assert_allclose(rho, expected, rtol=1e-14)
    # measured 3.9e-10: liquid K/P ~ 2e4 amplifies the flash tolerance on rho
    np.testing.assert_allclose(model.pressure(rho, STATES_T), STATES_P, rtol=1e-8)
    h = 1e-6 * rho
    numeric = (model.pressure(rho + h, STATES_T) - model.pressure(rho - h, STATES_T)) / (2 * h)
    np.testing.assert_allclose(model.dpressure_ddensity(rho, STATES_T), numeric, rtol=1e-5)


def test_coolprop_invalid_state_is_nan():
    """Expected: CoolProp refuses water below its melting line (273.153 K at 0.1 MPa)."""
    rho = fluid_model("coolprop", "water").density([1e5, 1e5], [270.0, 300.0])
    assert np.isnan(rho[0]) and np.isfinite(rho[1])


@pytest.mark.slow
@pytest.mark.parametrize("tabular, bound", [("bicubic", 1e-5), ("ttse", 2e-4)])
@pytest.mark.parametrize("fluid", ["water", "air"])
def test_coolprop_tabular_close_to_heos(fluid, tabular, bound):
    """Expected: CoolProp HEOS; the tables interpolate it (slow: the first use builds them,
    ~10 s per fluid, then cached in ~/.CoolProp)."""
    P = np.geomspace(1e5, 7e7, 40)
    T = np.linspace(280.0, 370.0, 40)
    heos = fluid_model("coolprop", fluid).density(P, T)
    table = fluid_model("coolprop", fluid, tabular=tabular).density(P, T)
    # measured on this path: bicubic 2.2e-6 (water), 6.5e-7 (air); ttse 3.1e-5, 3.4e-5
    np.testing.assert_allclose(table, heos, rtol=bound)


@pytest.mark.slow
def test_coolprop_tabular_default_is_ttse_near_saturation():
    """Expected: CoolProp HEOS, subcooled water at 0.142 MPa, 370–373 K, where BICUBIC cells
    straddle the saturation curve (BICUBIC measured 2.9e-2 off here) and TTSE stays close."""
    model = fluid_model("coolprop", "water", tabular=True)
    assert model.tabular == "ttse"
    P = np.full(30, 1.42e5)
    T = np.linspace(370.0, 373.0, 30)
    heos = fluid_model("coolprop", "water").density(P, T)
    # measured 1.9e-7 here; TTSE max 3.0e-5 over 273–373 K, 0.1–70 MPa (bench_fluids.py)
    np.testing.assert_allclose(model.density(P, T), heos, rtol=1e-4)


@pytest.mark.parametrize("fluid", ["water", "air"])
def test_thermo_backend_equals_peng_robinson(fluid):
    """Expected: thermo.eos.PRTranslated with our constants and Péneloux shift (thermo solves
    the cubic its own way); density, pressure and dP/drho agree to round-off."""
    P, T = np.meshgrid(np.geomspace(1e4, 1e8, 8), np.linspace(260.0, 700.0, 6))
    P, T = P.ravel(), T.ravel()
    ours = fluid_model("peng_robinson", fluid)
    theirs = fluid_model("thermo", fluid)
    rho = ours.density(P, T)
    # measured 9e-16 (rho), 2.4e-11 (P, liquid cancellation), 2e-15 (dP/drho); brief: 1e-8
    np.testing.assert_allclose(theirs.density(P, T), rho, rtol=1e-8)
    np.testing.assert_allclose(theirs.pressure(rho, T), ours.pressure(rho, T), rtol=1e-8)
    np.testing.assert_allclose(theirs.dpressure_ddensity(rho, T),
                               ours.dpressure_ddensity(rho, T), rtol=1e-8)
    # the shift itself by hand (Péneloux et al. 1982 with the Rackett Z_RA = 0.29056 - 0.08775 omega of
    # Spencer & Danner; SRK-form coefficients for water, PR-form for air, as the module docstring says),
    # fed to thermo directly rather than through our constants' shift
    from thermo.eos import PRTranslated

    c = ours.constants
    z_ra = 0.29056 - 0.08775 * c.acentric_factor
    r_tc_pc = 8.31446261815324 * c.critical_temperature / c.critical_pressure  # [m^3/mol]
    shift = {"water": 0.40768 * (0.29441 - z_ra), "air": 0.50033 * (0.25969 - z_ra)}[fluid] * r_tc_pc
    liquid_like = P > 1e6  # one root in compressed states: no phase choice involved
    hand = []
    for p, t in zip(P[liquid_like], T[liquid_like]):
        eos = PRTranslated(Tc=c.critical_temperature, Pc=c.critical_pressure, omega=c.acentric_factor, c=shift, T=t, P=p)
        phase = eos.more_stable_phase if eos.phase == "l/g" else eos.phase
        hand.append(c.molar_mass / (eos.V_l if phase == "l" else eos.V_g))
    # thermo solves the cubic to round-off (measured 9e-16 above); 1e-8 as above, a wrong shift
    # coefficient moves liquid water's density by ~1e-2
    np.testing.assert_allclose(rho[liquid_like], hand, rtol=1e-8, atol=0)


def test_linear_model_formula_and_inverse():
    """Expected: the linear formula by hand; pressure is its exact inverse; dP/drho = K/rho0."""
    model = fluid_model("linear", "water", reference_density=1000.0, bulk_modulus=2e9,
                        thermal_expansion=2e-4, reference_pressure=1e5,
                        reference_temperature=290.0)
    rho = model.density(1e7 + 1e5, 300.0)
    assert rho == pytest.approx(1000.0 * (1 + 1e7 / 2e9 - 2e-4 * 10.0), rel=1e-15)
    assert model.pressure(rho, 300.0) == pytest.approx(1e7 + 1e5, rel=1e-12)
    assert model.dpressure_ddensity(rho, 300.0) == 2e9 / 1000.0


def test_linear_water_close_to_iapws95():
    """Expected: IAPWS-95 via CoolProp near the reference state (283–313 K, 0.1–20 MPa)."""
    P, T = np.meshgrid(np.geomspace(1e5, 2e7, 11), np.linspace(283.15, 313.15, 11))
    error = (fluid_model("linear", "water").density(P, T)
             / fluid_model("coolprop", "water").density(P, T) - 1.0)
    assert np.abs(error).max() < 0.003          # measured +0.25 % (313 K): curvature in T


def test_linear_air_is_linearised_ideal_gas():
    """Expected: the ideal gas rho = P M / (R T) at T0 (exact in P there)."""
    P = np.array([5e4, 1e5, 2e5])
    rho = fluid_model("linear", "air").density(P, 293.15)
    np.testing.assert_allclose(rho, 1.2046 * P / 101325.0, rtol=1e-14)


def test_constant_transport_defaults_and_coolprop_transport():
    """Expected: the defaults are CoolProp's transport values at 293.15 K, 0.101325 MPa
    (IAPWS 2008/2011, IAPWS-95; Lemmon & Jacobsen 2004), rounded to 3–4 digits."""
    for fluid in ("water", "air"):
        constant = fluid_model("peng_robinson", fluid)
        cool = fluid_model("peng_robinson", fluid, transport="coolprop")
        for method in ("dynamic_viscosity", "thermal_conductivity", "isobaric_heat_capacity"):
            fixed = getattr(constant, method)(101325.0, 293.15)
            varying = getattr(cool, method)(101325.0, 293.15)
            assert fixed == pytest.approx(varying, rel=2e-3)   # rounding only
    water = fluid_model("coolprop", "water", transport="coolprop")
    assert water.dynamic_viscosity(1e5, 323.15) < 0.6e-3      # IAPWS 2008: 0.547 mPa s
    custom = ConstantTransport(dynamic_viscosity=1e-3, thermal_conductivity=0.6,
                               isobaric_heat_capacity=4186.0)
    assert fluid_model("linear", "water", transport=custom).isobaric_heat_capacity(
        [1e5, 2e5], 300.0).tolist() == [4186.0, 4186.0]
    assert DEFAULT_TRANSPORT["air"].dynamic_viscosity == 1.82e-5
    with pytest.raises(ValueError, match="dynamic_viscosity"):
        ConstantTransport(dynamic_viscosity=-1.0, thermal_conductivity=0.6,
                          isobaric_heat_capacity=4186.0)
