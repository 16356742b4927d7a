"""The explicit VPN component: cubic law through the mesh, conservation, bounds, limits, refusals.

Expected values: the cubic law evaluated by hand on a two-tetrahedron mesh whose geometry is
known in closed form; exact conservation (fluxes leave one pore and enter another); the
discrete maximum principle of the step limit; the Gauss identity sum(A n) = 0 of a closed surface.
"""

import numpy as np
import pytest

from cosim.component import StepTooLargeError
from cosim.fields import FieldStore
from cosim.mesh import FLUID, SharedMesh
from solvers.fluids.linear import LINEAR_CONSTANTS
from solvers.hydraulics import create_vpn

LINEAR_WATER = {"backend": "linear", "fluid": "water"}
BOX = [[0, 0, 0], [4e-3, 2e-3, 2e-3]]


def _component(mesh, **options):
    comp = create_vpn(options)
    fields = FieldStore()
    comp.initialize(mesh, fields)
    return comp, fields


def _bipyramid(d=1e-3, gamma=0.5):
    """Two tetrahedra sharing the triangle (0,0,0), (0,2e-3,0), (0,0,1e-3), apexes at x = -d and +d."""
    nodes = np.array([[0, 0, 0], [0, 2e-3, 0], [0, 0, 1e-3], [-d, 5e-4, 3e-4], [d, 5e-4, 3e-4]], float)
    cells = np.array([[0, 1, 2, 3], [0, 1, 2, 4]])
    box = np.array([nodes.min(axis=0), nodes.max(axis=0)])
    return SharedMesh(nodes, cells, np.full(2, FLUID, np.int8), np.full(2, -1), box)


def test_straight_channel_is_cubic_law():
    d, gamma = 1e-3, 0.5
    mesh = _bipyramid(d, gamma)
    comp, fields = _component(mesh, gamma=gamma, liquid=LINEAR_WATER)
    comp.impose(pressure=np.array([2e5, 1e5]))
    comp.publish(fields)
    # the face is normal to the centre line: A_perp = A = 1e-6 m^2, longest side sqrt(5) mm,
    # h = gamma 2A / l, b = l / 2, L = 2 d / 4 (apex centroids at x = -+d/4)
    area, longest = 0.5 * 2e-3 * 1e-3, np.sqrt(5) * 1e-3
    h, b, L = gamma * 2 * area / longest, longest / 2, d / 2
    rho = comp.liquid_density[0]  # upwind pore 0
    dp = comp.pressure[0] - comp.pressure[1]  # 1e5 Pa up to the EOS round trip P -> rho -> P (~K eps = 2e-7 Pa)
    expected = rho * h**3 * b / (12 * 1.0016e-3 * L) * dp
    assert fields["channel.mass_flux"][0] == pytest.approx(expected, rel=1e-12)  # closed-form geometry, round-off
    assert fields["channel.liquid_mass_flux"][0] == fields["channel.mass_flux"][0]
    assert fields["channel.gas_mass_flux"][0] == 0.0


@pytest.fixture(scope="module")
def closed_two_phase():
    """A closed 4x2x2 box (96 pores), random pressures 0.1-1 MPa and liquid fractions 0.05-0.95, PR water + air,
    10,000 explicit steps at max_dt."""
    mesh = SharedMesh.structured_box(BOX, (4, 2, 2), solid=False)
    comp, fields = _component(mesh, gamma=0.2, phases="two_phase")
    rng = np.random.default_rng(3)
    comp.impose(pressure=rng.uniform(1e5, 1e6, mesh.n_vp), liquid_fraction=rng.uniform(0.05, 0.95, mesh.n_vp))
    start = comp.total_masses()
    p_range = (comp.pressure.min(), comp.pressure.max())
    lo, hi = 1.0, 0.0
    for _ in range(10_000):
        comp.step(comp.max_dt())
        lo, hi = min(lo, comp.liquid_fraction.min()), max(hi, comp.liquid_fraction.max())
    return comp, start, p_range, (lo, hi)


def test_closed_network_conserves_each_phase(closed_two_phase):
    comp, start, _, _ = closed_two_phase
    end = comp.total_masses()
    assert comp.phases == "two_phase"
    for before, after in zip(start, end):
        assert abs(after - before) <= 1e-12 * before  # antisymmetric fluxes: round-off only, ~1e-16 per step


