"""The DEM as a component: options, factory wiring, the contract's methods, publishing, rotation."""

import numpy as np
import pytest
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components

from cosim.component import BuildContext, Component, StepTooLargeError
from cosim.fields import FieldStore
from cosim.materials import Material
from cosim.specimen import Specimen, random_packing
from solvers.mechanics.dem import DemMechanics, create


@pytest.fixture(scope="module")
def specimen():
    return random_packing([3e-3, 3e-3, 4e-3], (0.4e-3, 0.6e-3), n=30, overlap=0.3, seed=5)


def test_is_a_component(specimen):
    dem = create({}, BuildContext(specimen, [Material()]))
    assert isinstance(dem, Component)
    assert dem.name == "mechanics"
    assert dem.reads == frozenset()
    assert {"particle.position", "particle.orientation", "bond.state", "assembly.stress"} <= dem.writes


def test_misspelt_option_names_the_key_and_the_allowed_ones(specimen):
    with pytest.raises(ValueError, match=r"^mechanics\.dampin: unknown key; did you mean damping\?$"):
        create({"dampin": 0.1}, BuildContext(specimen, [Material()]))
    with pytest.raises(ValueError, match=r"mechanics\.mode"):
        create({"mode": "static"}, BuildContext(specimen, [Material()]))
    with pytest.raises(ValueError, match=r"mechanics\.boundaries\.0\.veloc"):
        create({"boundaries": [{"region": "zmin", "veloc": [0, 0, 1]}]}, BuildContext(specimen, [Material()]))


def test_optional_reads_are_connected_by_the_coupler_and_explicit_options_win(specimen):
    # the DEM never looks at the scene: unset switches are optional reads, connected from what has a source
    dem = create({}, BuildContext(specimen, [Material()]))
    assert dem.reads == frozenset() and dem.optional_reads == {"particle.temperature", "particle.fluid_force"}
    dem.connect({"particle.temperature"})  # e.g. prescribed, or written by thermal
    assert dem.reads == {"particle.temperature"} and dem.thermal_expansion and not dem.fluid_forces
    dem = create({}, BuildContext(specimen, [Material()]))
    dem.connect({"particle.temperature", "particle.fluid_force"})
    assert dem.reads == {"particle.temperature", "particle.fluid_force"}
    dem = create({"thermal_expansion": False}, BuildContext(specimen, [Material()]))
    dem.connect({"particle.temperature"})
    assert dem.reads == frozenset() and dem.optional_reads == {"particle.fluid_force"}  # an explicit option wins


def test_initialize_without_mesh_publishes_everything(specimen):
    dem = DemMechanics(specimen)
    fields = FieldStore()
    dem.initialize(None, fields)
    assert fields.size("particle") == specimen.n_particles and fields.size("bond") == len(specimen.bonds)
    for name in dem.writes:
        assert name in fields
    np.testing.assert_array_equal(fields["particle.position"], specimen.positions)
    np.testing.assert_array_equal(fields["particle.orientation"][:, 0], 1.0)
    assert np.all(fields["bond.state"] == 0)
    assert np.allclose(fields["assembly.stress"], 0.0)  # stress-free initial overlapping configuration


def test_step_too_large_raises_with_the_limit(specimen):
    dem = DemMechanics(specimen)
    dem.initialize(None, FieldStore())
    limit = dem.max_dt()
    assert 0 < limit < 1e-5
    dem.step(limit)
    with pytest.raises(StepTooLargeError, match="exceeds the stable limit"):
        dem.step(1.5 * limit)
    quasi = DemMechanics(specimen, options={"mode": "quasi_static"})
    assert quasi.max_dt() == np.inf


def test_save_restore_reproduces_a_run(specimen):
    dem = DemMechanics(specimen, options={"boundaries": [
        {"region": "zmin", "kind": "fixed"}, {"region": "zmax", "kind": "velocity", "velocity": [0, 0, 0.5]}]})
    dem.initialize(None, FieldStore())
    dt = dem.max_dt()
    saved = dem.save_state()
    for _ in range(300):
        dem.step(dt)
    first = dem.positions.copy(), dem.bond_state
    dem.restore_state(saved)
    for _ in range(300):
        dem.step(dt)
    np.testing.assert_array_equal(dem.positions, first[0])
    np.testing.assert_array_equal(dem.bond_state, first[1])
    assert dem.time == pytest.approx(300 * dt)  # the clock is part of the state


