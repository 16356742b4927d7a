"""The implicit two-phase VPN on the heat bar's packing mesh with the paper's §4 pore state.

Specimen and mesh of scenarios/heat_diffusion_bar.toml (608 spheres, porosity 0.10, 7,234 pores,
10,173 channels, gamma = 1: the explicit vpn's limit is ~3e-12 s there); 80% water, 20% air (PR +
Péneloux water, PR air), 0.1 MPa; cooled by a prescribed cell.temperature whose ends fall 40 K in
17 s (benchmarks/bench_vpn_two_phase.py). Expected values: exact conservation of each phase (flux
form), the bounds of the liquid fraction, the sign of the pressure change the EOS gives a
cooled two-phase pore (gas and liquid contract: the pressure falls, more where it is colder), and
backward Euler's first order in dt over the 17 s (slow test).
"""


import numpy as np
import pytest

from cosim.fields import FieldStore
from solvers.hydraulics import create_vpn_implicit

T0, COOLING, DURATION = 323.16, 40.0, 17.0


def cooled_temperature(mesh, t):
    """Ends 40 K colder after 17 s, the centre unchanged: T0 - 40 K (t / 17 s) (2 z / Lz - 1)^2 [K]."""
    z = (mesh.centroids[:, 2] - mesh.box[0][2]) / (mesh.box[1][2] - mesh.box[0][2])
    return T0 - COOLING * (t / DURATION) * (2.0 * z - 1.0) ** 2


def _network(mesh):
    comp = create_vpn_implicit({"initial_liquid_fraction": 0.8, "initial_pressure": 1e5, "initial_temperature": T0,
                                "read_temperature": True})
    fields = FieldStore(mesh.entity_sizes())
    fields.set_size("particle", int(mesh.cell_particle.max()) + 1)
    fields["cell.temperature"] = cooled_temperature(mesh, 0.0)
    comp.initialize(mesh, fields)
    return comp, fields


def _run(comp, fields, mesh, steps):
    """Lie steps (temperature received, then the step); per step: masses, fraction range, iterations."""
    t, record = comp.time, [comp.total_masses()]
    bounds, iterations = [], []
    for dt in steps:
        fields["cell.temperature"] = cooled_temperature(mesh, t + dt)
        comp.receive(fields)
        comp.step(dt)
        t += dt
        record.append(comp.total_masses())
        bounds.append((comp.liquid_fraction.min(), comp.liquid_fraction.max()))
        iterations.append(comp.last_newton_iterations)
    return record, bounds, iterations


@pytest.fixture(scope="module")
def cooled(heat_bar_mesh):
    comp, fields = _network(heat_bar_mesh)
    assert comp.mesh.n_vp > 7000 and comp.phases == "two_phase"
    return comp, fields, _run(comp, fields, heat_bar_mesh, [1e-3] * 3 + [1.0] * 2)


def test_steps_of_a_millisecond_and_a_second_converge(cooled):
    comp, _, (_, _, iterations) = cooled
    assert comp.time == pytest.approx(2.003, rel=1e-12)
    # measured 1 iteration at 1e-3 s and 3 at 1 s (pressure-system updates; the full Jacobian is
    # not needed); 10 leaves room for other packings without hiding a stalled Newton (limit 50)
    assert max(iterations) <= 10, iterations


def test_each_phase_is_conserved_every_step(cooled):
    _, _, (masses, _, _) = cooled
    for before, after in zip(masses, masses[1:]):
        for b, a in zip(before, after):
            assert abs(a - b) <= 1e-12 * b  # no faces open: flux-form update, round-off only


def test_liquid_fraction_stays_in_unit_interval(cooled):
    comp, _, (_, bounds, _) = cooled
    assert all(0.0 <= lo and hi <= 1.0 for lo, hi in bounds)
    assert comp.clipped_mass == 0.0