def test_closed_network_liquid_fraction_in_unit_interval(closed_two_phase):
    _, _, _, (lo, hi) = closed_two_phase
    assert 0.0 <= lo and hi <= 1.0


def test_closed_network_equalises_pressure(closed_two_phase):
    comp, _, (p_lo, p_hi), _ = closed_two_phase
    # maximum principle of the monotone step limit (exact for the linearised update; 1 % slack for
    # the EOS nonlinearity and the phases' relative motion)
    assert p_lo * 0.99 <= comp.pressure.min() and comp.pressure.max() <= p_hi * 1.01
    assert np.ptp(comp.pressure) < 0.5 * (p_hi - p_lo)  # and it relaxes towards equilibrium


def test_single_phase_closed_network_conserves_mass():
    mesh = SharedMesh.structured_box(BOX, (4, 2, 2), solid=False)
    comp, _ = _component(mesh, liquid=LINEAR_WATER)
    assert comp.phases == "liquid"
    comp.impose(pressure=np.random.default_rng(0).uniform(1e5, 2e5, mesh.n_vp))
    m0 = comp.total_masses()[0]
    for _ in range(10_000):
        comp.step(comp.max_dt())
    assert abs(comp.total_masses()[0] - m0) <= 1e-12 * m0  # round-off only


def test_supercritical_gas_pore_at_70_MPa():
    # air at 293 K, 70 MPa is far above its critical point (132.5 K, 3.79 MPa): PR's single root
    mesh = SharedMesh.structured_box(BOX, (4, 2, 2), solid=False)
    comp, _ = _component(mesh, gamma=0.2, initial_liquid_fraction=0.8, phases="two_phase")
    P = np.full(mesh.n_vp, 1e5)
    a = np.full(mesh.n_vp, 0.8)
    P[0], a[0] = 70e6, 0.2
    comp.impose(pressure=P, liquid_fraction=a)
    start = comp.total_masses()
    for _ in range(3000):
        comp.step(comp.max_dt())
        assert np.all(np.isfinite(comp.pressure)) and np.all(np.isfinite(comp.liquid_fraction))
    for before, after in zip(start, comp.total_masses()):
        assert abs(after - before) <= 1e-12 * before  # round-off only
    assert comp.pressure.max() <= 70e6 * 1.01  # maximum principle, 1 % for the EOS nonlinearity
    assert 0 <= comp.liquid_fraction.min() and comp.liquid_fraction.max() <= 1


def test_vanishing_aperture_gives_zero_flux_and_no_nan():
    mesh = SharedMesh.structured_box(BOX, (2, 1, 1), solid=False)
    comp, fields = _component(mesh, gamma=1e-120, initial_liquid_fraction=0.5)  # h^3 underflows to exactly 0
    comp.impose(pressure=np.linspace(1e5, 1e6, mesh.n_vp))
    assert comp.max_dt() == np.inf  # nothing flows, nothing limits the step
    P0 = comp.pressure.copy()
    comp.step(1.0)
    comp.publish(fields)
    assert np.all(fields["channel.mass_flux"] == 0.0)
    # the masses did not change; the split recomputes P from them, from a predictor that moves by
    # round-off, so P agrees to a few ulps (exact equality is not what the split promises)
    np.testing.assert_allclose(comp.pressure, P0, rtol=1e-14, atol=0)
    for name in ("vp.pressure", "vp.liquid_fraction", "vp.liquid_density", "vp.gas_density", "particle.fluid_force"):
        assert np.all(np.isfinite(fields[name]))


def test_step_longer_than_max_dt_raises_and_keeps_state():
    mesh = SharedMesh.structured_box(BOX, (2, 1, 1), solid=False)
    comp, _ = _component(mesh, liquid=LINEAR_WATER, boundary={"xmin": {"kind": "pressure", "value": 2e5}})
    limit = comp.max_dt()
    state = comp.save_state()
    with pytest.raises(StepTooLargeError):
        comp.step(1.01 * limit)
    assert np.array_equal(comp.liquid_mass, state["liquid_mass"])
    comp.step(limit)  # exactly max_dt is allowed
    assert comp.time == limit


