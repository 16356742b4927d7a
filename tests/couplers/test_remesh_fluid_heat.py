"""A remesh keeps the heat solver's total energy when its pore fluid comes from the hydraulics.

The §4 bar shrunk (two-phase pores, 80% water / 20% air from the hydraulics) with ``thermal.fluid``
constants that disagree with the pore state (liquid fraction 1): the fluid heat capacity after a
remesh must be the pore state's, not the constants'. Before, the heat solver rebuilt its capacity
from the constants at the remesh (the new mesh's ``vp.*`` fields come after ``on_remesh``), then kept
the temperature when the hydraulics' state arrived: the energy jumped (the bar's mean temperature by
-30 K on the full scene). Now the energy Σ ρc V T [J] after the remesh and the first receive equals the
one before to round-off (the remap conserves it exactly; the sums are of ~1e3 terms), and the fluid's
heat capacity is that of the hydraulics' pore masses."""

from pathlib import Path

import numpy as np
import pytest

from cosim.mesh import FLUID
from cosim.run import build
from cosim.scene import load_scene

SCENE = Path(__file__).resolve().parents[2] / "scenarios" / "thermal_contraction_bar.toml"
SMALL = ["specimen.size=[0.008, 0.008, 0.016]", "mesh.resolution=8", "time.end=0.001",
         "thermal.fluid.liquid_fraction=1.0"]


def _fluid_capacity(th):
    """Σ over fluid cells of ρ c_p V [J/K]."""
    fluid = th.mesh.cell_kind == FLUID
    return float(np.sum(th.rho_c[fluid] * th.mesh.volumes[fluid]))


def test_a_remesh_keeps_the_energy_with_the_pore_fluid_from_the_hydraulics():
    _, c = build(load_scene(SCENE, SMALL))
    c.initialize()
    c.advance()
    th = next(x for x in c.components if x.name == "thermal")
    assert th.fluid_from_hydraulics
    hyd_fraction = np.array(c.fields["vp.liquid_fraction"])
    assert abs(hyd_fraction.mean() - 0.8) < 0.05  # the pores are two-phase, unlike the constants
    th._refresh()  # on the mesh the DEM just moved (as on_remesh starts), so that energy() is of one geometry
    energy, fluid_capacity = th.energy(), _fluid_capacity(th)
    n_cells = c.mesh.n_cells
    c._remesh(c.time)  # from the packing the DEM moved
    assert c.mesh.n_cells != n_cells
    th.receive(c.fields)  # as the next step does: the hydraulics' remapped pore state
    th._refresh()
    assert len(th._fluid_state[0]) == c.mesh.n_vp
    # 1e-12: round-off of the remap's sums of ~1e3 cell energies of ~1e0 J (float64 eps 2.2e-16)
    assert th.energy() == pytest.approx(energy, rel=1e-12, abs=0.0)
    # the fluid's heat capacity is the pore state's: the hydraulics keeps each phase's mass on a remesh and
    # the mass-averaged c_p (heat_capacity_average = "mass") follows the masses; 1e-3: the per-pore mix of the
    # two phases' c_p differs on the new pores (measured 1.3e-4; the constants' liquid fraction 1 gives +1.3%)
    assert _fluid_capacity(th) == pytest.approx(fluid_capacity, rel=1e-3)
