"""Verification of the bonded DEM against closed-form results (DESIGN.md §3, issue 4 item 5).

Each test states where its expected value comes from and why its tolerance is what it is.
Material constants are the concrete-like defaults of :class:`cosim.materials.Material`.
"""

import numpy as np
import pytest

from cosim.fields import FieldStore
from cosim.materials import Material
from cosim.specimen import Specimen, random_packing
from solvers.mechanics.dem import DemMechanics
from solvers.mechanics.dem.contact_law import contact_duration, restitution_coefficient

MAT = Material()
R = 1.0e-3  # [m]


def pair_specimen(ra, rb, distance, bonded):
    x = np.array([[0.0, 0.0, 0.0], [distance, 0.0, 0.0]])
    r = np.array([ra, rb])
    box = [[-ra, -2 * rb, -2 * rb], [distance + rb, 2 * rb, 2 * rb]]
    return Specimen(x, r, box, [[0, 1]] if bonded else np.zeros((0, 2)))


def mass(r):
    return MAT.density * 4.0 / 3.0 * np.pi * r**3


# --- two-sphere collision -----------------------------------------------------------------------

def collide(damping, steps_per_contact=2000):
    """Head-on collision of two equal free spheres in their centre-of-mass frame; returns the
    measured contact duration, the restitution coefficient and the expected duration."""
    v0 = 0.1  # [m/s] each, towards the other
    dem = DemMechanics(pair_specimen(R, R, 2 * R + 1e-9, bonded=False), options={"damping": damping})
    dem.initialize(None, FieldStore())
    dem.velocities[:, 0] = [v0, -v0]
    kn = MAT.young_modulus * R  # E_c 2 Ra Rb / (Ra + Rb) with Ra = Rb
    m_eff = mass(R) / 2
    expected = contact_duration(m_eff, kn, damping)
    dt = np.pi * np.sqrt(m_eff / kn) / steps_per_contact
    in_contact = 0
    touched = False
    for _ in range(4 * steps_per_contact):
        dem.step(dt)
        if dem._fn[0] > 0:
            in_contact += 1
            touched = True
        elif touched:
            break
    e = (dem.velocities[0, 0] - dem.velocities[1, 0]) / (-2 * v0)
    return in_contact * dt, e, expected


def test_collision_duration_without_damping():
    # expected: half a period of the two-body spring, pi sqrt(m_eff/kn) (linear contact, m_eff = m/2)
    duration, e, expected = collide(0.0)
    assert expected == pytest.approx(np.pi * np.sqrt(mass(R) / 2 / (MAT.young_modulus * R)))
    assert duration == pytest.approx(expected, rel=2e-3)  # one step in 2000 (contact start/end inside a step)
    assert e == pytest.approx(1.0, abs=2e-3)  # leapfrog is symplectic: no loss beyond the step resolution


def test_collision_restitution_with_local_damping():
    # expected: e = sqrt((1 - a)/(1 + a)) (derivation in contact_law.restitution_coefficient), 0.92296
    # at a = 0.08; duration = quarter periods with stiffness k(1+a) in approach and k(1-a) in rebound
    duration, e, expected = collide(0.08)
    assert restitution_coefficient(0.08) == pytest.approx(0.92296, abs=5e-6)
    assert e == pytest.approx(0.92296, rel=2e-3)  # the sign switch at the turning point is resolved to one step in 2000
    assert duration == pytest.approx(expected, rel=2e-3)  # as above


# --- energy without damping ---------------------------------------------------------------------

def test_energy_conserved_without_damping():
    """A small bonded cluster, random velocities and spins, no damping: kinetic (translation and
    rotation, at the synchronous velocity (v(t-dt/2) + v(t+dt/2))/2) plus spring energy stays within
    1e-3 of its initial value over 10,000 steps at 0.1 x the critical step (issue 4)."""
    spec = random_packing([3e-3, 3e-3, 3e-3], (0.4e-3, 0.6e-3), n=24, overlap=0.3, seed=3)
    assert len(spec.bonds) > 20
    dem = DemMechanics(spec, options={"damping": 0.0})
    dem.initialize(None, FieldStore())
    rng = np.random.default_rng(0)
    dem.velocities[:] = rng.normal(scale=0.05, size=(spec.n_particles, 3))
    dem.angular_velocities[:] = rng.normal(scale=0.05 / 0.5e-3, size=(spec.n_particles, 3))
    dt = 0.1 * dem.critical_time_step()
    energies = []
    for _ in range(10_000):
        v_before, w_before = dem.velocities.copy(), dem.angular_velocities.copy()
        dem.step(dt)
        v_mid = 0.5 * (v_before + dem.velocities)
        w_mid = 0.5 * (w_before + dem.angular_velocities)
        energies.append(dem.kinetic_energy(v_mid, w_mid) + dem.elastic_energy())
    energies = np.array(energies)
    assert dem.broken_bond_counts() == (0, 0)
    assert dem.elastic_energy() > 0.1 * energies[0]  # energy really moves between springs and masses
    assert np.max(np.abs(energies / energies[0] - 1)) < 1e-3  # issue 4's bound