def test_orientation_follows_a_free_spin():
    # a lone sphere spinning at w about z turns its quaternion to (cos(w t/2), 0, 0, sin(w t/2))
    spec = Specimen([[0, 0, 0]], [1e-3], [[-1e-3] * 3, [1e-3] * 3])
    dem = DemMechanics(spec, options={"damping": 0.0})
    dem.initialize(None, FieldStore())
    dem.angular_velocities[0] = [0, 0, 10.0]
    for _ in range(100):
        dem.step(1e-3)
    np.testing.assert_allclose(dem.orientations[0], [np.cos(0.5), 0, 0, np.sin(0.5)], atol=1e-12)


def test_thermal_radius_and_fluid_force_are_read():
    spec = Specimen([[0, 0, 0]], [1e-3], [[-1e-3] * 3, [1e-3] * 3])
    dem = DemMechanics(spec, options={"thermal_expansion": True, "fluid_forces": True, "damping": 0.0})
    fields = FieldStore()
    fields.set_size("particle", 1)
    fields["particle.temperature"] = [300.0]
    dem.initialize(None, fields)
    dem.receive(fields)  # the initial exchange: T_ref = the first received temperature
    fields["particle.temperature"] = [310.0]
    fields["particle.fluid_force"] = [[1e-3, 0, 0]]
    dem.receive(fields)
    dem.step(1e-4)
    dem.publish(fields)
    assert fields["particle.radius"][0] == pytest.approx(1e-3 * (1 + 1e-5 * 10))  # r0 (1 + beta dT)
    assert fields["particle.velocity"][0, 0] == pytest.approx(1e-3 / dem.masses[0] * 1e-4)  # F dt / m


def test_gravity_and_fixed_layer():
    # a bonded column under gravity on a fixed bottom layer settles; the stress is compressive in z
    spec = random_packing([3e-3, 3e-3, 6e-3], (0.4e-3, 0.6e-3), porosity=0.35, overlap=0.4, seed=7)
    dem = DemMechanics(spec, options={"gravity": [0, 0, -9.81], "damping": 0.3,
                                      "boundaries": [{"region": "zmin", "kind": "fixed"}]})
    fields = FieldStore()
    dem.initialize(None, fields)
    bottom = dem.groups["zmin"]
    dt = dem.max_dt()
    for _ in range(3000):
        dem.step(dt)
    dem.publish(fields)
    assert np.all(dem.velocities[bottom] == 0) and np.all(dem.positions[bottom] == spec.positions[bottom])
    # the fixed layer carries the weight of the free spheres bonded to it (a sphere that no bond
    # holds falls freely; one held by a single bond rolls about it, as there are no contact moments,
    # which a dense packing does not have); 1 %: after 3,000 steps at alpha_d = 0.3 the column has settled
    n = spec.n_particles
    graph = coo_matrix((np.ones(len(spec.bonds)), (spec.bonds[:, 0], spec.bonds[:, 1])), shape=(n, n))
    _, label = connected_components(graph, directed=False)
    carried = np.isin(label, label[bottom]) & ~np.isin(np.arange(n), bottom)
    assert dem.group_force("zmin")[2] == pytest.approx(-dem.masses[carried].sum() * 9.81, rel=1e-2)
    assert fields["assembly.stress"][2, 2] < 0


