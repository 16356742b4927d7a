"""The advection scene, shrunk (mesh resolution 8, 20 s in steps of 2 s): advection through the
contact-channel network cools the bar faster than diffusion alone, from the inflow end, and the
effect grows with the pressure drop.

Expected behaviour from the advection-diffusion equation: cold water entering at zmin carries
rho_w c_w u (T_in - T) into the bar, so the bar's heat content falls faster than by conduction
alone and the temperature profile shifts towards the outflow end; in the linear regime of a small
bar Péclet number the shift is proportional to the Darcy velocity, hence to the pressure drop.
"""

from pathlib import Path

import numpy as np
import pytest

from cosim.io import read_run
from cosim.run import build, execute
from cosim.scene import load_scene
from scenarios.advection_cooling_bar import analyse, diffusion_twin

SCENE = Path(__file__).resolve().parents[2] / "scenarios" / "advection_cooling_bar.toml"
SHRUNK = ["mesh.resolution=8", "time.end=20.0", "coupling.dt=2.0", "output.every=10", "output.postprocess=''"]


def _run(tmp, name, drop, advection=True):
    scene = load_scene(SCENE, SHRUNK + [f"hydraulics.boundary.zmin.value={1e5 + drop}"])
    if not advection:  # the report's own twin: the same scene with thermal advection off
        scene = diffusion_twin(scene)
    run, coupler = build(scene)
    execute(scene, run, coupler, tmp / f"{name}.h5")
    return scene, run.mesh, read_run(tmp / f"{name}.h5")["fields"]


@pytest.fixture(scope="module")
def runs(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("advection")
    scene, mesh, twin = _run(tmp, "twin", 0.9e6, advection=False)
    out = {"scene": scene, "mesh": mesh, "twin": twin}
    for drop in (0.45e6, 0.9e6):
        out[drop] = _run(tmp, f"adv{drop:g}", drop)[2]
    return out


def test_advection_cools_the_bar_faster_from_the_inflow_end(runs):
    mesh, twin, adv = runs["mesh"], runs["twin"]["cell.temperature"][-1], runs[0.9e6]["cell.temperature"][-1]
    bottom = mesh.centroids[:, 2] < 0.5 * mesh.box[1, 2]
    v = mesh.volumes
    # volume-mean temperatures of the inflow half: colder with advection (measured 0.03 K; 1e-3 K is
    # ten times the effect of the twin's slightly different pore-water density)
    assert np.dot(v[bottom], twin[bottom] - adv[bottom]) / v[bottom].sum() > 1e-3
    # the inflow at zmin and the outflow at zmax (boundary.mass_flux is positive out of the specimen)
    flux = runs[0.9e6]["boundary.mass_flux"][-1]
    assert flux[mesh.boundary_faces("zmin")].sum() < 0 < flux[mesh.boundary_faces("zmax")].sum()


def test_the_effect_grows_with_the_pressure_drop(runs):
    scene, mesh, twin = runs["scene"], runs["mesh"], runs["twin"]["cell.temperature"][-1]
    half, full = (analyse(mesh, runs[d], twin, scene) for d in (0.45e6, 0.9e6))
    # measured 0.051 and 0.094 K; through face channels alone (sealed pores) it would be ~1e-5 K
    assert half.centre_line_difference > 0.01
    # linear in the Darcy velocity at bar Péclet numbers << 1 (here ~0.06): doubling the drop
    # gives 1.6-2.2 times the velocity and the effect (measured 1.80 and 1.83)
    assert 1.6 < full.darcy_velocity / half.darcy_velocity < 2.2
    assert 1.6 < full.centre_line_difference / half.centre_line_difference < 2.2
    # the pressure falls from the inflow to the outflow end (the slices' volume means; at this coarse
    # mesh the pores sealed from the network go into tension as they cool, so no straight line)
    assert full.pressure_profile[0] > full.pressure_profile[len(full.pressure_profile) // 2] > full.pressure_profile[-1]


@pytest.fixture(scope="module")
def balances(tmp_path_factory):
    """The shrunk scene booked by :class:`scenarios.balance.BalanceMonitor`, with the scene's own
    thermal options (the monotone limiter's repair moves heat through interior faces only, so the
    held faces carry the high-order step's flux, which the time scheme publishes)."""
    from scenarios.balance import BalanceMonitor

    scene = load_scene(SCENE, SHRUNK)
    run, coupler = build(scene)
    coupler.initialize()
    monitor = BalanceMonitor(coupler).attach()
    execute(scene, run, coupler, tmp_path_factory.mktemp("balance") / "balance.h5", progress=monitor.on_step)
    return monitor


def test_mass_per_phase_of_the_whole_network_balances(balances):
    # stored change of the pore masses = -(boundary mass fluxes x macro step) summed (measured 3e-13:
    # the network's commit makes each connected part's total exactly the conservative one)
    liquid, gas = balances.result()["liquid"], balances.result()["gas"]
    assert liquid.boundary > 0 and liquid.relative < 1e-10  # water enters: cooling contracts it
    assert gas.stored == gas.boundary == 0.0  # single phase: no gas


def test_energy_of_the_whole_specimen_balances(balances):
    """Stored change of sum C T = conduction through the held faces + enthalpy in - out over the
    whole coupled run (scenarios/balance.py), to round-off: the thermal step's conservative form
    books the heat of the water the network moved into each pore at the temperature it is advected
    with (solvers/thermal/time_scheme.py). The temperature form of main left c_p dM dT per step
    (1.26e-4 relative)."""
    e = balances.result()["energy"]
    parts = e.parts
    assert e.boundary < 0 and e.stored < 0  # the bar cools
    # each step starts from the energy the last one ended with (the same capacities and temperatures:
    # exactly); the temperature form started from the new capacities (+1.0 J here)
    assert parts["outside_steps"] == 0.0
    # every step repaired (none by flux-corrected transport): the boundary faces' flux is the high-order step's
    assert balances.limited_steps == 0
    # the network is initialised at thermal's first temperatures: the pore water thermal starts from is
    # the network's (main published it at 293.15 K, 998 instead of 992 kg/m^3: -4.07 J)
    assert parts["initial_exchange"] == 0.0
    # the whole balance, to the round-off of the LU solves and their refinement (REFINE_RTOL 1e-13 of the
    # right-hand side, ~C T / dt, much larger than the heat exchanged per step; measured 3.6e-12)
    assert e.relative < 1e-10
    # the thermal step itself closes on the fluxes booked (the same round-off)
    assert abs(parts["step"]) < 1e-10 * e.scale
