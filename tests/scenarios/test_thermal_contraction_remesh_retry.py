"""The first step after a remesh, refused and retried, with thermal advection on (the §4 bar shrunk, held ends).

After a remesh the heat solver holds the pores at its own remap of the fluid state (overlap means) until
the network's state comes; the first rebuild with that state keeps each cell's heat
(``ThermalComponentBase._rebuild_keeping_heat``), so the step starts at the network's capacities and the
moved-mass fit (``solvers/thermal/phase_advection.py``) sees no capacity change it cannot explain. When the
coupler rolls that step back (a component refuses it) or a run restarts from a checkpoint taken there, the
restored heat solver got the network's state at a receive that first rebuilt the operator with the
overlap-mean state, keeping the heat there: the step then started at the overlap-mean capacities, whose
difference to the network's the network's fluxes do not explain, so they were advected as published
over the whole step and the pores left the range of their temperatures (the §4 held-ends scene: the
fluid cells at 1.9-10,870 K after its 10th remesh, the run stopped at 2.073 s; here pore temperatures of
0.6 K handed to the network). The scene: 8 x 8 x 16 mm, 10 ms (the overrides of
tests/scenarios/test_thermal_contraction_balance.py), a remesh forced at the end of the 6th macro step,
and the network refusing the next step once (as it refused the §4 bar's first steps after its remeshes).

Expected (the discrete maximum principle and the energy balance of scenarios/balance.py,
docs/coupling.md "Balances of a coupled run"): every cell within the initial 372.16 K and the held
333.16 K after every macro step; the whole run's energy closes to 1e-10 of its stored change; the
retried step is taken at half the refused one.
"""

from pathlib import Path

import numpy as np
import pytest

from cosim.component import StepFailed
from scenarios.balance import BalanceMonitor
from scenarios.thermal_contraction_bar import run_coupled

SCENE = Path(__file__).resolve().parents[2] / "scenarios" / "thermal_contraction_bar.toml"
HELD, START = 333.16, 372.16  # [K] the held ends and the initial temperature
SHRUNK = ["specimen.size=[0.008, 0.008, 0.016]", "mesh.resolution=8", "time.end=0.01", "coupling.dt_max=0.002",
          "thermal.advection=true"] + [f'thermal.boundary.{end}={{kind="temperature", value={HELD}}}'
                                       for end in ("zmin", "zmax")]
REMESH_AT = 6  # the macro step at whose end the mesh is rebuilt (after the DEM's motion, as the policy does)


class _Forced:
    """A remesh at the end of macro step REMESH_AT and the network refusing its first step of the next
    macro step once; records each accepted macro step's (dt, lowest, highest cell temperature) and retries."""

    def __init__(self, coupler):
        self.thermal = next(x for x in coupler.components if x.name == "thermal")
        hydraulics = next(x for x in coupler.components if x.name == "hydraulics")
        policy, step = coupler.remesh_policy, hydraulics.step
        self.calls, self.remeshed_mesh, self.refused, self.steps, self.retries = 0, None, 0, [], []
        self._coupler = coupler
        should_remesh = policy.should_remesh

        def forced_remesh(c, dt, now):
            self.calls += 1  # once per macro step (the sequential coupler asks after the DEM's motion)
            return should_remesh(c, dt, now) or (self.calls == REMESH_AT and self.remeshed_mesh is None)

        def refusing_step(dt):
            mesh = self._coupler.mesh
            if self.remeshed_mesh is None and self.calls == REMESH_AT:
                self.remeshed_mesh = mesh  # (the step after the forced remesh, on the new mesh)
            elif mesh is self.remeshed_mesh and not self.refused:
                self.refused = dt
                raise StepFailed("refuses the first step of the macro step after the remesh")
            step(dt)

        policy.should_remesh, hydraulics.step = forced_remesh, refusing_step

    def on_step(self, record):
        t = self.thermal.cell_temperature()
        self.steps.append((record.dt, float(t.min()), float(t.max()), record.remeshed))
        self.retries.append(record.retries)