def test_reference_temperature_is_the_first_received_one(specimen):
    """Contract, initial exchange: with no reference_temperature option T_ref is what the first
    receive sees, so the radii are r0 at the initial exchange however warm the specimen is."""
    dem = DemMechanics(specimen, options={"thermal_expansion": True})
    fields = FieldStore()
    dem.initialize(None, fields)  # reads nothing: no temperature published yet
    fields["particle.temperature"] = np.full(specimen.n_particles, 333.16)
    dem.receive(fields)
    np.testing.assert_array_equal(dem.radii, specimen.radii)  # no swelling at the first exchange
    fields["particle.temperature"] = np.full(specimen.n_particles, 343.16)
    dem.receive(fields)
    np.testing.assert_allclose(dem.radii, specimen.radii * (1 + Material().thermal_expansion * 10), rtol=1e-12)  # r0 (1 + beta dT), round-off
    fixed = DemMechanics(specimen, options={"thermal_expansion": True, "reference_temperature": 293.15})
    fixed.initialize(None, fields)
    fixed.receive(fields)  # an explicit option wins over the first received value
    np.testing.assert_allclose(fixed.radii, specimen.radii * (1 + Material().thermal_expansion * (343.16 - 293.15)), rtol=1e-12)  # round-off only


def test_non_finite_force_or_motion_fails_the_step_and_keeps_the_state(specimen):
    """Contract: StepFailed, one sentence naming the particle, and the state as before the step."""
    from cosim.component import StepFailed
    from cosim.testing import states_equal

    dem = DemMechanics(specimen, options={"fluid_forces": True})
    fields = FieldStore()
    dem.initialize(None, fields)
    force = np.zeros((specimen.n_particles, 3))
    force[7, 1] = np.nan
    fields["particle.fluid_force"] = force
    dem.receive(fields)
    before = dem.save_state()
    with pytest.raises(StepFailed, match=r"^mechanics.dem: the external force on particle 7 is not finite"):
        dem.step(dem.max_dt())
    assert states_equal(before, dem.save_state()) is None
    force[7, 1] = 0.0
    fields["particle.fluid_force"] = force
    dem.receive(fields)
    dem._v[7, 2] = np.nan  # a corrupted velocity (white box): the step drives the position to NaN
    before = dem.save_state()
    with pytest.raises(StepFailed, match=r"^mechanics.dem: particle \d+ has a non-finite position"):
        dem.step(dem.max_dt())
    assert states_equal(before, dem.save_state()) is None


def test_undoing_a_step_replays_the_good_ones_bit_identically(specimen):
    """The DEM undoes a failed step by restoring its snapshot of the macro step's first step and
    replaying the good steps after it (no copy at every step): the result is the state before."""
    from cosim.testing import states_equal

    dem = DemMechanics(specimen, options={"boundaries": [{"region": "zmax", "kind": "velocity", "velocity": [0, 0, 0.5]}]})
    dem.initialize(None, FieldStore())
    dem.receive(FieldStore())
    dt = dem.max_dt()
    for _ in range(5):
        dem.step(dt)
    before = dem.save_state()
    dem.step(dt)
    dem._replay[1].pop()  # as if this step had failed its check (a failed step is not listed as good)
    dem._undo_last_step()
    assert states_equal(before, dem.save_state()) is None


def test_the_published_stress_is_love_webers_sum_of_the_pair_forces():
    """The compiled pair sum (contact_law.pair_stress_sum, what publish uses) against the array formula
    love_weber_stress(branch, fn n + shear, V) (sigma = -1/V sum f (x) l) on random pairs."""
    from solvers.mechanics.dem.contact_law import love_weber_stress, pair_stress_sum

    rng = np.random.default_rng(5)
    x = rng.uniform(0.0, 1e-2, (50, 3))
    pi, pj = rng.integers(0, 50, 400), rng.integers(0, 50, 400)
    keep = pi != pj
    pi, pj = pi[keep], pj[keep]
    fn, shear = rng.uniform(-1.0, 1.0, len(pi)), rng.uniform(-0.3, 0.3, (len(pi), 3))
    branch = x[pj] - x[pi]
    expected = love_weber_stress(branch, fn[:, None] * branch / np.linalg.norm(branch, axis=1)[:, None] + shear, 2e-6)
    # the two sum ~400 terms in different orders (round-off ~1e-14 of the largest entry); 1e-12 of it is far
    # below what a sign or a factor in the pair forces changes (order 1)
    np.testing.assert_allclose(-pair_stress_sum(x, pi, pj, fn, shear) / 2e-6, expected,
                               rtol=0, atol=1e-12 * np.abs(expected).max())
