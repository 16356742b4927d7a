"""The fully implicit two-phase VPN: Jacobian, conservation, bounds, agreement with the explicit
network, boundary fluxes, refusals and the exchange rules of the contract.

Expected values: central finite differences of the residual (the Jacobian); exact antisymmetry of
the channel fluxes (conservation, to round-off); the explicit ``hydraulics.vpn`` at a fiftieth of
its stability limit (both integrate the same network ODE, so backward Euler's error must fall as
dt^1); the mass balance of the pore network through its boundary faces.
"""

import numpy as np
import pytest

from cosim.component import StepFailed
from cosim.fields import FieldStore
from cosim.mesh import FLUID, SharedMesh
from solvers.hydraulics import create_vpn, create_vpn_implicit
from solvers.hydraulics.vpn.channel_flow import two_layer_conductances
from solvers.hydraulics.vpn.implicit import ImplicitPoreNetwork
from solvers.hydraulics.vpn.channels import network_channels
from solvers.hydraulics.vpn.implicit_two_phase import ImplicitTwoPhaseNetwork
from solvers.hydraulics.vpn.implicit_two_phase_algebra import jacobian, two_layer_conductance_slopes

BOX = [[0, 0, 0], [4e-3, 2e-3, 2e-3]]
BAR = [[0, 0, 0], [1e-2, 1e-3, 1e-3]]


def _component(mesh, **options):
    comp = create_vpn_implicit(dict({"phases": "two_phase"}, **options))
    fields = FieldStore(mesh.entity_sizes())
    comp.initialize(mesh, fields)
    return comp, fields


def _interleaved(comp):
    x = np.empty(2 * len(comp.volume))
    x[0::2], x[1::2] = comp.pressure, comp.liquid_fraction
    return x


def test_two_phase_settings_dispatch_to_the_two_phase_network():
    assert type(create_vpn_implicit({"initial_liquid_fraction": 0.8})) is ImplicitTwoPhaseNetwork
    assert type(create_vpn_implicit({})) is ImplicitPoreNetwork  # single phase: untouched path
    with pytest.raises(ValueError, match="phases = 'two_phase'"):
        ImplicitTwoPhaseNetwork(create_vpn_implicit({}).options, None, None, "liquid")


def test_layer_conductance_slopes_match_finite_differences():
    # d k / d s against central differences of channel_flow.two_layer_conductances (the formulas
    # the fluxes use); s away from 0 and 1 so that the stencil stays inside [0, 1]
    s = np.linspace(0.01, 0.99, 99)
    h, b, L, mu_q, mu_p = 1e-5, 2e-4, 1e-3, 1.0e-3, 1.8e-5
    _, _, dk_q, dk_p = two_layer_conductance_slopes(h, b, L, s, mu_q, mu_p)
    eps = 1e-6
    kq_hi, kp_hi, _ = two_layer_conductances(h, b, L, s + eps, mu_q, mu_p)
    kq_lo, kp_lo, _ = two_layer_conductances(h, b, L, s - eps, mu_q, mu_p)
    # central differences: truncation ~eps^2 k''' ~ 1e-12 relative, round-off ~1e-16/1e-6
    np.testing.assert_allclose(dk_q, (kq_hi - kq_lo) / (2 * eps), rtol=1e-7, atol=1e-9 * np.max(np.abs(dk_q)))
    np.testing.assert_allclose(dk_p, (kp_hi - kp_lo) / (2 * eps), rtol=1e-7, atol=1e-9 * np.max(np.abs(dk_p)))


