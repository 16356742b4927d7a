"""The §4 thermal contraction scene, shrunk: a 8 x 8 x 16 mm bar of the same packing rule, 0.4 s.

scenarios/thermal_contraction_bar.toml in its heat-flux reading (ends cooled by 9.30e4 W/m^2 each,
the DEM in thermal sub-increments: the scene's commented alternative, set here) with a
shorter bar (about 150 spheres), a coarser mesh and 0.4 s of cooling: the mean cooling rate of a
flux-cooled bar is 2 q / (rho c L) = 7.2 K/s on 16 mm, so its mean cooling passes the fixed-end
crack drop T / (2 E_c beta) = 1.42 K at ~0.2 s. What is checked, from the physics:
- the bar cracks, in tension (broken bonds between free spheres, tension not shear);
- the crack's pores lose pressure: below the initial 0.1 MPa and below the median pore (the paper's
  mechanism: the opening crack adds pore volume that the gas fills; see the test for its status);
- each phase's mass of the whole coupled run (pores closed to flow on every face, remeshes remapped
  conservatively) is conserved to 1e-10 relative;
- the quasi-static DEM converged at every macro step (unbalanced-force ratio below the tolerance
  in every thermal sub-increment; loose spheres of the crack held, ``mechanics.rattler_contacts``).
The energy balance of the shrunk scene, both readings, is tests/scenarios/test_thermal_contraction_balance.py.
"""

from pathlib import Path

import numpy as np
import pytest

from cosim.mesh.shared_mesh import SOLID
from scenarios.thermal_contraction_bar import end_layer_spheres, macro_crack, run_coupled

SCENE = Path(__file__).resolve().parents[2] / "scenarios" / "thermal_contraction_bar.toml"
# the scene's own reading: ends held at 333.16 K (the remesh test below runs it)
HELD_ENDS = [f'thermal.boundary.{face}={{ kind = "temperature", value = 333.16 }}' for face in ("zmin", "zmax")]
# the heat-flux reading of Fig. 7 (the scene's commented alternative; the shrunk bar runs it to 0.4 s)
FLUX_ENDS = [*(f'thermal.boundary.{face}={{ kind = "flux", value = -9.30e4 }}' for face in ("zmin", "zmax")),
             "mechanics.thermal_increment=1e-4"]
SHRUNK = ["specimen.size=[0.008, 0.008, 0.016]", "mesh.resolution=8", "time.end=0.4", "coupling.dt_max=0.02",
          *FLUX_ENDS]


@pytest.fixture(scope="module")
def cracked():
    masses, relaxations = [], []

    def on_step(c, record):
        masses.append(next(x for x in c.components if x.name == "hydraulics").total_masses())
        if record is not None:
            mech = next(x for x in c.components if x.name == "mechanics")
            relaxations.append((mech.last_iterations, mech.last_unbalanced))

    c = run_coupled(SCENE, SHRUNK, on_step, lambda c: on_step(c, None))
    mech = next(x for x in c.components if x.name == "mechanics")
    hyd = next(x for x in c.components if x.name == "hydraulics")
    return c, mech, hyd, masses, relaxations


def test_the_bar_cracks_in_tension(cracked):
    c, mech, *_ = cracked
    x0, r0 = mech._x0, mech._r0
    bonds = np.sort(np.column_stack([mech._pi, mech._pj])[: mech.n_bonds][np.argsort(mech._bond_slot)], axis=1)
    state = mech.bond_state
    ends = end_layer_spheres(x0[:, 2], r0, c.mesh.box[0][2], c.mesh.box[1][2])
    free = ~(ends[bonds[:, 0]] & ends[bonds[:, 1]])
    tension, shear = np.count_nonzero(free & (state == 1)), np.count_nonzero(free & (state == 2))
    # a crack across the bar breaks at least one bond per sphere of a cross-section (~10 here)
    assert tension >= 5, (tension, shear)
    assert tension > 3 * shear, (tension, shear)  # tension-driven: a few shear breaks at the crack tip at most


