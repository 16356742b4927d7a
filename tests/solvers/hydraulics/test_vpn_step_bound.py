"""The implicit networks' bound on a step's change of the pore state (solvers/hydraulics/vpn/step_bounds.py,
``hydraulics.max_pressure_change``, ``pressure_change_floor``, ``max_fraction_change``).

The case: one sealed pore (a single tetrahedron, no channel, no boundary flow) of 13% gas squeezed
by 20% of its volume in 1 s, the squeeze of the §4 bar's 651 MPa event (docs/paper_comparison.md
§4). Expected values: a sealed pore keeps its phase masses (the paper's eq. 3 with no flux), so
its end state is the two-phase split of its initial masses in its end volume
(:func:`solvers.fluids.split_two_phase`, the pore's own mass balance and equation of state),
whatever the steps that took it there.
"""

import numpy as np
import pytest

from cosim.component import StepTooLargeError
from cosim.fields import FieldStore
from cosim.mesh import FLUID, SharedMesh
from cosim.testing import states_equal
from solvers.fluids import split_two_phase
from solvers.hydraulics import create_vpn_implicit

SQUEEZE = 0.2  # of the pore's volume over the 1 s


def _sealed_pore(**options):
    nodes = np.array([[0, 0, 0], [1e-3, 0, 0], [0, 1e-3, 0], [0, 0, 1e-3]], float)
    mesh = SharedMesh(nodes, np.array([[0, 1, 2, 3]]), np.array([FLUID], np.int8), np.array([-1]),
                      np.array([[0, 0, 0], [1e-3, 1e-3, 1e-3]]))
    comp = create_vpn_implicit({"initial_liquid_fraction": 0.87} | options)
    comp.initialize(mesh, FieldStore(mesh.entity_sizes()))
    assert len(comp._i) == 0  # sealed: no channel
    comp.volume_rate = -SQUEEZE * comp.volume  # [m^3/s], as a received cell.volume_rate
    return comp


def _halving(comp, end):
    """Steps to ``end`` as an adaptive coupler takes them: a refused step is retried at half its
    length, an accepted one grows by 1.5 (coupling.growth's default); returns (accepted, refused)."""
    dt, accepted, refused = end, 0, 0
    while comp.time < end * (1 - 1e-12):
        h = min(dt, end - comp.time)
        try:
            comp.step(h)
        except StepTooLargeError:
            dt, refused = h / 2, refused + 1
            continue
        accepted, dt = accepted + 1, 1.5 * h
    return accepted, refused


def test_a_sealed_pore_squeezed_beyond_the_bound_refuses_the_step():
    comp = _sealed_pore()
    before = comp.save_state()
    with pytest.raises(StepTooLargeError, match=r"pore 0's pressure .* hydraulics\.max_pressure_change = 5; take a "
                                                r"smaller step") as err:
        comp.step(1.0)
    assert "\n" not in str(err.value)
    assert states_equal(before, comp.save_state()) is None  # the contract: refused, nothing changed


def test_halved_steps_pass_and_reach_the_sealed_pores_own_end_state():
    comp = _sealed_pore()
    m_q, m_p, V0 = comp.liquid_mass.copy(), comp.gas_mass.copy(), comp.volume.copy()
    accepted, refused = _halving(comp, 1.0)
    assert refused >= 1 and accepted >= 2
    # sealed: each phase's mass exactly as at the start (no flux moves any)
    assert np.array_equal(comp.liquid_mass, m_q) and np.array_equal(comp.gas_mass, m_p)
    # the end state of the pore's own mass balance and EOS at the end volume
    V = V0 * (1 - SQUEEZE)
    np.testing.assert_allclose(comp.volume, V, rtol=1e-14)  # (the steps' dt summed to 1 s in round-off)
    P, a, _, _ = split_two_phase(comp.liquid, comp.gas, m_q, m_p, V, comp.temperature)
    assert P[0] > 1e8  # the squeeze of the §4 event: hundreds of MPa, reached in bounded steps
    # split tolerance: its pressures to ~1e-12 relative; the volume's round-off, 1e-15 of a nearly
    # liquid pore of bulk modulus ~2 GPa, moves P by far less
    np.testing.assert_allclose(comp.pressure, P, rtol=1e-9)
    np.testing.assert_allclose(comp.liquid_fraction, a, rtol=1e-12)
    # and the same state as one unbounded step (the bound changes the path, not the answer)
    one = _sealed_pore(max_pressure_change=None)
    one.step(1.0)
    np.testing.assert_allclose(comp.pressure, one.pressure, rtol=1e-9)  # (as above: two splits' tolerance)
    np.testing.assert_allclose(comp.liquid_fraction, one.liquid_fraction, rtol=1e-12)