# --- bond strength: pull and shear ------------------------------------------------------------

def kinematic_pair(ra, rb, overlap):
    """Sphere 0 fixed, sphere 1 moved at a prescribed velocity; the bond is stress-free initially."""
    spec = pair_specimen(ra, rb, ra + rb - overlap, bonded=True)
    dem = DemMechanics(spec, options={"boundaries": [
        {"indices": [0], "kind": "fixed", "name": "anchor"},
        {"indices": [1], "kind": "velocity", "name": "grip"}]})
    dem.initialize(None, FieldStore())
    return dem


def test_pull_breaks_at_tensile_strength():
    # expected: Fn_max = T Rmin^2 (DESIGN.md §1), Rmin = the smaller radius
    ra, rb = 1.0e-3, 1.5e-3
    dem = kinematic_pair(ra, rb, 0.2 * ra)
    kn = MAT.young_modulus * 2 * ra * rb / (ra + rb)
    strength = MAT.tensile_strength * ra**2
    dt, steps = 1e-6, 2000
    dem.set_boundary_velocity("grip", [strength / kn / (steps * dt), 0, 0])  # break after ~2000 steps
    last = 0.0
    for k in range(3 * steps):
        dem.step(dt)
        if dem.bond_state[0] != 0:
            break
        last = -dem.bond_forces()[0][0]
    assert dem.bond_state[0] == 1  # cause recorded: tension
    assert dem.bond_break_time[0] == pytest.approx(k * dt)  # time stamped at the breaking step
    assert last == pytest.approx(strength, rel=1e-2)  # issue's 1 %; one step is 0.05 % of the strength
    assert dem.broken_bond_counts() == (1, 0)
    # the broken pair keeps its reference overlap: pushed back to its initial distance it feels no
    # force, and repels only for overlap beyond the initial one (DESIGN.md §1)
    dem.positions[1, 0] = ra + rb - 0.2 * ra
    dem.set_boundary_velocity("grip", [0, 0, 0])
    dem.step(dt)
    assert dem.bond_forces()[0][0] == 0.0
    dem.positions[1, 0] -= 1e-7
    dem.step(dt)
    assert dem.bond_forces()[0][0] == pytest.approx(kn * 1e-7, rel=1e-6)
    assert dem.bond_state[0] == 1  # never re-bonds


def test_shear_breaks_at_cohesion_plus_friction():
    # expected: Fs_max = C Rmin^2 + mu Fn with mu = tan(friction angle) (DESIGN.md §1)
    dem = kinematic_pair(R, R, 0.2 * R)
    kn, ks = MAT.young_modulus * R, MAT.stiffness_ratio * MAT.young_modulus * R
    mu = np.tan(np.radians(MAT.friction_angle))
    dt = 1e-6
    # 1) compress to Fn = 50 N in 100 steps
    dem.set_boundary_velocity("grip", [-50.0 / kn / (100 * dt), 0, 0])
    for _ in range(100):
        dem.step(dt)
    dem.set_boundary_velocity("grip", [0, 0, 0])
    dem.step(dt)  # forces are evaluated at the start of a step: one more to see the last increment
    fn, _ = dem.bond_forces()
    assert fn[0] == pytest.approx(50.0, rel=1e-9)
    # 2) shear sideways, ~2000 steps to the strength
    dem.set_boundary_velocity("grip", [0, (MAT.cohesion * R**2 + mu * 50) / ks / (2000 * dt), 0])
    for _ in range(6000):
        fn, fs = dem.bond_forces()
        dem.step(dt)
        if dem.bond_state[0] != 0:
            break
    assert dem.bond_state[0] == 2  # cause recorded: shear
    strength = MAT.cohesion * R**2 + mu * fn[0]  # at the last intact step (the normal force drifts as it shears)
    assert np.linalg.norm(fs[0]) == pytest.approx(strength, rel=1e-2)  # issue's 1 %; a step is 0.05 %
    assert 30 < fn[0] < 50  # still compressed: the friction term was active
    fn_after, fs_after = dem.bond_forces()
    assert np.linalg.norm(fs_after[0]) == pytest.approx(mu * fn_after[0], rel=1e-9)  # Coulomb sliding after the break


# --- fixed-end chain cooled until it cracks -----------------------------------------------------

SPACING = 1.8  # centre distance / R of the chain below


