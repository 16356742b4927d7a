"""split_two_phase: recovers (P, liquid fraction) from masses built from them; rejects bad input.

Expected values come from construction: pick P, alpha, T, V; masses
m_q = alpha V rho_q(P, T), m_p = (1 − alpha) V rho_p(P, T) from the same models.
"""

import numpy as np
import pytest

from solvers.fluids import fluid_model, split_two_phase


@pytest.fixture(scope="module")
def water_air():
    return fluid_model("peng_robinson", "water"), fluid_model("peng_robinson", "air")


def masses_from(liquid, gas, P, alpha, V, T):
    """(m_q, m_p) [kg] of pores at pressure P with liquid fraction alpha (construction)."""
    return alpha * V * liquid.density(P, T), (1.0 - alpha) * V * gas.density(P, T)


def assert_recovered(liquid, gas, P, alpha, V, T):
    m_q, m_p = masses_from(liquid, gas, P, alpha, V, T)
    P_out, alpha_out, rho_q, rho_p = split_two_phase(liquid, gas, m_q, m_p, V, T)
    # measured <= 7.3e-11 (alpha -> 1 at 0.1 MPa: P is fixed by the liquid, dlnV/dlnP = P/K)
    np.testing.assert_allclose(P_out, P, rtol=1e-9)
    np.testing.assert_allclose(alpha_out, alpha, rtol=1e-9, atol=0.0)
    two_phase = (alpha > 0) & (alpha < 1)
    # the gas fraction, also where it is 1e-12: from m_p / (V rho_p), measured <= 7.3e-11
    np.testing.assert_allclose((m_p / (V * rho_p))[two_phase], (1.0 - alpha)[two_phase],
                               rtol=1e-9)
    np.testing.assert_allclose(rho_q, liquid.density(P_out, T), rtol=1e-14)
    np.testing.assert_allclose(rho_p, gas.density(P_out, T), rtol=1e-14)


@pytest.mark.parametrize("P", [1e5, 1e6, 1e7, 7e7, 2e8])
@pytest.mark.parametrize("alpha", [1e-12, 1e-6, 0.2, 0.5, 0.8, 1 - 1e-6, 1 - 1e-12, 0.0, 1.0])
@pytest.mark.parametrize("T", [275.0, 330.0, 370.0])
def test_split_recovers_pressure_and_fraction(water_air, P, alpha, T):
    """Expected: construction (module docstring), PR water + PR air, up to 200 MPa
    (supercritical air), liquid fractions 0, 1e-12 … 1 − 1e-12, 1."""
    liquid, gas = water_air
    assert_recovered(liquid, gas, np.array([P]), np.array([alpha]), np.array([3e-10]),
                     np.array([T]))


def test_split_batch_all_pores_at_once(water_air):
    """Expected: construction; 20 000 random pores, mixed single- and two-phase, in one call."""
    liquid, gas = water_air
    rng = np.random.default_rng(3)
    n = 20_000
    P = 10.0 ** rng.uniform(5.0, np.log10(7e7), n)
    T = rng.uniform(273.16, 373.15, n)
    alpha = rng.uniform(0.0, 1.0, n)
    alpha[:4000] = 10.0 ** rng.uniform(-12, -1, 4000)
    alpha[4000:8000] = 1.0 - 10.0 ** rng.uniform(-12, -1, 4000)
    alpha[8000:8500] = 0.0
    alpha[8500:9000] = 1.0
    V = 10.0 ** rng.uniform(-15, -6, n)
    assert_recovered(liquid, gas, P, alpha, V, T)


@pytest.mark.parametrize("liquid_backend, gas_backend",
                         [("linear", "peng_robinson"), ("coolprop", "coolprop"),
                          ("peng_robinson", "linear")])
def test_split_with_other_backends(liquid_backend, gas_backend):
    """Expected: construction with the given backends (the split only uses the interface)."""
    liquid = fluid_model(liquid_backend, "water")
    gas = fluid_model(gas_backend, "air")
    P = np.array([1e5, 5e5, 3e6, 2e7, 7e7])
    alpha = np.array([1e-9, 0.3, 0.7, 1 - 1e-9, 0.5])
    T = np.array([290.0, 300.0, 310.0, 320.0, 330.0])
    assert_recovered(liquid, gas, P, alpha, np.full(5, 1e-9), T)


def test_split_keeps_shape_and_broadcasts(water_air):
    """Expected: construction; 2-D masses with scalar volume and temperature."""
    liquid, gas = water_air
    P = np.array([[1e5, 1e6], [1e7, 7e7]])
    alpha = np.array([[0.1, 0.9], [0.5, 1.0]])
    m_q, m_p = masses_from(liquid, gas, P, alpha, 1e-9, 300.0)
    P_out, alpha_out, rho_q, rho_p = split_two_phase(liquid, gas, m_q, m_p, 1e-9, 300.0)
    assert P_out.shape == alpha_out.shape == rho_q.shape == rho_p.shape == (2, 2)
    np.testing.assert_allclose(P_out, P, rtol=1e-9)


def test_single_phase_pores_are_closed_form(water_air):
    """Expected: construction; a pore with only liquid (only gas) has the pressure of that
    phase filling the pore, alpha exactly 1 (0)."""
    liquid, gas = water_air
    P, alpha, rho_q, rho_p = split_two_phase(liquid, gas, [1e-6, 0.0], [0.0, 1e-9],
                                             [1e-9, 1e-9], [300.0, 300.0])
    assert alpha.tolist() == [1.0, 0.0]
    assert P[0] == liquid.pressure(1000.0, 300.0)
    assert P[1] == gas.pressure(1.0, 300.0)
    assert rho_q[0] == pytest.approx(1000.0, rel=1e-15) and rho_p[1] == pytest.approx(1.0)