def test_save_restore_roundtrip():
    mesh = SharedMesh.structured_box(BOX, (2, 1, 1), solid=False)
    comp, _ = _component(mesh, initial_liquid_fraction=0.7, boundary={"xmax": {"kind": "pressure", "value": 3e5}})
    state = comp.save_state()
    for _ in range(5):
        comp.step(comp.max_dt())
    comp.restore_state(state)
    assert np.array_equal(comp.pressure, state["pressure"]) and comp.time == 0.0


def test_pressure_forces_close_on_the_box(small_mesh):
    # the face law: sum over particles of (P - Pref) A n_{f->s} = -(P - Pref) sum over fluid box faces of A n_out (Gauss)
    comp, fields = _component(small_mesh, liquid=LINEAR_WATER, pressure_force="faces")
    comp.impose(pressure=comp.reference_pressure + 1e5)
    comp.publish(fields)
    force = fields["particle.fluid_force"]
    fluid_box = small_mesh.cell_vp[small_mesh.boundary_cell] >= 0
    expected = -1e5 * (small_mesh.boundary_area[fluid_box, None] * small_mesh.boundary_normal[fluid_box]).sum(axis=0)
    scale = 1e5 * small_mesh.face_area.sum()
    assert np.allclose(force.sum(axis=0), expected, atol=1e-12 * scale)  # round-off of the face sums
    assert force.shape == (int(small_mesh.cell_particle.max()) + 1, 3)


def test_volume_rate_raises_pressure_and_keeps_mass():
    # a pore compressed at dV/dt holds its mass; its density rises by exactly the volume ratio, and the
    # linear EOS (solvers/fluids/linear.py docstring) turns that into P = P0 + K (rho/rho0 - 1)
    mesh = SharedMesh.structured_box(BOX, (1, 1, 1), solid=False)
    comp, fields = _component(mesh, liquid=LINEAR_WATER)
    V0 = comp.volume.copy()
    fields["cell.volume_rate"] = -mesh.volumes  # every cell shrinks at 100 % of its volume per second
    comp.receive(fields)
    m0 = comp.liquid_mass.copy()
    rho0 = comp.liquid_density.copy()
    P0 = comp.pressure.copy()
    dt = min(comp.max_dt(), 1e-3)
    comp.step(dt)
    # V + dt dV/dt in one product: a few ulps (cells of 2.7e-10 m^3, so atol = 0 and a relative bound)
    np.testing.assert_allclose(comp.volume, V0 * (1 - dt), rtol=1e-14, atol=0)
    np.testing.assert_allclose(comp.liquid_mass, m0, rtol=1e-14, atol=0)  # uniform compression: no flux at all
    np.testing.assert_allclose(comp.liquid_density, rho0 / (1 - dt), rtol=1e-12, atol=0)  # mass / volume, round-off
    water = LINEAR_CONSTANTS["water"]
    expected_rise = water.bulk_modulus * (rho0 / (1 - dt) - rho0) / water.reference_density  # K drho / rho0 [Pa]
    assert np.all(expected_rise > 0) and np.all(comp.pressure > P0)  # the pressure does rise
    # dt is the network's explicit limit (~3e-13 s), so drho/rho0 ~ 3e-13 carries the densities'
    # round-off, 1.1e-16 / 3e-13 ~ 4e-4 of the rise; 2e-3 bounds it (a factor 2 or a sign is far off)
    np.testing.assert_allclose(comp.pressure - P0, expected_rise, rtol=2e-3, atol=0)


def test_unknown_option_names_key_and_allowed():
    with pytest.raises(ValueError, match=r"^hydraulics\.gama: unknown key; did you mean gamma\?$"):
        create_vpn({"gama": 1.0})
    with pytest.raises(ValueError, match=r"hydraulics\.boundary\.xmin\.valu"):
        create_vpn({"boundary": {"xmin": {"kind": "pressure", "valu": 1e5}}})
    with pytest.raises(ValueError, match=r"hydraulics\.liquid"):
        create_vpn({"liquid": {"backend": "linear", "fluid": "water", "bulk_modulos": 1e9}})


def test_phases_resolved_from_initial_state_and_inflow():
    assert create_vpn({}).phases == "liquid"
    assert create_vpn({"initial_liquid_fraction": 0.0}).phases == "gas"
    assert create_vpn({"initial_liquid_fraction": 0.8}).phases == "two_phase"
    assert create_vpn({"boundary": {"zmin": {"kind": "pressure", "value": 1e6, "liquid_fraction": 0.0}}}).phases == "two_phase"