def test_cooled_ends_lose_pressure(cooled):
    comp, fields, _ = cooled
    mesh = comp.mesh
    comp.publish(fields)
    z = (mesh.centroids[mesh.fluid_cells, 2] - mesh.box[0][2]) / (mesh.box[1][2] - mesh.box[0][2])
    ends, centre = (z < 0.1) | (z > 0.9), np.abs(z - 0.5) < 0.1
    # 4.7 K colder at the ends after 2 s: the gas alone (20 %) drops P by ~1.5 %; the centre is not cooled
    assert np.mean(comp.pressure[ends]) < 0.99 * 1e5 < np.mean(comp.pressure[centre]) * 1.001
    assert np.all(np.isfinite(fields["channel.mass_flux"]))
    assert np.all(fields["boundary.mass_flux"] == 0.0)  # no faces open


def test_full_jacobian_updates_by_krylov_match_the_direct_lu(heat_bar_mesh, monkeypatch):
    # at 1 s steps the pressure-system update alone converges slowly on the heat bar, so Newton
    # takes full-Jacobian updates: by GMRES on the pressure-system preconditioner
    # (implicit_two_phase_newton._krylov_update), or, if that fails, by the Jacobian's SuperLU
    import solvers.hydraulics.vpn.implicit_two_phase_newton as newton

    states = {}
    for krylov in (True, False):
        if not krylov:
            monkeypatch.setattr(newton, "_KRYLOV_ITERATIONS", 0)  # GMRES gives up at once: the LU
        comp, fields = _network(heat_bar_mesh)
        _run(comp, fields, heat_bar_mesh, [1.0] * 2)
        states[krylov] = comp
    krylov, direct = states[True], states[False]
    assert krylov.krylov_solves > 0 and krylov.factorisations == 0
    assert direct.krylov_solves == 0 and direct.factorisations > 0
    # both stop at Newton's tolerance (1e-10 of each pore's mass); the pressures then differ by the
    # accepted residual over the pores' capacitances and the flux-form round-off (1e-5 to 1e-4
    # relative in liquid-rich pores at 1 s steps, implicit_two_phase's docstring): 2e-4 allows it
    # (measured 5.2e-5); the liquid fractions follow through the gas share (1 - alpha) V rho_p(P)
    # (measured 9.9e-6 relative)
    np.testing.assert_allclose(krylov.pressure, direct.pressure, rtol=2e-4)
    np.testing.assert_allclose(krylov.liquid_fraction, direct.liquid_fraction, rtol=1e-4)
    np.testing.assert_allclose(krylov.total_masses(), direct.total_masses(), rtol=1e-12)


@pytest.mark.slow
def test_seventeen_seconds_at_large_steps_match_small_steps(heat_bar_mesh):
    # the §4 cooling at 0.1 s and 1 s steps against 0.01 s
    results = {}
    for dt in (1.0, 0.1, 0.01):
        comp, fields = _network(heat_bar_mesh)
        masses, bounds, _ = _run(comp, fields, heat_bar_mesh, [dt] * round(DURATION / dt))
        results[dt] = comp.pressure.copy()
        assert all(abs(a - b) <= 1e-11 * b for a, b in zip(masses[0], masses[-1]))  # 1e-12 per step, 1700 steps
        assert all(0.0 <= lo and hi <= 1.0 for lo, hi in bounds)
    drop = 1e5 - results[0.01].min()
    assert drop > 0.05e5  # 40 K colder ends: the pressure falls by more than 5 %
    # With contact channels the network percolates (one part holds 99.97 % of the pore volume), so
    # the pressure differences the uneven cooling makes relax by flow along the whole bar, and the
    # 1 s step carries backward Euler's first-order time error (a smooth field, ~17 Pa over most
    # pores), far above the update's round-off (~1 Pa). Without them the 189 sealed parts followed
    # the temperature quasi-statically and only round-off was left. So: first order against 0.01 s,
    # e(dt) ~ C (dt - 0.01), i.e. e(1) / e(0.1) = 0.99 / 0.09 = 11 (measured 78.7 / 7.27 Pa = 10.8;
    # 8-14 allows the ~1 Pa round-off on e(0.1) and the O(dt^2) remainder, and rejects order 0 or 2)
    e1, e01 = (float(np.max(np.abs(results[dt] - results[0.01]))) for dt in (1.0, 0.1))
    assert 8.0 < e1 / e01 < 14.0, (e1, e01)
    # and small against the cooling's drop at 1 s steps: measured 0.36 % of 22 kPa (1 %: under 3x)
    assert e1 < 0.01 * drop
