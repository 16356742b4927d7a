"""Mass per phase and energy of the whole §4 thermal contraction run, shrunk (8 x 8 x 16 mm, 10 ms, the
overrides of tests/scenarios/test_thermal_contraction_bar.py), booked by scenarios/balance.py's
:class:`BalanceMonitor`, for both end conditions of the scene, held ends (333.16 K) and heat-flux ends
(-9.30e4 W/m^2), each with thermal advection off and on (``thermal.advection``): the four runs, set by
overrides so that every reading of the toml is tested (each costs ~1.5-5 s of CPU after the first's
numba compilation, so the whole matrix is run).

Expected from the balances (scenarios/balance.py, docs/coupling.md "Balances of a coupled run"):
- the network is closed on every face: each phase's mass stays the initial one, to round-off;
- the energy :math:`\\sum C T` changes by the heat through the ends (the thermal scheme's face fluxes at
  the held faces, q A at the flux faces; a step taken by flux-corrected transport books the boundary
  heat its limited fluxes imply) plus, with ``thermal.advection = false``, one source of the model: the
  mass the network moves between pores carries no heat, so :math:`\\sum C T` changes by
  :math:`\\sum_i \\sum_k c_{p,k} \\Delta m_{k,i} T_i` (booked from the network's pore masses, an
  independent record of the capacities thermal builds with the "mass" average). With advection on the
  moved mass carries its heat (the conservative form): no source, and as the bar is closed to flow no
  advected enthalpy crosses its faces, so the stored change is the conduction through the ends alone,
  although the network moves as much heat between pores as without advection (recorded here from the
  network's masses). The moving mesh (each sphere keeps its heat, each pore its fluid's) and the steps
  themselves add round-off only;
- no cell leaves the range of the initial and the held temperatures (the discrete maximum principle),
  which with advection on is what requires the moved mass to carry its heat.
"""

from pathlib import Path

import numpy as np
import pytest

from scenarios.balance import BalanceMonitor
from scenarios.thermal_contraction_bar import run_coupled

SCENE = Path(__file__).resolve().parents[2] / "scenarios" / "thermal_contraction_bar.toml"
HELD, START = 333.16, 372.16  # [K] the held ends and the initial temperature
SHRUNK = ["specimen.size=[0.008, 0.008, 0.016]", "mesh.resolution=8", "time.end=0.01", "coupling.dt_max=0.002"]
ENDS = {
    "held": [f'thermal.boundary.{end}={{kind="temperature", value={HELD}}}' for end in ("zmin", "zmax")],
    "flux": [f'thermal.boundary.{end}={{kind="flux", value=-9.30e4}}' for end in ("zmin", "zmax")],
}
ADVECTION = {"off": "thermal.advection=false", "on": "thermal.advection=true"}
FLUX_HEAT = -9.30e4 * 2 * 0.008**2 * 0.01  # q A t over both ends [J]


class _Recorder:
    """What the test books itself beside the monitor: the heat of the mass the network moved between
    pores, :math:`\\sum_n \\sum_i \\sum_k c_{p,k} (m^n_{k,i} - m^{n-1}_{k,i}) T^n_i` with the pore masses
    and temperatures after macro step n (what the next thermal step starts from; the last step's move
    is not yet seen by thermal), and the heat the accepted limited steps took through the held faces
    (``last_step["limited_out"]``, dropped with a rolled-back step as the monitor drops its own)."""

    def __init__(self, coupler):
        self.thermal = next(x for x in coupler.components if x.name == "thermal")
        self.hydraulics = next(x for x in coupler.components if x.name == "hydraulics")
        self.moved, self.limited_held, self._pending, self._last = [], 0.0, [], self._state()
        self.extremes = []  # (lowest, highest) cell temperature after each macro step [K]
        step, restore = self.thermal.step, self.thermal.restore_state

        def recorded_step(dt):
            step(dt)
            out = self.thermal._scheme.last_step["limited_out"]
            self._pending.append(0.0 if out is None else dt * out[0])

        def recorded_restore(state):
            self._pending.clear()
            restore(state)

        self.thermal.step, self.thermal.restore_state = recorded_step, recorded_restore

    def _state(self):
        h = self.hydraulics
        return self.thermal.mesh, np.array(h.liquid_mass), np.array(h.gas_mass)

    def on_step(self):
        t = self.thermal.cell_temperature()
        self.extremes.append((float(t.min()), float(t.max())))
        self.limited_held += sum(self._pending)
        self._pending.clear()
        now, (mesh, liquid, gas) = self._state(), self._last
        if now[0] is mesh and len(now[1]) == len(liquid):  # not across a remesh (as the monitor)
            f = self.thermal.options.fluid
            moved = f.heat_capacity * (now[1] - liquid) + f.gas_heat_capacity * (now[2] - gas)
            self.moved.append(float(np.dot(moved, self.thermal.u[mesh.fluid_cells])))
        self._last = now


def _booked(advection, ends):
    monitor, recorder = {}, {}

    def on_step(c, record):
        monitor["m"].on_step(c, record)
        recorder["r"].on_step()

    def attach(c):
        monitor["m"] = BalanceMonitor(c).attach()
        recorder["r"] = _Recorder(c)

    coupler = run_coupled(SCENE, [*SHRUNK, *ENDS[ends], ADVECTION[advection]], on_step, attach)
    return coupler, monitor["m"], recorder["r"]