def cooled_chain(mode, profile, reference="expanding"):
    """A chain of 8 equal bonded spheres along x, both ends fixed, cooled with the temperature drop
    ``mean_drop * profile``; returns the mean drop (over the bonds' spheres) at the first crack."""
    n = 8
    x = np.zeros((n, 3))
    x[:, 0] = np.arange(n) * SPACING * R  # 20 % initial overlap, stress-free
    spec = Specimen(x, np.full(n, R), [[-R, -R, -R], [x[-1, 0] + R, R, R]], [[k, k + 1] for k in range(n - 1)])
    dem = DemMechanics(spec, options={"mode": mode, "thermal_expansion": True, "bond_reference": reference, "boundaries": [
        {"region": "xmin", "thickness": 0.5 * R, "kind": "fixed"},
        {"region": "xmax", "thickness": 0.5 * R, "kind": "fixed"}]})
    assert [len(g) for g in dem.groups.values()] == [1, 1]
    fields = FieldStore()
    fields.set_size("particle", n)
    fields["particle.temperature"] = np.full(n, 293.15)
    dem.initialize(None, fields)
    dem.receive(fields)  # the initial exchange: T_ref = 293.15 K
    dt = dem.max_dt() if mode == "dynamic" else 1.0
    rate = 118.0 / 20_000 if mode == "dynamic" else 0.25  # [K per step]: 20,000 dynamic steps to the crack
    drop = 0.0
    while dem.broken_bond_counts() == (0, 0):
        drop += rate
        fields["particle.temperature"] = 293.15 - drop * profile
        dem.receive(fields)
        dem.step(dt)
        assert drop < 200, "the chain never cracked"
    return drop - 0.5 * rate


# uniform, and a profile whose mean over the bonds' end spheres is 1 (interior spheres move then)
PROFILES = {"uniform": np.ones(8), "graded": np.linspace(0.6, 1.4, 8)}


@pytest.mark.parametrize("profile", PROFILES)
@pytest.mark.parametrize("mode", ["dynamic", "quasi_static"])
def test_fixed_end_chain_cracks_at_thermal_strength(mode, profile):
    """Expected: the bonds of a chain with fixed ends carry one force (series springs). Bond k's
    overlap falls by beta R (dT_k + dT_k+1) as the radii shrink and its rest overlap u0 = (2 - 1.8) R
    by beta u0 dT (mechanics.bond_reference = "expanding"), so its stretch is beta d0 dT over the
    centre distance d0 = 1.8 R, the thermal strain of the bond's length; the force
    kn beta d0 dT_mean = 1.8 E_c beta R^2 dT_mean with kn = E_c R reaches T R^2 at
    dT_mean = T / (1.8 E_c beta) = 131.3 K for the defaults."""
    expected = MAT.tensile_strength / (SPACING * MAT.young_modulus * MAT.thermal_expansion)
    drop = cooled_chain(mode, PROFILES[profile])
    # 5 % (issue 4); the shrinking radii themselves lower kn and Rmin^2 by ~0.1 %
    assert drop == pytest.approx(expected, rel=5e-2)
    assert drop == pytest.approx(expected, rel=1e-2)  # what is actually reached (also reported)


@pytest.mark.parametrize("mode", ["dynamic", "quasi_static"])
def test_fixed_end_chain_with_the_fixed_reference(mode):
    """With the rest overlap kept as built (mechanics.bond_reference = "fixed") only the radii shrink:
    the stretch is beta (2 R) dT, the force 2 E_c beta R^2 dT, T R^2 at dT = T / (2 E_c beta) = 118.2 K
    (DESIGN.md §1 / §3), 10 % earlier than the expanding reference's 131.3 K."""
    expected = MAT.tensile_strength / (2 * MAT.young_modulus * MAT.thermal_expansion)
    drop = cooled_chain(mode, PROFILES["uniform"], reference="fixed")
    assert drop == pytest.approx(expected, rel=1e-2)  # as above: the radii's own ~0.1 % and the 0.25 K steps


def test_new_contact_is_frictional_only():
    """Two never-bonded spheres pressed together and slid: repulsion kn u from zero overlap, Coulomb
    sliding at |Fs| = mu Fn, and no force at all once apart (no cohesion: DESIGN.md §1)."""
    spec = pair_specimen(R, R, 2 * R + 1e-7, bonded=False)
    dem = DemMechanics(spec, options={"boundaries": [
        {"indices": [0], "kind": "fixed"}, {"indices": [1], "kind": "velocity", "name": "grip"}]})
    dem.initialize(None, FieldStore())
    kn, mu, dt = MAT.young_modulus * R, np.tan(np.radians(MAT.friction_angle)), 1e-6
    dem.set_boundary_velocity("grip", [-2e-7 / (100 * dt), 0, 0])  # close the 1e-7 gap, then 1e-7 overlap
    for _ in range(100):
        dem.step(dt)
    dem.set_boundary_velocity("grip", [0, 1e-7 / dt, 0])  # slide 5e-6 m, ~30 x the elastic shear range
    for _ in range(50):
        dem.step(dt)
    dem.set_boundary_velocity("grip", [0, 0, 0])
    dem.step(dt)  # forces at the final position
    fn, fs = dem._fn[0], np.linalg.norm(dem._shear[0])
    overlap = 2 * R - np.linalg.norm(dem.positions[1] - dem.positions[0])
    assert 0.9e-7 < overlap < 1e-7  # still pressed (the slide lifts the centres by ~6e-9 m)
    assert fn == pytest.approx(kn * overlap, rel=1e-9)  # kn u, reference overlap zero
    assert fs == pytest.approx(mu * fn, rel=1e-9)  # on the Coulomb limit after sliding
    dem.set_boundary_velocity("grip", [1e-6 / dt, 0, 0])
    for _ in range(5):
        dem.step(dt)
    assert dem._fn[0] == 0 and np.all(dem._shear[0] == 0)  # apart: nothing, not even a tensile pull
