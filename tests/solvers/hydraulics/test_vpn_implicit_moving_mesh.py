"""The implicit single-phase VPN on a moving mesh: the kept LU serves the slightly moved network.

Expected values: the same step solved with a fresh factorisation of the moved network's Newton
matrix (the reference: scipy SuperLU of that matrix itself); refinement with the kept factors goes
to a relative residual of 1e-13 (solvers.hydraulics.vpn.newton_lu.REFINE_RTOL), so both agree to
round-off of the pressures.
"""

import numpy as np

from cosim.fields import FieldStore
from cosim.mesh import SharedMesh
from solvers.hydraulics import create_vpn_implicit
from solvers.hydraulics.vpn.newton_lu import NewtonLU

BOX = [[0, 0, 0], [4e-3, 2e-3, 2e-3]]
OPTIONS = {"gamma": 0.2, "liquid": {"backend": "linear", "fluid": "water"},
           "boundary": {"xmin": {"kind": "pressure", "value": 3e5}, "xmax": {"kind": "pressure", "value": 1e5}}}
DT = 1e-6  # [s]: ~30 pore relaxation times, so the pressures carry the flow, not only the compression


def moved_network(shift: float, fresh_after: int | None = None, steps: int = 6):
    """A fluid box network stepped ``steps`` times while its nodes drift by ``shift`` of the box
    per step (a DEM-like motion, every cell's volume changing); with ``fresh_after = k`` the
    solver is replaced before step k, so that step factorises its own matrix."""
    mesh = SharedMesh.structured_box(BOX, (8, 4, 4), solid=False)
    comp = create_vpn_implicit(OPTIONS)
    fields = FieldStore()
    comp.initialize(mesh, fields)
    rng = np.random.default_rng(3)
    direction = rng.uniform(-1.0, 1.0, mesh.nodes.shape) * 4e-3
    for k in range(steps):
        fields["cell.volume_rate"] = mesh.move_nodes(mesh.nodes + shift * direction, DT)
        comp.receive(fields)
        if k == fresh_after:
            comp._solver = NewtonLU()
        comp.step(DT)
    return comp


def test_a_slightly_moved_network_reuses_its_factorisation():
    comp = moved_network(1e-5)
    # one LU for six steps on six different meshes: each later Newton matrix (within ~1e-5 of the
    # first) is solved by refinement with it
    assert comp.factorisations == 1
    assert comp._solver.reuses >= 5
    # linear water at fixed conductances: the Newton matrix is the exact Jacobian, so one update per step
    # converges when its linear solve is exact (a solve refined only to 1e-4 needs a second update)
    assert comp.newton_iterations == 6


def test_refinement_with_the_kept_factors_gives_the_fresh_factorisation_result():
    reused, fresh = moved_network(1e-5), moved_network(1e-5, fresh_after=5)
    assert fresh.factorisations == 1 and reused.factorisations == 1  # the fresh run: its own LU at step 5
    # both solve the same Newton systems to relative residuals <= 1e-13 (refined) and ~1e-16 (fresh LU);
    # pressures ~1e5 Pa, so 1e-9 relative (1e-4 Pa) is far above that round-off and far below a stale answer
    # (the matrix changed by ~1e-5 relative per step: a solve with the old matrix would be off by ~1 Pa)
    np.testing.assert_allclose(reused.pressure, fresh.pressure, rtol=1e-9, atol=0)
    np.testing.assert_allclose(reused.liquid_mass, fresh.liquid_mass, rtol=1e-12, atol=0)


def test_a_large_move_refactorises():
    # 5 % of the box per step changes the Newton matrix beyond REUSE_MAX_CHANGE: new factors each time
    comp = moved_network(5e-3, steps=3)
    assert comp.factorisations >= 2


