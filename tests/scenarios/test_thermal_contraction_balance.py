"""Mass per phase and energy of the whole §4 thermal contraction run, shrunk (8 x 8 x 16 mm, 10 ms, the
overrides of tests/scenarios/test_thermal_contraction_bar.py), booked by scenarios/balance.py's
:class:`BalanceMonitor`, for both end conditions of the scene: held ends (333.16 K) and heat-flux ends
(-9.30e4 W/m^2), set by overrides so that either reading of the toml is tested.

Expected from the balances (scenarios/balance.py, docs/coupling.md "Balances of a coupled run"):
- the network is closed on every face: each phase's mass stays the initial one, to round-off;
- the energy :math:`\\sum C T` changes by the heat through the ends (the thermal scheme's face fluxes at
  the held faces, q A at the flux faces) plus one source of the model: with ``thermal.advection = false``
  the mass the network moves between pores carries no heat, so :math:`\\sum C T` changes by
  :math:`\\sum_i \\sum_k c_{p,k} \\Delta m_{k,i} T_i` (booked from the network's pore masses, an
  independent record of the capacities thermal builds with the "mass" average). The moving mesh (each
  sphere keeps its heat, each pore its fluid's) and the steps themselves add round-off only.
"""

from pathlib import Path

import pytest

from scenarios.balance import BalanceMonitor
from scenarios.thermal_contraction_bar import run_coupled

SCENE = Path(__file__).resolve().parents[2] / "scenarios" / "thermal_contraction_bar.toml"
SHRUNK = ["specimen.size=[0.008, 0.008, 0.016]", "mesh.resolution=8", "time.end=0.01", "coupling.dt_max=0.002"]
ENDS = {
    "held": [f'thermal.boundary.{end}={{kind="temperature", value=333.16}}' for end in ("zmin", "zmax")],
    "flux": [f'thermal.boundary.{end}={{kind="flux", value=-9.30e4}}' for end in ("zmin", "zmax")],
}
FLUX_HEAT = -9.30e4 * 2 * 0.008**2 * 0.01  # q A t over both ends [J]


def _booked(ends):
    monitor = {}
    coupler = run_coupled(SCENE, [*SHRUNK, *ENDS[ends]], lambda c, record: monitor["m"].on_step(c, record),
                          lambda c: monitor.setdefault("m", BalanceMonitor(c).attach()))
    return coupler, monitor["m"]


@pytest.fixture(scope="module", params=sorted(ENDS))
def booked(request):
    return request.param, *_booked(request.param)


def test_each_phase_mass_of_the_closed_network_is_kept(booked):
    _, _, monitor = booked
    for phase in ("liquid", "gas"):
        b = monitor.result()[phase]
        assert b.boundary == 0.0  # closed to flow on every face (the scene's hydraulics has no boundary)
        # against the phase's mass (a closed network): the implicit network's flux-form commit, round-off
        # ~1e-16 per step over ~10 steps (measured 1.7e-16 for the liquid, held ends)
        assert b.scale > 0 and b.relative < 1e-10, b.line(phase)


def test_the_energy_of_the_whole_run_balances(booked):
    ends, coupler, monitor = booked
    e = monitor.result()["energy"]
    assert e.stored < 0 and e.boundary < 0  # the bar cools through its ends
    if ends == "flux":  # q A on both ends over 10 ms, exactly what the flux faces carry
        assert e.boundary == pytest.approx(FLUX_HEAT, rel=1e-12)  # round-off of a sum over ~10 steps
    # the source: fluid moved by the contracting pores carries no heat (advection off): measured -2.75e-3 J
    # (held, 2.8e-4 of the stored change) and -1.10e-5 J (flux, 9.3e-5); without it the balance misses by that
    source = e.sources["unadvected_mass"]
    assert abs(source) > 1e3 * 1e-10 * e.scale  # far above the tolerance below: the test needs it booked
    # the whole balance with the source: the round-off of the LU solves and their refinement (REFINE_RTOL
    # 1e-13 of the right-hand side ~C T / dt, larger than the heat exchanged per step; measured 5.7e-12 held, 3.6e-13 flux)
    assert e.relative < 1e-10, e.line("energy")
    # each step starts from the energy the last one ended with, once the moved mass is booked: the moves of
    # the mesh keep each sphere's and each pore's heat (round-off)
    assert abs(e.parts["outside_steps"]) < 1e-10 * e.scale
    # the thermal steps close on the boundary heat booked, also the steps where flux-corrected transport
    # weighted faces (counted in limited_steps, booked with their limited boundary heat)
    assert abs(e.parts["step"]) < 1e-10 * e.scale
    assert e.parts["initial_exchange"] == 0.0  # the network fills at thermal's initial temperatures