def test_jacobian_matches_finite_differences_of_the_residual():
    # held pressure (inflow and outflow faces) and a mass-flow outflow: every term of the Jacobian
    mesh = SharedMesh.structured_box(BOX, (2, 1, 1), solid=False)
    comp, _ = _component(mesh, gamma=0.2, liquid={"backend": "linear", "fluid": "water"},
                         boundary={"xmin": {"kind": "pressure", "value": 4e5, "liquid_fraction": 0.3},
                                   "xmax": {"kind": "mass_flow", "value": -1e-9}})
    rng = np.random.default_rng(5)
    comp.impose(pressure=rng.uniform(1e5, 8e5, mesh.n_vp), liquid_fraction=rng.uniform(0.1, 0.9, mesh.n_vp))
    n, dt, V, T = mesh.n_vp, 1e-6, comp.volume, comp.temperature

    def residual_terms(y):
        st = comp._pore_state(y, V, T)
        out, _, _, _, pieces = comp._fluxes(st, T, jacobian=True)
        m = np.empty(2 * n)
        m[0::2], m[1::2] = st["m"]
        return m + dt * out, st, pieces

    y = _interleaved(comp)
    _, st, pieces = residual_terms(y)
    J = jacobian(dt, n, st["dm"], *pieces).toarray()
    J_fd = np.empty_like(J)
    for c in range(2 * n):
        step = 1e-7 * (abs(y[c]) if c % 2 == 0 else 1.0)
        e = np.zeros(2 * n)
        e[c] = step
        J_fd[:, c] = (residual_terms(y + e)[0] - residual_terms(y - e)[0]) / (2 * step)
    # the only term J leaves out is d mu / dP, zero for constant transport: agreement to the
    # differences' truncation and round-off, ~1e-8 of each column's largest entry
    scale = np.max(np.abs(J_fd), axis=0)
    assert np.max(np.abs(J - J_fd) / scale) < 1e-6
    # the compiled assembly on the fixed CSC pattern (the one Newton uses): the same entries, up
    # to the summation order of duplicates (1e-15 of each column's largest entry)
    J_pattern = jacobian(dt, n, st["dm"], *pieces, pattern=comp._jacobian_pattern()).toarray()
    assert np.max(np.abs(J_pattern - J) / scale) < 1e-15


@pytest.fixture(scope="module")
def closed_two_phase():
    """A closed 4x2x2 box (96 pores), random pressures 0.1-1 MPa and liquid fractions 0.05-0.95, with
    pores at exactly 0 and 1 and within 1e-12 of them; PR water + air; steps from 1e-9 to 1 s."""
    mesh = SharedMesh.structured_box(BOX, (4, 2, 2), solid=False)
    comp, _ = _component(mesh, gamma=0.2)
    rng = np.random.default_rng(3)
    alpha = rng.uniform(0.05, 0.95, mesh.n_vp)
    alpha[:4], alpha[4:8], alpha[8:10], alpha[10:12] = 0.0, 1.0, 1e-12, 1.0 - 1e-12
    comp.impose(pressure=rng.uniform(1e5, 1e6, mesh.n_vp), liquid_fraction=alpha)
    history = [(comp.total_masses(), comp.liquid_fraction.min(), comp.liquid_fraction.max(), comp.pressure.copy())]
    for dt in [1e-9] * 5 + [1e-7] * 5 + [1e-4] * 5 + [1.0] * 3:
        comp.step(dt)
        history.append((comp.total_masses(), comp.liquid_fraction.min(), comp.liquid_fraction.max(), comp.pressure.copy()))
    return comp, history


def test_closed_network_conserves_each_phase_every_step(closed_two_phase):
    comp, history = closed_two_phase
    for (before, *_), (after, *_) in zip(history, history[1:]):
        for b, a in zip(before, after):
            assert abs(a - b) <= 1e-12 * b  # flux-form update: antisymmetric fluxes, round-off ~1e-16 per step
    assert comp.clipped_mass == 0.0  # no phase vanished here, nothing was clipped


def test_closed_network_liquid_fraction_stays_in_unit_interval(closed_two_phase):
    _, history = closed_two_phase
    assert all(0.0 <= lo and hi <= 1.0 for _, lo, hi, _ in history)


def test_closed_network_equalises_pressure(closed_two_phase):
    comp, history = closed_two_phase
    p0 = history[0][3]
    # after 3 s (1e11 explicit limits) the network is at rest: one pressure, up to the split's
    # tolerance and the flux round-off, ~1e-9 of it
    assert np.ptp(comp.pressure) < 1e-6 * comp.pressure.mean()
    assert p0.min() < comp.pressure.mean() < p0.max()
    assert comp.last_newton_iterations <= 3


def test_phase_appears_in_a_single_phase_pore():
    # a gas-only pore next to liquid-only pores at higher pressure: liquid enters it and its
    # fraction leaves 0 (and the liquid pores gain no gas, their fraction stays 1)
    mesh = SharedMesh.structured_box(BOX, (2, 1, 1), solid=False)
    comp, _ = _component(mesh, gamma=0.2)
    alpha = np.ones(mesh.n_vp)
    alpha[0] = 0.0
    P = np.full(mesh.n_vp, 3e5)
    P[0] = 1e5
    comp.impose(pressure=P, liquid_fraction=alpha)
    start = comp.total_masses()
    for dt in (1e-9, 1e-8, 1e-7):
        comp.step(dt)
    assert 0.0 < comp.liquid_fraction[0] < 1.0
    assert np.all(comp.liquid_fraction[1:] == 1.0) and np.all(comp.gas_mass[1:] == 0.0)
    for b, a in zip(start, comp.total_masses()):
        assert abs(a - b) <= 1e-12 * b  # round-off only