def test_a_single_phase_network_publishes_a_finite_density_of_its_absent_phase():
    # a liquid pore at a temperature outside the gas EOS's domain (-140.7 K, as a failed heat step after a
    # remesh once sent): the absent phase's published density must still be finite (it is weighed by a zero
    # volume fraction); expected: Peng-Robinson air at the network's initial pressure and temperature in
    # every pore (one EOS call, the same as the network's: exact), whatever the pores' state
    mesh = SharedMesh.structured_box(BOX, (4, 2, 2), solid=False)
    comp = create_vpn_implicit({"gamma": 0.2, "liquid": {"backend": "linear", "fluid": "water"},
                                "initial_pressure": 2e5, "initial_temperature": 330.0})
    fields = FieldStore()
    fields.set_size("particle", 0)
    comp.initialize(mesh, fields)
    expected = comp.gas.density(np.array([2e5]), np.array([330.0]))[0]
    assert np.all(np.asarray(fields["vp.gas_density"]) == expected)
    comp.temperature = comp.temperature.copy()
    comp.temperature[3] = -140.7
    comp.liquid_mass = comp.liquid_mass * 1.001  # compressed: another pressure in every pore
    comp._update_state()
    assert np.all(np.delete(comp.pressure, 3) > 2e5)  # (the cold pore in tension)
    comp.publish(fields)
    gas = np.asarray(fields["vp.gas_density"])
    assert np.all(gas == expected)  # not the pores' state: PR air at 330 K and their pressures is lighter
    assert gas[0] != comp.gas.density(comp.pressure[:1], comp.temperature[:1])[0]


def test_the_absent_phase_outside_its_models_domain_at_the_initial_state_takes_each_pores_state():
    # a model with no finite density at the network's initial state (a stand-in that fails below 300 K):
    # expected, as absent_density says, the model's at each pore's pressure and temperature where it has
    # one, else at that pressure and the initial temperature (here NaN too: the value is kept as given)
    mesh = SharedMesh.structured_box(BOX, (4, 2, 2), solid=False)
    comp = create_vpn_implicit({"gamma": 0.2, "liquid": {"backend": "linear", "fluid": "water"},
                                "initial_temperature": 290.0})
    fields = FieldStore()
    fields.set_size("particle", 0)
    comp.initialize(mesh, fields)

    class Stub:
        @staticmethod
        def density(P, T):
            return np.where(np.asarray(T) >= 300.0, np.asarray(P) / (287.0 * np.asarray(T)), np.nan)  # ideal air

    comp.temperature = np.full(len(comp.volume), 310.0)
    comp.temperature[2] = 280.0
    rho = comp.absent_density(Stub())
    P = np.maximum(comp.pressure, 1.0)
    np.testing.assert_array_equal(np.delete(rho, 2), np.delete(P / (287.0 * 310.0), 2))  # the same expression
    assert np.isnan(rho[2])


def test_the_kept_connected_parts_follow_the_open_channel_set():
    # VirtualPoreNetwork._parts keeps its labels while the open set (h h h b > 0) is the same (compared in
    # one compiled pass, _same_open_set); expected: step_bounds.channel_parts of the open set itself, rebuilt
    # when a new aperture array closes channels and again when it reopens them
    from solvers.hydraulics.vpn.step_bounds import channel_parts

    comp = moved_network(1e-5, steps=1)
    n = len(comp.volume)
    first = comp._parts()
    comp._h = comp._h * 1.01  # a new array, the same open set: the same labels
    assert comp._parts()[0] is first[0]
    closed = comp._h.copy()
    at = np.flatnonzero(comp._i == comp._i[0])  # every channel of pore i[0] ...
    closed[at] = 0.0
    closed[np.isin(comp._j, comp._i[0])] = 0.0  # ... both ways: that pore is a part of its own
    comp._h = closed
    label, count = comp._parts()
    expected = channel_parts(n, comp._i, comp._j, closed * closed * closed * comp._b > 0.0)
    assert count == expected[1] == first[1] + 1
    np.testing.assert_array_equal(label, expected[0])
    comp._h = closed * 0.0 + comp._h.max()  # all open again
    assert comp._parts()[1] == first[1]
