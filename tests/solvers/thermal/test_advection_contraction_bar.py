"""The §4 thermal contraction bar, shrunk (the overrides of tests/scenarios/test_thermal_contraction_balance.py:
8 x 8 x 16 mm, 10 ms, ends held at 333.16 K), with ``thermal.advection = true``: the two-phase network's
fluid moves as the bar contracts and cracks, and thermal advects each phase by its own flux.

Expected, from the physics and the balances:
- the maximum principle: no cell leaves [333.16, 372.16] K, the range of the initial (372.16 K) and
  the held (333.16 K) temperatures (advection and conduction create no new extrema; the closed bar
  has no source). Before the per-phase booking and the moved-mass span the bar reached 378.9 K at
  11 ms: the fluxes of the previous macro step, advected over a step 1.5 times longer (the adaptive
  coupler's growth), moved 1.5 times the mass that changed the capacities;
- the energy balance (scenarios/balance.py) closes as the advection-off run does: sum C T changes by
  the heat through the held ends alone (no unadvected-mass source: the moved fluid carries its heat),
  each thermal step closing on its own boundary terms.
"""

from pathlib import Path

import numpy as np
import pytest

from scenarios.balance import BalanceMonitor
from scenarios.thermal_contraction_bar import run_coupled

SCENE = Path(__file__).resolve().parents[3] / "scenarios" / "thermal_contraction_bar.toml"
HELD, START = 333.16, 372.16  # [K] the scene's end and initial temperatures
SHRUNK = ["specimen.size=[0.008, 0.008, 0.016]", "mesh.resolution=8", "time.end=0.01", "coupling.dt_max=0.002",
          *(f'thermal.boundary.{end}={{kind="temperature", value={HELD}}}' for end in ("zmin", "zmax")),
          "thermal.advection=true"]


@pytest.fixture(scope="module")
def advected():
    monitor, extremes = {}, []

    def on_step(c, record):
        monitor["m"].on_step(c, record)
        t = next(x for x in c.components if x.name == "thermal").cell_temperature()
        extremes.append((t.min(), t.max()))

    coupler = run_coupled(SCENE, SHRUNK, on_step, lambda c: monitor.setdefault("m", BalanceMonitor(c).attach()))
    return coupler, monitor["m"], np.array(extremes)


def test_the_advected_bar_keeps_the_maximum_principle(advected):
    coupler, _, extremes = advected
    thermal = next(x for x in coupler.components if x.name == "thermal")
    assert thermal.advection and thermal.conservative
    phases = thermal.advected_phases()
    assert len(phases) == 2  # liquid and gas, each by its own flux
    assert any(np.any(p.channel) or np.any(p.contact) for p in phases)  # the fluid does move
    slack = 1e-9 * START  # round-off of the solves and of the limiter's repair
    assert extremes[:, 0].min() >= HELD - slack, extremes[:, 0].min()
    assert extremes[:, 1].max() <= START + slack, extremes[:, 1].max()


def test_the_advected_bar_energy_balances(advected):
    coupler, monitor, _ = advected
    e = monitor.result()["energy"]
    assert e.stored < 0 and e.boundary < 0  # the bar cools through its ends
    assert e.sources["unadvected_mass"] == 0.0  # advection on: the moved fluid carries its heat
    # the round-off of the LU solves and their refinement (REFINE_RTOL 1e-13 of ~C T / dt), as the
    # advection-off run (tests/scenarios/test_thermal_contraction_balance.py: 5.7e-12 held ends)
    assert e.relative < 1e-10, e.line("energy")
    assert abs(e.parts["step"]) < 1e-10 * e.scale  # each thermal step closes on its boundary heat
    assert abs(e.parts["outside_steps"]) < 1e-10 * e.scale  # the moves and the receives keep the heat
    for phase in ("liquid", "gas"):  # the network closed on every face keeps each phase's mass
        b = monitor.result()[phase]
        assert b.boundary == 0.0 and b.relative < 1e-10, b.line(phase)