@pytest.fixture(scope="module")
def bar_runs():
    """A 10-hexahedron bar (60 pores), half liquid, 0.3 MPa of 90% liquid held at xmin; 1 ms of
    inflow by the explicit network at max_dt / 50 and by the implicit one with 10 to 160 steps."""
    mesh = SharedMesh.structured_box(BAR, (10, 1, 1), solid=False)
    options = {"initial_liquid_fraction": 0.5, "gamma": 0.02, "phases": "two_phase",
               "boundary": {"xmin": {"kind": "pressure", "value": 3e5, "liquid_fraction": 0.9}}}
    end = 1e-3
    explicit = create_vpn(options)
    explicit.initialize(mesh, FieldStore())
    while explicit.time < end * (1 - 1e-12):
        explicit.step(min(explicit.max_dt() / 50, end - explicit.time))
    runs = {}
    for n in (10, 20, 40, 80, 160):
        comp, _ = _component(mesh, **options)
        for _ in range(n):
            comp.step(end / n)
        runs[n] = comp
    return explicit, runs


def test_agrees_with_explicit_network_at_small_steps(bar_runs):
    explicit, runs = bar_runs
    rise = explicit.pressure.max() - 101325.0
    assert rise > 1e5  # the transient is under way: the inflow has raised the pressure
    assert explicit.liquid_fraction.max() > 0.8
    comp = runs[160]
    # backward Euler's O(dt) error at 160 steps: measured 0.17% of the rise (pressure), 5e-4 (fraction)
    assert np.max(np.abs(comp.pressure - explicit.pressure)) < 0.01 * rise
    assert np.max(np.abs(comp.liquid_fraction - explicit.liquid_fraction)) < 0.01


def test_error_against_explicit_is_first_order_in_dt(bar_runs):
    explicit, runs = bar_runs
    n = np.array(sorted(runs))
    err_p = [np.max(np.abs(runs[k].pressure - explicit.pressure)) for k in n]
    err_a = [np.max(np.abs(runs[k].liquid_fraction - explicit.liquid_fraction)) for k in n]
    # fitted slopes of log error against log dt: backward Euler is first order (measured 0.99, 0.97)
    assert np.polyfit(np.log(1.0 / n), np.log(err_p), 1)[0] == pytest.approx(1.0, abs=0.1)
    assert np.polyfit(np.log(1.0 / n), np.log(err_a), 1)[0] == pytest.approx(1.0, abs=0.1)


def test_boundary_fluxes_balance_the_network_mass(bar_runs):
    _, runs = bar_runs
    mesh = SharedMesh.structured_box(BAR, (10, 1, 1), solid=False)
    options = {"initial_liquid_fraction": 0.5, "gamma": 0.02,
               "boundary": {"xmin": {"kind": "pressure", "value": 3e5, "liquid_fraction": 0.9},
                            "xmax": {"kind": "mass_flow", "value": -2e-9}}}
    comp, fields = _component(mesh, **options)
    before = comp.total_masses()
    comp.receive(fields)
    for dt in (1e-5, 2e-5):
        comp.step(dt)
    comp.publish(fields)
    after = comp.total_masses()
    for k, name in enumerate(("boundary.liquid_mass_flux", "boundary.gas_mass_flux")):
        out = fields[name]
        assert out.shape == (len(mesh.boundary_cell),)
        # the published fluxes are the averages over the two steps: mass change = -3e-5 s * sum;
        # round-off of the pore sums, ~1e-16 of the total
        assert after[k] - before[k] == pytest.approx(-3e-5 * out.sum(), rel=1e-9, abs=1e-15 * before[k])
    total = fields["boundary.mass_flux"]
    assert np.all(total[mesh.boundary_faces("xmin")] < 0.0)  # inflow at the held face
    assert total[mesh.boundary_faces("xmax")].sum() == pytest.approx(2e-9, rel=1e-12)  # the prescribed outflow
    others = np.setdiff1d(np.arange(len(mesh.boundary_cell)),
                          np.concatenate([mesh.boundary_faces("xmin"), mesh.boundary_faces("xmax")]))
    assert np.all(total[others] == 0.0)