def test_every_accepted_step_keeps_within_the_bound():
    # bound 0.5 x max(|P|, floor), the floor the network's scale (its initial 101,325 Pa), steps recorded:
    # no accepted step passes it
    comp = _sealed_pore(max_pressure_change=0.5)
    changes, dt = [], 1.0
    while comp.time < 1.0 - 1e-12:
        h, p_old = min(dt, 1.0 - comp.time), comp.pressure.copy()
        try:
            comp.step(h)
        except StepTooLargeError:
            dt = h / 2
            continue
        changes.append(float(abs(comp.pressure[0] - p_old[0]) / max(abs(p_old[0]), 1e5)))
        dt = 1.5 * h
    assert max(changes) <= 0.5
    assert max(changes) > 0.25  # the halving brings each step within a factor ~2 of the bound


def test_the_fraction_bound_refuses_a_step_that_fills_the_pore():
    # no pressure bound: the gas of 13% is squeezed to 0.02% (alpha 0.87 -> 0.9998) in the 1 s step
    comp = _sealed_pore(max_pressure_change=None, max_fraction_change=0.1)
    with pytest.raises(StepTooLargeError, match=r"pore 0's liquid fraction would change from 0\.87 to 0\.99.* "
                                                r"hydraulics\.max_fraction_change = 0\.1"):
        comp.step(1.0)
    comp.step(0.05)  # 1% of the volume: alpha +0.0013
    assert 0.87 < comp.liquid_fraction[0] < 0.88


def test_the_single_phase_network_is_bounded_too():
    comp = _sealed_pore(initial_liquid_fraction=1.0, liquid={"backend": "linear", "fluid": "water"})
    m0, V0 = comp.liquid_mass.copy(), comp.volume.copy()
    with pytest.raises(StepTooLargeError, match="pore 0's pressure .* hydraulics.max_pressure_change = 5"):
        comp.step(1.0)  # a 20% squeeze of linear water (K ~ 2.2 GPa): ~500 MPa
    accepted, refused = _halving(comp, 1.0)
    assert refused >= 1 and accepted >= 2
    # sealed: its mass kept (the per-part correction of a one-pore part: round-off of m + C (m0 - m) / C)
    np.testing.assert_allclose(comp.liquid_mass, m0, rtol=1e-14)
    # and its pressure the EOS's at that mass in the end volume, to the Newton tolerance (1e-10 of the mass)
    rho = comp.liquid.density(comp.pressure, comp.temperature)
    np.testing.assert_allclose(rho, m0 / (V0 * (1 - SQUEEZE)), rtol=1e-9)
    assert comp.pressure[0] > 1e8


@pytest.mark.parametrize("options, message", [
    ({"max_pressure_change": -1.0}, r"^hydraulics\.max_pressure_change = -1\.0: allowed: "),
    ({"max_pressure_change": 0}, r"^hydraulics\.max_pressure_change = 0: allowed: "),
    ({"pressure_change_floor": 0.0}, r"^hydraulics\.pressure_change_floor = 0\.0: allowed: "),
    ({"max_fraction_change": 1.5}, r"^hydraulics\.max_fraction_change = 1\.5: allowed: "),
    ({"max_fraction_change": "half"}, r"^hydraulics\.max_fraction_change = 'half': allowed: "),
])
def test_bad_bounds_are_refused_in_one_line(options, message):
    with pytest.raises(ValueError, match=message) as err:
        create_vpn_implicit(options)
    assert "\n" not in str(err.value)


def test_the_floor_is_the_networks_pressure_scale_by_default():
    # a held face at 1 MPa sets the scale: a pore may move by 5 x 1 MPa per step from 0.1 MPa (the §3 bar's
    # first step, 0.1 -> ~1 MPa, is within it); given, the floor replaces that scale
    from solvers.hydraulics.vpn.step_bounds import pressure_floor

    held = create_vpn_implicit({"boundary": {"zmin": {"kind": "pressure", "value": 1e6}}}).options
    assert pressure_floor(held) == 1e6
    assert pressure_floor(create_vpn_implicit({"initial_pressure": 3e5}).options) == 3e5
    assert pressure_floor(create_vpn_implicit({"pressure_change_floor": 5e4}).options) == 5e4


def test_pores_equalising_with_their_part_are_not_refused():
    # a closed two-phase box with pressures imposed at 0.1-10 MPa (100 x the network's 0.1 MPa scale):
    # the low pores rise by many times their own pressure in one step, by flow from their part alone,
    # which the part's scale (its largest |P|, 10 MPa) allows; a bound relative to each pore's own |P|
    # would refuse the step
    mesh = SharedMesh.structured_box([[0, 0, 0], [4e-3, 2e-3, 2e-3]], (4, 2, 2), solid=False)
    comp = create_vpn_implicit({"initial_liquid_fraction": 0.87, "gamma": 0.2})
    comp.initialize(mesh, FieldStore(mesh.entity_sizes()))
    comp.impose(pressure=np.random.default_rng(1).uniform(1e5, 1e7, mesh.n_vp))
    p0 = comp.pressure.copy()
    comp.step(1e-6)
    own = np.abs(comp.pressure - p0) / np.maximum(np.abs(p0), 101325.0)
    assert own.max() > 5  # beyond the default bound per pore's own pressure
    assert np.ptp(comp.pressure) < 0.5 * np.ptp(p0)  # and equalising (flow, not a squeeze)
    assert np.abs(comp.pressure - p0).max() <= 5 * np.abs(p0).max()  # within the part's scale