@pytest.mark.xfail(strict=True, reason="not reproduced at 0.4 s: the crack window has added "
                   "almost no pore volume yet (the whole pore space +0.11%, its gas +2.0%), so its pores drop with the "
                   "rest (volume mean 97.43 kPa against a median of 97.30 kPa, either hydraulics.pressure_force); the paper's drop to 0.0116 MPa needs the "
                   "window's gas volume x 8.6 (Boyle), a crack opening of ~0.18 mm here against the bar's whole thermal "
                   "contraction beta dT L = 39 um at 0.4 s; see docs/paper_comparison.md §4")
def test_the_crack_pores_lose_pressure(cracked):
    c, mech, hyd, *_ = cracked
    bonds = np.sort(np.column_stack([mech._pi, mech._pj])[: mech.n_bonds][np.argsort(mech._bond_slot)], axis=1)
    crack = macro_crack(bonds, mech._x0, mech._r0, mech.bond_state[None, :], np.array([c.time]), c.mesh.box)
    z = c.mesh.centroids[c.mesh.fluid_cells, 2]
    zone = np.abs(z - crack["z"]) <= crack["width"] / 2
    p, v = hyd.pressure, hyd.volume
    assert np.any(zone)
    # the crack opens pore volume in a closed bar: its pores fall below the start and drop SEPARATELY,
    # by more than twice the median pore's drop (cooling and the spheres' shrink lower every pore a
    # little, the colder ends more; factor 2: a drop of its own, not the bar's spread)
    zone_mean = np.average(p[zone], weights=v[zone])
    assert 1e5 - zone_mean > 2 * (1e5 - np.median(p)), (zone_mean, np.median(p))


def test_each_phase_mass_is_conserved(cracked):
    masses = cracked[3]
    m = np.array(masses)
    # 1e-10 relative: closed faces, flux-form balances and conservative remaps (round-off ~1e-15 per step)
    assert np.abs(m[:, 0] / m[0, 0] - 1).max() < 1e-10
    assert np.abs(m[:, 1] / m[0, 1] - 1).max() < 1e-10


def test_the_dem_converged_at_every_step(cracked):
    c, mech, _, _, relaxations = cracked
    assert len(relaxations) == len(c.records) and relaxations
    iterations, ratio = np.array(relaxations).T
    # an unconverged relaxation now fails the step (StepFailed) instead of being carried on from
    assert np.all(ratio < mech.options.tolerance), ratio.max()
    assert np.all(iterations > 0)  # every step relaxed (a sub-increment that missed the tolerance raises StepFailed)


def held_bar_cooled_2ms():
    """The shrunk bar with its ends held at 333.16 K (the scene's reading) cooled 2 ms: the coupler,
    its thermal component and the cell temperatures then."""
    from cosim.run import build
    from cosim.scene import load_scene

    scene = load_scene(SCENE, [*SHRUNK[:2], *HELD_ENDS, "time.end=0.002"])
    _, c = build(scene)
    c.initialize()
    c.run(0.002)
    th = next(x for x in c.components if x.name == "thermal")
    th._refresh()
    return c, th, th.cell_temperature()


def _sphere_capacity(th, n):
    """Per sphere, the heat capacity of its solid cells [J/K]."""
    m = th.mesh
    solid = m.cell_kind == SOLID
    return np.bincount(m.cell_particle[solid], weights=(th.rho_c * m.volumes)[solid], minlength=n)


def _has_cells(mesh, n):
    return np.bincount(mesh.cell_particle[mesh.cell_kind == SOLID], minlength=n) > 0