def test_boundary_flux_is_zero_on_solid_faces():
    mesh = SharedMesh.structured_box(BAR, (10, 1, 1))  # solid, then every other hexahedron's cells fluid
    kind, particle = mesh.cell_kind.copy(), mesh.cell_particle.copy()
    pore = np.arange(mesh.n_cells) % 3 != 0
    kind[pore], particle[pore] = FLUID, -1
    mesh = SharedMesh(mesh.nodes, mesh.cells, kind, particle, mesh.box)
    comp, fields = _component(mesh, initial_liquid_fraction=0.5, gamma=0.02,
                              boundary={"xmin": {"kind": "pressure", "value": 3e5}})
    fields.set_size("particle", 1)
    comp.step(1e-5)
    comp.publish(fields)
    solid = mesh.cell_vp[mesh.boundary_cell] < 0
    assert solid.any() and np.all(fields["boundary.mass_flux"][solid] == 0.0)
    assert np.any(fields["boundary.mass_flux"][~solid] != 0.0)


def test_publish_is_pure_and_averages_restart_after_receive():
    mesh = SharedMesh.structured_box(BAR, (4, 1, 1), solid=False)
    comp, fields = _component(mesh, initial_liquid_fraction=0.5, gamma=0.02,
                              boundary={"xmin": {"kind": "pressure", "value": 3e5}})
    comp.receive(fields)
    fluxes = []
    for dt in (1e-5, 3e-5):
        before = comp._sum_q.copy()
        comp.step(dt)
        fluxes.append((comp._sum_q - before) / dt)
    a, b = fields.copy(), fields.copy()
    comp.publish(a)
    comp.publish(b)
    assert all(np.array_equal(a[k], b[k]) for k in comp.writes)
    # the average over both steps (weights dt), then after an exchange the next step's alone
    np.testing.assert_allclose(a["channel.liquid_mass_flux"], (1e-5 * fluxes[0] + 3e-5 * fluxes[1]) / 4e-5, rtol=1e-12)
    comp.receive(a)
    comp.publish(b)
    assert np.array_equal(a["channel.liquid_mass_flux"], b["channel.liquid_mass_flux"])  # receive keeps the averages
    comp.step(2e-5)
    comp.publish(b)
    np.testing.assert_allclose(b["channel.liquid_mass_flux"], comp._sum_q / 2e-5, rtol=1e-15)
    assert not np.allclose(b["channel.liquid_mass_flux"], a["channel.liquid_mass_flux"])


def test_publishes_contact_channels_as_empty_rows():
    mesh = SharedMesh.structured_box(BAR, (2, 1, 1), solid=False)
    comp, fields = _component(mesh, initial_liquid_fraction=0.5)
    for name in ("mass_flux", "liquid_mass_flux", "gas_mass_flux", "aperture"):
        assert fields[f"contact_channel.{name}"].shape == (0,)
    ch = network_channels(mesh, comp.options)
    assert np.array_equal(ch.i, mesh.channel_vp[:, 0]) and np.array_equal(ch.j, mesh.channel_vp[:, 1])
    assert len(ch.length) == len(ch.aperture) == len(ch.width) == mesh.n_channels


def test_newton_failure_raises_step_failed_and_keeps_the_state():
    mesh = SharedMesh.structured_box(BAR, (4, 1, 1), solid=False)
    comp, _ = _component(mesh, initial_liquid_fraction=0.5, gamma=0.02, max_newton_iterations=2,
                         boundary={"xmin": {"kind": "pressure", "value": 3e6, "liquid_fraction": 1.0}})
    state = comp.save_state()
    with pytest.raises(StepFailed, match="Newton did not converge in 2 iterations"):
        comp.step(1.0)  # 30 bar of liquid pushed into a network at 1 bar: not in two iterations
    after = comp.save_state()
    assert all(np.array_equal(state[k], after[k]) for k in state)


def test_collapsing_pore_raises_step_failed_and_keeps_the_state():
    mesh = SharedMesh.structured_box(BAR, (2, 1, 1), solid=False)
    comp, fields = _component(mesh, initial_liquid_fraction=0.5)
    fields["cell.volume_rate"] = -mesh.volumes  # every pore empties in 1 s
    comp.receive(fields)
    state = comp.save_state()
    with pytest.raises(StepFailed, match="collapses"):
        comp.step(2.0)
    after = comp.save_state()
    assert all(np.array_equal(state[k], after[k]) for k in state)
    comp.step(0.1)  # a smaller step is taken: 10% smaller pores, their pressure up
    assert np.all(comp.pressure > 101325.0)


