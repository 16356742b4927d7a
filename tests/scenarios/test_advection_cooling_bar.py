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
    """The shrunk scene booked by :class:`scenarios.balance.BalanceMonitor`. The unlimited
    non-orthogonal correction and the direct solver: with the monotone limiter the conduction
    through the held faces is the limiter's internal face weights (not observable from outside),
    and an iterative solve leaves a residual of 1e-10 of the right-hand side, ~1e-8 of the
    energy change here."""
    from scenarios.balance import BalanceMonitor

    scene = load_scene(SCENE, SHRUNK + ["thermal.correction_limiter=none", "thermal.linear_solver=direct"])
    run, coupler = build(scene)
    coupler.initialize()
    monitor = BalanceMonitor(coupler).attach()
    execute(scene, run, coupler, tmp_path_factory.mktemp("balance") / "balance.h5", progress=monitor.on_step)
    return monitor.result()


def test_mass_per_phase_of_the_whole_network_balances(balances):
    # stored change of the pore masses = -(boundary mass fluxes x macro step) summed (measured 3e-13:
    # the network's commit makes each connected part's total exactly the conservative one)
    liquid, gas = balances["liquid"], balances["gas"]
    assert liquid.boundary > 0 and liquid.relative < 1e-10  # water enters: cooling contracts it
    assert gas.stored == gas.boundary == 0.0  # single phase: no gas


def test_energy_of_the_whole_specimen_balances(balances):
    """Stored change of sum C T = conduction through the faces + enthalpy in - out, to the terms the
    operator splitting leaves (scenarios/balance.py): measured 1.26e-4 relative, all of it the
    accumulation booked at T^{n+1} against the capacity change booked at T^n (c_p dM dT)."""
    e = balances["energy"]
    parts = e.parts
    assert e.boundary < 0 and e.stored < 0  # the bar cools
    # the thermal step itself closes on the fluxes booked (LU round-off; measured 7e-14)
    assert abs(parts["step"]) < 1e-10 * e.scale
    # the pore masses change by the net inflow of the fluxes thermal advected with, to the network's
    # Newton tolerance (measured 1.7e-9; E(0) booked with thermal's first pore water, 998 instead of
    # the settled 992 kg/m^3, made it 5.5e-2)
    assert abs(parts["mismatch"]) < 1e-8 * e.scale
    # that first pore water: the network published its state at 293.15 K before it settled at thermal's
    # 323.16 K (measured -4.07 J: 0.6% of the water's heat capacity at ~323 K)
    assert -0.1 < parts["initial_exchange"] / e.scale < -0.01
    # nothing else: the residual is the three named parts to round-off
    assert abs(e.residual - parts["step"] - parts["lag"] - parts["mismatch"]) < 1e-10 * e.scale
    # the splitting lag is c_p dM dT per step: small but not round-off (measured 1.26e-4)
    assert 1e-6 < parts["lag"] / e.scale < 1e-3
