"""The pore network's remesh (solvers/hydraulics/vpn/state.py ``on_remesh``) onto a pore space of another
volume: every pore at a state of its equations of state, each phase's total mass kept.

The packing of ``small_specimen`` remeshed with every radius 1% larger: the new pore space is 3.5% smaller
than the old. Half the pores hold 98% water, the others 60% (PR + Peneloux water and PR air, the paper's
EOS, 0.1 MPa, 300 K). Before, each phase's masses were scaled by one factor (old total / remapped total,
~1.035 for the liquid), which put more water into a 98% pore than its volume holds at 0.1 MPa: the split
compressed that liquid to up to 125 MPa. The expected state comes from a second computation: the whole
network as one sealed pore, i.e. the split (solvers.fluids.split_two_phase) of the two old totals in the new total volume
at the common temperature, whose pressure every pore must share (a uniform relative pressure change is what
the remesh promises, and at one temperature and one pressure the pores' volumes add up to the new total).
"""

import numpy as np
import pytest

from cosim.component import BuildContext, StepFailed
from cosim.fields import FieldStore
from cosim.materials import Material
from cosim.mesh import build_mesh, remesh
from solvers.fluids import split_two_phase
from solvers.hydraulics import create_vpn
from solvers.hydraulics.vpn.state import remapped_phase_masses

T0 = 300.0  # [K]


@pytest.fixture(scope="module")
def old_mesh(small_specimen):
    return build_mesh(small_specimen, 12)  # ~180 spheres in a 10 x 10 x 20 mm box, porosity 0.3 (tests/conftest.py)


@pytest.fixture(scope="module")
def shrunk(small_specimen, old_mesh):
    s = small_specimen
    new, remap = remesh(old_mesh, s, s.positions, 1.01 * s.radii)
    return s, old_mesh, new, remap


def _network(s, mesh):
    comp = create_vpn({"initial_pressure": 1e5, "initial_temperature": T0, "initial_liquid_fraction": 0.8},
                      BuildContext(s, [Material()]))
    fields = FieldStore(mesh.entity_sizes())
    fields.set_size("particle", s.n_particles)
    comp.initialize(mesh, fields)
    alpha = np.where(np.arange(mesh.n_vp) % 2 == 0, 0.98, 0.6)
    comp.impose(pressure=1e5, liquid_fraction=alpha)
    return comp


def test_the_case_shrinks_the_pore_space_beyond_what_the_old_scaling_could_fit(shrunk):
    """The case itself: the liquid's scale factor of a per-phase scaling times the liquid-rich pores' 0.98
    exceeds 1 (their liquid would not fit at the old pressure), while the whole network still has room."""
    _, old, new, _ = shrunk
    v_old, v_new = old.volumes[old.fluid_cells].sum(), new.volumes[new.fluid_cells].sum()
    assert 0.9 < v_new / v_old < 0.98  # measured 0.965
    assert 0.98 * v_old / v_new > 1.0


def test_a_shrunk_pore_space_keeps_every_pore_on_its_equation_of_state(shrunk):
    s, old, new, remap = shrunk
    comp = _network(s, old)
    liquid, gas = comp.total_masses()
    comp.on_remesh(remap)
    # each phase's total to round-off (sums of ~1e3 pore masses; the fit's last scaling is 1 + O(1e-11))
    assert comp.total_masses()[0] == pytest.approx(liquid, rel=1e-12)
    assert comp.total_masses()[1] == pytest.approx(gas, rel=1e-12)
    # the whole network as one sealed pore: the split of the old totals in the new total volume
    V = comp.volume.sum()
    P, alpha, rho_q, _ = split_two_phase(comp.liquid, comp.gas, liquid, gas, V, T0)
    assert 1.1e5 < P < 1e6  # the gas (~20% of the old pores) takes up the 3.5% loss: a few bar, not MPa
    # every pore at that pressure: 1e-8 relative, the split's tolerance (1e-13 in ln P) magnified by the
    # gas share of a 98% pore (~50x) on the fit's last scaling of the masses (1e-11)
    np.testing.assert_allclose(comp.pressure, P, rtol=1e-8)
    np.testing.assert_allclose(comp.liquid_density, rho_q, rtol=1e-8)  # hence no pore's water compressed beyond it
    assert np.all((comp.liquid_fraction > 0) & (comp.liquid_fraction < 1))  # both phases still in every pore
    # the volume-weighted liquid fraction is the sealed pore's (the same volumes at the same densities)
    assert np.dot(comp.liquid_fraction, comp.volume) / V == pytest.approx(alpha, rel=1e-9)  # as above, averaged


def test_a_grown_pore_space_lowers_every_pressure_alike(small_specimen, old_mesh):
    """The reverse remesh (radii 1% smaller: the pore space grows): every pore at the sealed network's lower
    pressure, totals kept (same reasons for the tolerances)."""
    s, old = small_specimen, old_mesh
    _, remap = remesh(old, s, s.positions, 0.99 * s.radii)
    comp = _network(s, old)
    liquid, gas = comp.total_masses()
    comp.on_remesh(remap)
    assert comp.total_masses() == pytest.approx((liquid, gas), rel=1e-12)
    P, *_ = split_two_phase(comp.liquid, comp.gas, liquid, gas, comp.volume.sum(), T0)
    assert 1e4 < P < 0.95e5
    np.testing.assert_allclose(comp.pressure, P, rtol=1e-8)


def test_fluid_that_no_state_holds_fails_the_step_not_the_run(shrunk):
    """Ten times the liquid the new pore space can hold at any pressure of the EOS: one-line StepFailed (an
    adaptive coupler retries the step), not a traceback from the split."""
    s, old, _, remap = shrunk
    comp = _network(s, old)
    comp.liquid_mass = comp.liquid_mass * 10.0
    with pytest.raises(StepFailed, match="cannot be moved to the new mesh"):
        comp.on_remesh(remap)


def test_the_fit_keeps_single_phase_pores_single_phase():
    """remapped_phase_masses on three pores, one liquid-only, one gas-only, one 50/50 (linear water and
    air): the single-phase pores keep alpha 1 and 0, the totals are met to round-off, and all three
    share one relative pressure change (the mixed pore absorbs the volume)."""
    from solvers.fluids import fluid_model

    liquid, gas = fluid_model("linear", "water"), fluid_model("linear", "air")
    P, T, V = np.full(3, 2e5), np.full(3, T0), np.array([1.0, 1.0, 1.0]) * 1e-9
    alpha = np.array([1.0, 0.0, 0.5])
    m_q = alpha * V * liquid.density(P, T)
    m_p = (1 - alpha) * V * gas.density(P, T)
    totals = (m_q.sum(), 1.05 * m_p.sum())  # 5% more gas than the state holds
    q, p, s = remapped_phase_masses(liquid, gas, P, alpha, T, V, totals)
    assert q.sum() == pytest.approx(totals[0], rel=1e-14) and p.sum() == pytest.approx(totals[1], rel=1e-14)  # round-off of 3 terms
    assert p[0] == 0.0 and q[1] == 0.0  # single-phase pores stay single-phase
    Pn, a, _, _ = split_two_phase(liquid, gas, q, p, V, T)
    np.testing.assert_allclose(Pn, s * P, rtol=1e-9)  # one relative change (split tolerance, fit's last scaling)
    assert s > 1.0 and 0.0 < a[2] < 0.5  # more gas: higher pressure, the mixed pore gives volume to it