def test_remesh_keeps_each_phase_total_and_the_network_runs_on():
    from cosim.mesh import Remap

    old = SharedMesh.structured_box(BOX, (2, 1, 1), solid=False)
    new = SharedMesh.structured_box(BOX, (3, 2, 2), solid=False)
    comp, fields = _component(old, initial_liquid_fraction=0.6, gamma=0.2)
    comp.impose(pressure=np.linspace(1e5, 5e5, old.n_vp))
    totals = comp.total_masses()
    comp.on_remesh(Remap(old, new))
    assert len(comp.pressure) == new.n_vp and comp.mesh is new
    for before, after in zip(totals, comp.total_masses()):
        assert after == pytest.approx(before, rel=1e-12)  # the remap rescales each phase to its total
    comp.step(1e-6)
    fields = FieldStore(new.entity_sizes())
    fields.set_size("particle", 1)
    comp.publish(fields)
    assert fields["channel.mass_flux"].shape == (new.n_channels,)
    assert fields["boundary.mass_flux"].shape == (len(new.boundary_cell),)


def test_under_the_sequential_coupler_the_published_flux_moves_the_mass():
    from cosim.component import BuildContext
    from couplers import SequentialCoupler

    mesh = SharedMesh.structured_box(BOX, (2, 1, 1), solid=False)
    comp = create_vpn_implicit({"initial_liquid_fraction": 0.6, "gamma": 0.2}, BuildContext(None, [], scene=None))
    coupler = SequentialCoupler([comp], dt=1e-6, mesh=mesh)
    coupler.initialize()
    comp.impose(pressure=np.linspace(1e5, 3e5, mesh.n_vp))
    for _ in range(2):  # the second macro step's average must not carry the first's
        before = np.stack([comp.liquid_mass, comp.gas_mass])
        coupler.advance()
        for k, name in enumerate(("channel.liquid_mass_flux", "channel.gas_mass_flux")):
            flux = coupler.fields[name]
            moved = -(np.bincount(comp._i, flux, mesh.n_vp) - np.bincount(comp._j, flux, mesh.n_vp)) * 1e-6
            change = comp.liquid_mass - before[0] if k == 0 else comp.gas_mass - before[1]
            # round-off of the pore sums against the masses moved
            assert np.allclose(change, moved, rtol=1e-9, atol=1e-12 * np.abs(change).max())


def test_particle_forces_are_the_explicit_networks_for_the_same_state(small_mesh):
    # the same pore state gives the same pressure and wall-shear forces (network.particle_fluid_forces)
    rng = np.random.default_rng(2)
    P = rng.uniform(1e5, 3e5, small_mesh.n_vp)
    forces = []
    for factory in (create_vpn, create_vpn_implicit):
        comp = factory({"initial_liquid_fraction": 0.8, "phases": "two_phase"})
        fields = FieldStore(small_mesh.entity_sizes())
        comp.initialize(small_mesh, fields)
        comp.impose(pressure=P)
        forces.append(comp.fluid_forces(fields.size("particle")))
    assert np.abs(forces[0]).max() > 0.0
    np.testing.assert_array_equal(forces[0], forces[1])  # the same arrays through the same function


def test_gas_driven_out_by_liquid_approaches_but_never_reaches_zero():
    # liquid at 3 bar floods a half-gas bar in large steps with a tight Newton: the gas of the
    # flooded pores shrinks towards 0 (upwind k_p ~ (1 - alpha)^2 vanishes with it) without Newton
    # cycling on fractions pushed past 1
    mesh = SharedMesh.structured_box(BAR, (10, 1, 1), solid=False)
    comp, _ = _component(mesh, initial_liquid_fraction=0.5, gamma=0.02, newton_tolerance=1e-13,
                         boundary={"xmin": {"kind": "pressure", "value": 3e5, "liquid_fraction": 1.0},
                                   "xmax": {"kind": "pressure", "value": 1e5, "liquid_fraction": 0.0}})
    for dt in (1e-3, 1e-2, 1e-1, 1.0, 10.0):
        comp.step(dt)
        assert comp.last_newton_iterations <= 20  # measured 9-11 at a 1e-13 tolerance; limit 50
    assert comp.liquid_fraction.max() > 0.99 and np.all(comp.liquid_fraction < 1.0)
    assert np.all(comp.gas_mass > 0.0)
