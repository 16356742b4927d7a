"""Newton's predicted start of the implicit two-phase network (solvers/hydraulics/vpn/
implicit_two_phase_predictor.py) on the heat bar's packing mesh with the paper's §4 pore state.

Specimen and mesh of scenarios/heat_diffusion_bar.toml (7,234 pores), 80% water and 20% air (PR +
Péneloux water, PR air) at 0.1 MPa, closed; the ends cooled by a prescribed cell.temperature (faster
than the benchmark's 40 K in 17 s, so that the pressure differences that cost Newton its second
iteration build within a short test). Expected: with the predictor fewer Newton iterations at
millisecond steps; the same answer to the Newton tolerance (two iterates whose mass residuals are
both below tol of the pore's mass differ by at most 2 tol of the mass, i.e. by 2 tol rho c^2 in
pressure for the stiffer phase, the liquid: bulk modulus ~7 GPa for PR + Péneloux water); each
phase's mass conserved per step (flux form); a restart from a saved state mid-run bit-identical.
"""


import numpy as np
import pytest

from tests.solvers.hydraulics.cooled_heat_bar import STEPS, TOL, advance, cooled_network


def _network(mesh, predictor):
    comp, fields = cooled_network(mesh)
    comp.use_predictor = predictor
    # the predictor's own effect, on the plain pressure-system update (the linearisation on the new
    # upwind sides, which removes the second iteration with the predictor, is
    # test_implicit_two_phase_pieces.py's)
    comp.piece_passes = 0
    return comp, fields


@pytest.fixture(scope="module")
def runs(heat_bar_mesh):
    out = {}
    for predictor in (False, True):
        comp, fields = _network(heat_bar_mesh, predictor)
        iterations, drift = advance(comp, fields, heat_bar_mesh, STEPS)
        out[predictor] = (comp, iterations, drift)
    return out


def test_predictor_cuts_newton_iterations(runs):
    without, with_ = runs[False][1], runs[True][1]
    # measured at this cooling: from the old state the later steps take 3 iterations, from the
    # predictor mostly 2 (mean 2.15 over the second half); a margin of 0.35 iterations for load-free
    # but path-dependent counts
    assert without[STEPS // 2:].mean() > 2.5
    assert with_[STEPS // 2:].mean() <= without[STEPS // 2:].mean() - 0.5
    assert runs[True][0].predictor_fallbacks == 0


def test_predictor_keeps_the_answer_and_the_masses(runs, heat_bar_mesh):
    a, b = runs[False][0], runs[True][0]
    rho = a.liquid_density
    bulk = rho * a.liquid.dpressure_ddensity(rho, a.temperature)  # rho c^2 of the liquid [Pa]
    # both ends are Newton-converged: masses within 2 TOL of each other, pressures within 2 TOL rho c^2
    assert np.max(np.abs(a.pressure - b.pressure)) <= 2.0 * TOL * float(np.max(bulk))
    dp = np.abs(a.pressure - b.pressure)
    print(f"largest pressure difference {dp.max():.3g} Pa, bound {2.0 * TOL * float(np.max(bulk)):.3g} Pa")
    # the fraction: a gas-mass difference of 2 TOL of the pore's mass moves alpha by 2 TOL m / (V rho_p)
    gas_bound = 2.0 * TOL * (a.liquid_mass + a.gas_mass) / (a.volume * a.gas_density)
    assert np.all(np.abs(a.liquid_fraction - b.liquid_fraction) <= gas_bound)
    for comp, _, drift in (runs[False], runs[True]):
        assert drift <= 1e-12  # flux form: each phase's total to round-off (issue 11: 1e-12 per step)
        assert comp.clipped_mass == 0.0


def test_restart_mid_run_is_bit_identical(heat_bar_mesh):
    comp, fields = _network(heat_bar_mesh, True)
    advance(comp, fields, heat_bar_mesh, 20)
    saved = comp.save_state()
    assert saved["predictor_change"] is not None  # the predictor is part of the saved state
    first, _ = advance(comp, fields, heat_bar_mesh, 10)
    pressure, fraction = comp.pressure.copy(), comp.liquid_fraction.copy()
    comp.restore_state(saved)
    second, _ = advance(comp, fields, heat_bar_mesh, 10)
    assert np.array_equal(first, second)
    assert np.array_equal(pressure, comp.pressure) and np.array_equal(fraction, comp.liquid_fraction)
    # a fresh network restored from the saved state continues identically too
    other, other_fields = _network(heat_bar_mesh, True)
    other.restore_state(saved)
    third, _ = advance(other, other_fields, heat_bar_mesh, 10)
    assert np.array_equal(first, third) and np.array_equal(pressure, other.pressure)