@pytest.fixture(scope="module")
def retried():
    seen = {}

    def attach(c):
        seen["monitor"] = BalanceMonitor(c).attach()
        seen["forced"] = _Forced(c)

    def on_step(c, record):
        seen["monitor"].on_step(c, record)
        seen["forced"].on_step(record)

    run_coupled(SCENE, SHRUNK, on_step, attach)
    return seen["monitor"], seen["forced"]


def test_the_step_after_the_remesh_was_refused_and_retried(retried):
    _, forced = retried
    dts, remeshed = [s[0] for s in forced.steps], [s[3] for s in forced.steps]
    assert remeshed[REMESH_AT - 1] and not any(remeshed[:REMESH_AT - 1])  # the forced remesh, the first one
    assert forced.refused > 0 and forced.retries[REMESH_AT] == 1
    assert dts[REMESH_AT] == pytest.approx(forced.refused / 2, rel=1e-12)  # the coupler's halving (round-off)


def test_the_cells_stay_within_the_initial_and_held_temperatures(retried):
    # the maximum principle of the implicit upwind step, whose capacities change by what it advects
    # (solvers/thermal/phase_advection.py): the bar starts at 372.16 K, its ends are held at 333.16 K
    _, forced = retried
    lowest, highest = np.array([s[1:3] for s in forced.steps]).T
    slack = 1e-11 * START  # the round-off of the refined LU solves (test_thermal_contraction_balance: 5.2e-12 K)
    assert highest.max() <= START + slack, highest.max() - START
    assert lowest.min() >= HELD - slack, lowest.min() - HELD


def test_the_energy_of_the_run_balances_through_the_remesh_and_the_retry(retried):
    monitor, _ = retried
    e = monitor.result()["energy"]
    assert e.stored < 0 and e.boundary < 0  # the bar cools through its ends
    assert e.sources["unadvected_mass"] == 0.0  # advection on: the moved fluid carries its heat
    # the round-off of the LU solves and their refinement (REFINE_RTOL 1e-13 of ~C T / dt) and of the
    # remesh's sums (~1e-13 J per remesh, scenarios/balance.py): measured 5.7e-12 without a remesh
    assert e.relative < 1e-10, e.line("energy")
    assert abs(e.parts["outside_steps"]) < 1e-10 * e.scale  # the remesh and the restore keep the heat


def _rolled_back(remesh: bool):
    """The shrunk bar run 5 ms; (remesh: the mesh rebuilt from the packing the DEM moved); then one macro
    step, rolled back (the coupler's snapshot and restore of a refused step) and taken again at the same dt:
    (first attempt's, retry's cell temperatures [K], whether the DEM's last move was pending at the snapshot)."""
    from cosim.run import build
    from cosim.scene import load_scene

    _, c = build(load_scene(SCENE, SHRUNK))
    c.initialize()
    while c.time < 0.0045:
        c.advance()
    if remesh:
        c._remesh(c.time)
    thermal = next(x for x in c.components if x.name == "thermal")
    pending = c.mesh.nodes is not thermal._geometry[0]
    dt, snap = c.dt, c._snapshot()
    c.advance(dt)
    first = thermal.cell_temperature().copy()
    c._restore(snap)
    c.advance(dt)
    return first, thermal.cell_temperature(), pending


@pytest.mark.parametrize("remesh", [False, True], ids=["after_the_dem_move", "after_a_remesh"])
def test_a_rolled_back_step_is_taken_again_as_the_first_time(remesh):
    # A refused step leaves every component's state unchanged (cosim/component.py), so its retry at the same
    # dt repeats the first attempt bit for bit. Before: after the DEM's move (pending in the heat solver
    # until its next step) the restore took the move as already taken, and the retry kept the temperatures
    # at the old cells' capacities (0.85 K off, solid cells 0.24 K above the initial 372.16 K); after a
    # remesh it started from the heat solver's own remap of the pores (pores handed 0.56 K to the network).
    first, retry, pending = _rolled_back(remesh)
    assert pending != remesh  # the DEM moved the mesh after the last thermal step; a remesh takes the move
    assert np.array_equal(first, retry), np.abs(first - retry).max()