def test_a_remesh_keeps_every_sphere_heat_and_every_temperature_in_range():
    """The shrunk bar with its ends held at 333.16 K (the scene's reading) cooled 2 ms (steep
    profiles at the held ends), then remeshed: each sphere keeps its
    heat and capacity, so its mean temperature; once the network's remapped pore state has come, the
    total energy is the old one and every cell is within the old range. (A global correction of the
    remesh's 0.1% interim capacity mismatch over the cells with headroom raised the coldest sphere of
    the 50 mm bar by 16 K at one remesh and made the dynamic DEM explode.)"""
    c, th, t_old = held_bar_cooled_2ms()
    n = c.fields.size("particle")
    sphere_old = c.mesh.cell_to_particle_mean(t_old, n)
    cap_old, had = _sphere_capacity(th, n), _has_cells(c.mesh, n)
    energy = th.energy()
    c._remesh(c.time)
    th.receive(c.fields)  # the network's remapped state (published by the remesh)
    th._refresh()
    t_new = th.cell_temperature()
    sphere_new = c.mesh.cell_to_particle_mean(t_new, n)
    cap_new, has = _sphere_capacity(th, n), _has_cells(c.mesh, n)
    assert t_old.max() - t_old.min() > 20.0  # the case: a steep profile at the held ends
    assert th.energy() == pytest.approx(energy, rel=1e-12)  # kept by body, round-off of sums over ~2k cells
    # a sphere in both meshes keeps its heat and capacity, so its temperature, unless it was handed the
    # heat and capacity of a sphere that lost all its cells (capacity grown beyond round-off: then it
    # mixes with it, and lies between its own and the lost spheres' old temperatures)
    lost = had & ~has
    handed = had & has & (cap_new > cap_old * (1 + 1e-12))  # 1e-12: round-off of the capacity sums
    kept = had & has & ~handed
    assert np.count_nonzero(kept) > n // 2, (np.count_nonzero(kept), np.count_nonzero(handed), n)  # not vacuous: most spheres (126 of 143 measured)
    moved = np.abs(sphere_new - sphere_old)[kept]
    assert moved.max() < 1e-9, np.sort(moved)[-5:]  # round-off of T ~ 370 K
    if np.any(handed):
        lo = np.minimum(sphere_old[handed], sphere_old[lost].min())
        hi = np.maximum(sphere_old[handed], sphere_old[lost].max())
        assert np.all(sphere_new[handed] >= lo - 1e-9) and np.all(sphere_new[handed] <= hi + 1e-9)
    slack = 1e-9 * t_old.max()  # round-off of the fits
    assert t_new.min() >= t_old.min() - slack and t_new.max() <= t_old.max() + slack, (t_new.min(), t_new.max())


def test_repeated_remeshes_keep_every_sphere_temperature_in_range():
    """The same 2 ms held-ends bar remeshed three times (each remesh another mesh of the same packing):
    small cut spheres have cells in one mesh and none in the next, so in one remesh some sphere loses
    all its cells while another that had none gains some. The gaining sphere holds only the placeholder
    capacity (solvers/thermal/remesh.py ``_NO_CAPACITY``); its temperature, which the DEM turns into its
    radius, must be its cells' overlap temperature, not 0 K (measured before the fix: 0 K at the second
    remesh, a sphere that would shrink by beta T = 31%)."""
    c, th, t_old = held_bar_cooled_2ms()
    slack = 1e-9 * t_old.max()  # round-off of the fits
    for _ in range(3):
        c._remesh(c.time)
        th.receive(c.fields)  # the network's remapped state (published by the remesh)
        th._refresh()
        th.publish(c.fields)
        t_cell, t_sphere = th.cell_temperature(), np.asarray(c.fields["particle.temperature"])
        # a remesh moves no material: every cell and sphere within the range before the remeshes
        assert t_cell.min() >= t_old.min() - slack and t_cell.max() <= t_old.max() + slack, (t_cell.min(), t_cell.max())
        assert t_sphere.min() >= t_old.min() - slack and t_sphere.max() <= t_old.max() + slack, t_sphere.min()
