"""The DEM's per-step exchange work in compiled passes: its max_dt (one kernel for the stiffness sums, the
critical step and the fastest particle) against the numpy form it replaced, and the undo of a failed step
from a snapshot that holds, rather than copies, what a step only replaces (the pair arrays of a rebuild)."""

import numpy as np
import pytest

from cosim.fields import FieldStore
from cosim.specimen import random_packing
from cosim.testing import states_equal
from solvers.mechanics.dem import DemMechanics
from solvers.mechanics.dem import kernels
from solvers.mechanics.dem.contact_law import critical_time_step


@pytest.fixture(scope="module")
def specimen():
    return random_packing([3e-3, 3e-3, 4e-3], (0.4e-3, 0.6e-3), n=30, overlap=0.3, seed=5)


def _pulled(specimen, speed, steps):
    dem = DemMechanics(specimen, options={"boundaries": [
        {"region": "zmin", "kind": "fixed"}, {"region": "zmax", "kind": "velocity", "velocity": [0, 0, speed]}]})
    dem.initialize(None, FieldStore())
    dem.receive(FieldStore())
    dt = dem.max_dt()
    for _ in range(steps):
        dem.step(dt)
    return dem, dt


def _numpy_max_dt(dem) -> float:
    """The former numpy form of DemMechanics.max_dt: stiffness sums, sqrt(m/K) over the free particles with
    K > 0 (contact_law.critical_time_step), and half the skin over the fastest particle's speed."""
    k_trans, k_rot = kernels.stiffness_sums(dem._pi, dem._pj, dem._state, dem._u0, dem._props, dem._x, dem._r,
                                            dem._young, len(dem._r))
    free = dem._dof == 0
    dt = np.inf
    for mass, k in ((dem._mass, k_trans), (dem._inertia, k_rot)):
        sel = free & (k > 0)
        if np.any(sel):
            dt = min(dt, float(np.min(critical_time_step(mass[sel], k[sel]))))
    speed = float(np.sqrt(np.max(np.einsum("ij,ij->i", dem._v, dem._v), initial=0.0)))
    kinematic = 0.5 * dem._skin / speed if speed > 0 else np.inf
    return dem.options.safety * min(dt, kinematic)


def test_max_dt_is_the_numpy_forms_and_follows_a_broken_bond_and_the_stiffness(specimen):
    dem, _ = _pulled(specimen, 0.05, 20)
    assert np.abs(dem._v).max() > 0  # in motion: the kinematic part is evaluated too
    before = dem.max_dt()
    assert before == _numpy_max_dt(dem)  # the same operations in the same order: equal to the bit
    # the particle whose sqrt(m/K) is smallest loses its bonds and leaves its neighbours: its stiffness goes
    k_trans, _ = kernels.stiffness_sums(dem._pi, dem._pj, dem._state, dem._u0, dem._props, dem._x, dem._r,
                                        dem._young, len(dem._r))
    ratio = np.where((dem._dof == 0) & (k_trans > 0), dem._mass / np.maximum(k_trans, 1e-300), np.inf)
    stiffest = int(np.argmin(ratio))
    mine = (dem._pi == stiffest) | (dem._pj == stiffest)
    dem._state[mine & (dem._state == 0)] = 1
    dem._x[stiffest] += 1.0  # 1 m away: no pair of it presses
    broken = dem.max_dt()
    assert broken == _numpy_max_dt(dem) and broken >= before  # a stiffness removed cannot shorten the step
    assert broken != before  # and it was seen (nothing kept from before the break)
    critical = dem.critical_time_step()
    dem._young = dem._young * 4.0  # every kn and ks times 4 (exact in binary): sqrt(m/K) halves exactly
    assert dem.critical_time_step() == 0.5 * critical
    dem._inertia = dem._inertia * 1e-4  # (white box) the rotational bound sqrt(I/Kr) becomes the binding one
    assert dem.max_dt() == _numpy_max_dt(dem) and dem.critical_time_step() < 0.1 * critical


def test_a_failed_step_after_a_neighbour_rebuild_is_undone_to_the_bit(specimen):
    """The undo snapshot holds the pair arrays as they were; a rebuild within the macro step replaces them
    (new arrays), so the replay from the snapshot starts from the old list and rebuilds again."""
    dem, dt = _pulled(specimen, 20.0, 0)  # 20 m/s: the plate layer outruns half the skin in a few steps
    rebuilds = dem.rebuilds
    steps = 0
    while dem.rebuilds == rebuilds:
        dem.step(dt)
        steps += 1
        assert steps < 200, "no rebuild"
    assert len(dem._replay[1]) == steps  # one snapshot for the whole macro step, taken before the rebuild
    dem.step(dt)
    before = dem.save_state()
    dem.step(dt)
    dem._replay[1].pop()  # as if this step had failed its check
    dem._undo_last_step()
    assert states_equal(before, dem.save_state()) is None


def test_the_receive_passes_are_the_numpy_forms():
    """exchange.external_force and expanding_rest_overlaps against the numpy expressions they replaced
    (m g + F and u0_built (r_a + r_b) / (r0_a + r0_b) over the persistent pairs): the same operations, equal to the bit."""
    from solvers.mechanics.dem.exchange import expanding_rest_overlaps, external_force

    rng = np.random.default_rng(2)
    mass, gravity, fluid = rng.uniform(1e-6, 2e-6, 40), np.array([0.0, -1.0, -9.81]), rng.normal(size=(40, 3))
    assert np.array_equal(external_force(mass, gravity, fluid, np.empty((40, 3))),
                          mass[:, None] * gravity[None, :] + fluid)
    r0 = rng.uniform(4e-4, 6e-4, 40)
    radii = r0 * (1 + 1e-4 * rng.normal(size=40))
    pi, pj = rng.integers(0, 40, 90), rng.integers(0, 40, 90)
    u0_built = rng.uniform(0.0, 1e-4, 60)  # the first 60 pairs are persistent, the other 30 keep their u0
    u0 = rng.uniform(0.0, 1e-4, 90)
    expected = u0.copy()
    expected[:60] = u0_built * ((radii[pi[:60]] + radii[pj[:60]]) / (r0[pi[:60]] + r0[pj[:60]]))
    expanding_rest_overlaps(u0, u0_built, radii, pi, pj, r0[pi[:60]] + r0[pj[:60]])
    assert np.array_equal(u0, expected)