@pytest.fixture(scope="module", params=[(a, e) for a in sorted(ADVECTION) for e in sorted(ENDS)],
                ids=lambda p: f"advection_{p[0]}-{p[1]}")
def booked(request):
    return *request.param, *_booked(*request.param)


def test_each_phase_mass_of_the_closed_network_is_kept(booked):
    *_, monitor, _ = booked
    for phase in ("liquid", "gas"):
        b = monitor.result()[phase]
        assert b.boundary == 0.0  # closed to flow on every face (the scene's hydraulics has no boundary)
        # against the phase's mass (a closed network): the implicit network's flux-form commit, round-off
        # ~1e-16 per step over ~10 steps (measured 1.7e-16 for the liquid, held ends)
        assert b.scale > 0 and b.relative < 1e-10, b.line(phase)


def test_the_energy_of_the_whole_run_balances(booked):
    advection, ends, coupler, monitor, recorder = booked
    thermal = recorder.thermal
    assert thermal.advection == (advection == "on") and thermal.conservative == (advection == "on")
    e = monitor.result()["energy"]
    tolerance = 1e-10 * e.scale
    assert e.stored < 0 and e.boundary < 0  # the bar cools through its ends
    if ends == "flux":  # q A on both ends over 10 ms, exactly what the flux faces carry
        assert e.boundary == pytest.approx(FLUX_HEAT, rel=1e-12)  # round-off of a sum over ~10 steps
    # the heat of the mass the network moved between pores, advected or not: measured -2.74e-3 / -2.71e-3 J
    # (held, off / on: 2.7e-4 of the stored change) and -1.06e-5 J (flux, 9e-5); far above the tolerance below,
    # so with advection off the balance misses without the source (with it on the conservative form closes
    # the balance whatever its fluxes advect: the test of the temperature range below sees the heat carried)
    moved = sum(recorder.moved[:-1])  # the last macro step's move is seen by no thermal step
    assert abs(moved) > 1e3 * tolerance, (moved, e.scale)
    source = e.sources["unadvected_mass"]
    if advection == "off":
        # not carried: E changes by it, booked as a source; the monitor's record (at each thermal step) and
        # this test's (after each macro step, the same masses and temperatures) agree to the round-off of
        # their sums over ~10 steps (measured 1e-15 relative)
        assert source == pytest.approx(moved, rel=1e-12)
    else:
        assert source == 0.0  # advection on: the moved fluid carries its heat (the conservative form)
    # closed faces: with advection on no advected enthalpy enters, and what leaves is the limited steps'
    # advection share through the boundary columns of a closed network's operator (round-off, measured
    # ~1e-21 J); with it off neither is booked
    assert monitor.energy["enthalpy_in"] == 0.0
    assert abs(monitor.energy["enthalpy_out"]) < tolerance
    # flux-corrected transport took steps (the repair failed); at the held faces their boundary heat is the
    # limited one (7 of the ~10 steps; their held faces' limited heat measured -0.146 J, 1.5e-2 of the stored
    # change: booking the high-order step's heat instead would miss), at the flux faces the given q A (no held
    # face, nothing limited there)
    assert monitor.limited_steps > 0
    if ends == "held":
        assert abs(recorder.limited_held) > 1e3 * tolerance, recorder.limited_held
    else:
        assert recorder.limited_held == 0.0
    # the whole balance with the source: the round-off of the LU solves and their refinement (REFINE_RTOL
    # 1e-13 of the right-hand side ~C T / dt, larger than the heat exchanged per step; measured 4.7e-12 held,
    # 2.3e-12 flux with advection off, 4.8e-12 and 6.1e-13 with it on)
    assert e.relative < 1e-10, e.line("energy")
    # each step starts from the energy the last one ended with, once the moved mass is booked: the moves of
    # the mesh keep each sphere's and each pore's heat (round-off)
    assert abs(e.parts["outside_steps"]) < tolerance
    # the thermal steps close on the boundary heat booked, also the limited ones
    assert abs(e.parts["step"]) < tolerance
    assert e.parts["initial_exchange"] == 0.0  # the network fills at thermal's initial temperatures


def test_the_cells_stay_within_the_initial_and_held_temperatures(booked):
    # The discrete maximum principle (docs/thermal.md): the bar starts at 372.16 K and only loses heat, so
    # no cell rises above it; with held ends none falls below the held 333.16 K (flux ends take heat out at
    # a given rate: no lower bound). With advection on this is what shows that the moved fluid carries its
    # heat: the conservative form closes the energy balance whatever the fluxes advect, but a pore the
    # network empties without its heat leaving with the mass (advection dropped) rises above the start
    # (measured +15.1 K held, +0.22 K flux with the advected fluxes zeroed), and one it fills falls.
    _, ends, _, _, recorder = booked
    lowest, highest = np.array(recorder.extremes).T
    # the round-off of the refined LU solves (measured 5.2e-12 K at most, 1.4e-14 relative)
    slack = 1e-11 * START
    assert highest.max() <= START + slack, highest.max() - START
    if ends == "held":
        assert lowest.min() >= HELD - slack, lowest.min() - HELD
