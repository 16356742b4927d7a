"""Newton's linearisation on the new iterate's upwind sides (solvers/hydraulics/vpn/
implicit_two_phase_newton.py, ``TwoPhaseNewton._piece_update``) on the heat bar's packing mesh with
the paper's §4 pore state.

Specimen and mesh of scenarios/heat_diffusion_bar.toml (7,234 pores), 80% water and 20% air (PR +
Péneloux water, PR air) at 0.1 MPa, closed, the ends cooled 40 K in 0.5 s (34 times faster than
the §4 benchmark's 17 s, so that the near-equilibrium flow whose upwind sides flip under a Newton
update builds within a short test). Expected (measured): the update linearised on the sides it
predicts converges every millisecond step in one iteration once the predictor has a step to
extrapolate; the plain pressure-system update (``piece_passes = 0``, the code before this change)
takes two or three (mean 2.1 over the second half), because ~1/4 of the channels change sides in
the first update and leave a residual above the tolerance. Both runs are Newton-converged, so they
agree to the tolerance; each phase's mass is conserved per step (flux form).
"""

import numpy as np
import pytest

from tests.solvers.hydraulics.cooled_heat_bar import STEPS, TOL, advance, cooled_network


def _run(mesh, piece_passes):
    comp, fields = cooled_network(mesh)
    comp.piece_passes = piece_passes
    iterations, drift = advance(comp, fields, mesh, STEPS)
    return comp, iterations, drift


@pytest.fixture(scope="module")
def runs(heat_bar_mesh):
    return {passes: _run(heat_bar_mesh, passes) for passes in (0, 2)}


def test_new_upwind_sides_give_one_iteration_per_step(runs):
    plain, pieces = runs[0][1], runs[2][1]
    # measured: the plain update 2.12 over the second half (2 or 3 per step); with the sides it
    # predicts, 1 from the third step on (the first two have no extrapolation yet: 2)
    assert plain[STEPS // 2:].mean() >= 1.9
    assert np.all(pieces[10:] == 1)
    assert runs[2][0].piece_relinearisations > 0  # the sides did change under the updates
    assert runs[2][0].predictor_fallbacks == 0


def test_same_answer_and_masses(runs):
    a, b = runs[0][0], runs[2][0]
    rho = a.liquid_density
    bulk = rho * a.liquid.dpressure_ddensity(rho, a.temperature)  # rho c^2 of the liquid [Pa]
    # both Newton-converged: masses within 2 TOL of each other, so pressures within 2 TOL rho c^2
    assert np.max(np.abs(a.pressure - b.pressure)) <= 2.0 * TOL * float(np.max(bulk))
    # the fraction: a gas-mass difference of 2 TOL of the pore's mass moves alpha by 2 TOL m / (V rho_p)
    gas_bound = 2.0 * TOL * (a.liquid_mass + a.gas_mass) / (a.volume * a.gas_density)
    assert np.all(np.abs(a.liquid_fraction - b.liquid_fraction) <= gas_bound)
    for _, _, drift in runs.values():
        assert drift <= 1e-12  # flux form: each phase's total to round-off (issue 11: 1e-12 per step)
