"""A coupled run whose motion blows up stops with one sentence naming the DEM, not a crash in its neighbour search.

The blow-up (benchmarks/bench_coupled.py, "The sub-cycled case"): the pore pressures' forces on
the spheres drive modes that grow (the fluid force on a sphere is the pressure times the area of its
pore-solid faces, which is not the pore volumes' derivative with respect to the sphere's position),
and 100 DEM steps per macro step on a force held over the macro step make it grow faster. The
state stays finite while it grows (the coupler's non-finite check passes) and within the DEM's
sub-steps the spheres reach finite positions so large that scipy's cKDTree overflows in the
neighbour search (a ValueError, not a failed step). The DEM now refuses a step after which a sphere has
moved more than its neighbour skin since the list was built (more than half the skin in that one step:
contacts it crossed may be missing from the list).
"""

import numpy as np
import pytest

from cosim.component import StepFailed
from cosim.fields import FieldStore
from cosim.specimen import random_packing
from cosim.testing import states_equal
from solvers.mechanics.dem import DemMechanics
from tests.couplers.yade_like_scene import yade_like_scene


@pytest.fixture(scope="module")
def specimen():
    return random_packing([3e-3, 3e-3, 4e-3], (0.4e-3, 0.6e-3), n=30, overlap=0.3, seed=5)


def _pushed(specimen, force):
    dem = DemMechanics(specimen, options={"fluid_forces": True})
    fields = FieldStore()
    dem.initialize(None, fields)
    external = np.zeros((specimen.n_particles, 3))
    external[4, 0] = force
    fields["particle.fluid_force"] = external
    dem.receive(fields)
    return dem


def test_a_sphere_outrunning_the_skin_in_one_step_fails_the_step_and_keeps_the_state(specimen):
    """A force that moves a sphere by several skins in one step (from rest, leapfrog: a dt^2 = F dt^2 / m)."""
    probe = _pushed(specimen, 0.0)
    dt, skin, mass = probe.max_dt(), probe._skin, probe.masses[4]
    force = 5 * skin * mass / dt**2  # 5 skins in the first step, less Cundall's damping (0.08) and the bonds
    dem = _pushed(specimen, force)
    before = dem.save_state()
    with pytest.raises(StepFailed, match=r"^mechanics.dem: particle 4 moved .* m since the neighbour list was built"):
        dem.step(dt)
    assert states_equal(before, dem.save_state()) is None  # undone


def test_a_sphere_moving_less_than_half_the_skin_per_step_passes(specimen):
    """The same sphere pushed to at most 0.3 skins per step over 10 steps (1.65 skins in all, less the
    damping and the bonds): the list is rebuilt (displacement > half the skin) and no step fails (since
    the last build it moved at most half the skin plus one step's 0.3)."""
    probe = _pushed(specimen, 0.0)
    dt, skin, mass = probe.max_dt(), probe._skin, probe.masses[4]
    dem = _pushed(specimen, 0.03 * skin * mass / dt**2)  # v grows by 0.03 skin/dt per step: 0.3 skin/dt after 10
    rebuilds = dem.rebuilds
    for _ in range(10):
        dem.step(dt)
    assert dem.rebuilds > rebuilds  # the list was due: the check ran and let it pass


def test_a_particle_in_flight_limits_the_step_to_half_the_skin(specimen):
    """max_dt = safety x min(critical step, half the skin / the fastest speed) (DemMechanics.max_dt): a
    sphere at a speed covering the skin in a tenth of the critical step binds it; at rest it does not."""
    dem = _pushed(specimen, 0.0)
    at_rest, skin, safety = dem.max_dt(), dem._skin, dem.options.safety
    speed = 10 * skin / (at_rest / safety)
    dem._v[4] = [0.0, -0.6 * speed, 0.8 * speed]  # white box: the sphere in flight
    assert dem.max_dt() == pytest.approx(safety * 0.5 * skin / speed, rel=1e-12)  # the same products: round-off
    assert dem.max_dt() < at_rest / 10


def test_the_sub_cycled_benchmark_scene_stops_with_the_dem_named():
    """137 spheres, 100 DEM steps per macro step: before, the 10th macro step raised cKDTree's
    "Encountering floating point overflow" (ValueError); now the 8th fails with the DEM's sentence."""
    from cosim.build import build_coupler, build_run

    run = build_run(yade_like_scene(0.006, resolution=4))
    coupler = build_coupler(yade_like_scene(0.006, resolution=4), run)
    mechanics = next(c for c in run.components if c.name == "mechanics")
    coupler.initialize()
    coupler.dt = 100 * coupler.safety * mechanics.max_dt() * (1.0 - 1e-9)
    with pytest.raises(StepFailed, match=r"^mechanics.dem: particle \d+ moved .* the motion is unstable"):
        for _ in range(12):
            coupler.advance()
    assert np.isfinite(coupler.fields["particle.position"]).all()