@pytest.mark.parametrize("name, args, index", [
    ("liquid_mass", ([1.0, -1e-12, 1.0], 1.0, 1.0, 300.0), 1),
    ("gas_mass", (1.0, [1.0, 1.0, np.nan], 1.0, 300.0), 2),
    ("volume", (1.0, 1.0, [1.0, 0.0], 300.0), 1),
    ("temperature", (1.0, 1.0, 1.0, [300.0, 300.0, 300.0, -5.0]), 3),
    ("no fluid", ([1.0, 0.0], [1.0, 0.0], 1.0, 300.0), 1),
    ("no finite pressure", ([1e-3, 1e-3], [0.0, 1e-3], 1e-6, 300.0), 1),  # beyond co-volume
])
def test_bad_input_raises_naming_input_and_pore(water_air, name, args, index):
    """Expected: construction; one ValueError naming the input and the first bad pore
    (1 kg/m^3 of air on top of 1000 kg/m^3 of water in one pore exceeds both co-volumes)."""
    liquid, gas = water_air
    with pytest.raises(ValueError, match=rf"{name}.*pore {index}|pore {index}.*{name}"):
        split_two_phase(liquid, gas, *args)


def test_non_convergence_names_the_pore(water_air):
    """Expected: construction; with one iteration allowed the two-phase pore (flat index 2)
    cannot converge and the RuntimeError says which pore it is."""
    liquid, gas = water_air
    with pytest.raises(RuntimeError, match="first pore 2"):
        split_two_phase(liquid, gas, [1e-6, 0.0, 5e-7], [0.0, 1e-9, 1e-9], 1e-9, 300.0,
                        max_iterations=1)


def test_liquid_branch_below_saturation_pressure(water_air):
    """Expected: construction with PR water on its liquid root at 1–5 kPa (below PR's
    saturation pressure, 3.0 kPa at 300 K): root='liquid' recovers the state, the default
    stable root cannot (its density jumps to vapour) and says so."""
    _, gas = water_air
    liquid = fluid_model("peng_robinson", "water", root="liquid")
    P = np.array([1e3, 2e3, 5e3])
    alpha = np.array([0.01, 0.5, 0.9])
    assert_recovered(liquid, gas, P, alpha, np.full(3, 1e-9), np.full(3, 300.0))
    m_q, m_p = masses_from(liquid, gas, P, alpha, 1e-9, 300.0)
    with pytest.raises(ValueError, match="pore 0.*root='liquid'"):
        split_two_phase(fluid_model("peng_robinson", "water"), gas, m_q, m_p, 1e-9, 300.0)


def test_warm_start_gives_the_same_answer(water_air):
    """Starting from nearby (or far-off) pressures changes nothing but the iteration count:
    the answer is the construction's (P, alpha) to the same tolerance as a cold start."""
    liquid, gas = water_air
    rng = np.random.default_rng(7)
    P = 10 ** rng.uniform(5, 7.8, 500)  # 0.1-63 MPa
    alpha = rng.uniform(1e-6, 1 - 1e-6, 500)
    V, T = np.full(500, 1e-9), np.full(500, 300.0)
    m_q, m_p = masses_from(liquid, gas, P, alpha, V, T)
    cold = split_two_phase(liquid, gas, m_q, m_p, V, T)
    for guess in (P * (1 + 1e-3), P * 50.0):
        warm = split_two_phase(liquid, gas, m_q, m_p, V, T, pressure_guess=guess)
        np.testing.assert_allclose(warm[0], cold[0], rtol=1e-10)  # both converge to rtol 1e-13 in ln P
        np.testing.assert_allclose(warm[1], cold[1], rtol=1e-8, atol=1e-12)


def test_compiled_peng_robinson_iteration_agrees_with_the_vectorised_one(monkeypatch):
    """Two Peng–Robinson phases take a compiled pore-by-pore iteration; the generic vectorised
    loop (used for the other backends) must give the same split, from cold and warm starts."""
    import solvers.fluids.two_phase as two_phase

    liquid, gas = fluid_model("peng_robinson", "water", root="liquid"), fluid_model("peng_robinson", "air")
    rng = np.random.default_rng(3)
    n = 2000
    P = np.exp(rng.uniform(np.log(1e4), np.log(2e8), n))
    alpha = rng.uniform(0.0, 1.0, n)
    alpha[:4] = [1e-12, 1 - 1e-12, 1e-6, 0.5]
    V, T = rng.uniform(1e-12, 1e-9, n), rng.uniform(275.0, 400.0, n)
    m_q, m_p = masses_from(liquid, gas, P, alpha, V, T)
    for guess in (None, P * (1 + 1e-4)):
        compiled = split_two_phase(liquid, gas, m_q, m_p, V, T, pressure_guess=guess)
        with monkeypatch.context() as m:
            m.setattr(two_phase, "_both_peng_robinson", lambda *models: False)
            vectorised = split_two_phase(liquid, gas, m_q, m_p, V, T, pressure_guess=guess)
        # both converge to rtol 1e-13 in ln P; where the liquid fills the pore P is set by its
        # stiffness (dlnV/dlnP = P/K), so P agrees to ~1e-11 (measured 1.7e-11), alpha to 1e-13
        np.testing.assert_allclose(compiled[0], vectorised[0], rtol=1e-10)
        np.testing.assert_allclose(compiled[1], vectorised[1], rtol=1e-10, atol=1e-12)
        np.testing.assert_allclose(compiled[0], P, rtol=1e-9)  # and the construction's pressure
