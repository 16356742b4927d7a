"""A step on a moved mesh assembles the heat operator once, with the same result as before.

The coupler asks ``max_dt`` before a component receives (a refused step changes nothing), so a
moved mesh was seen before the new fluxes came and the operator was assembled twice per step: at
the moved nodes with the old fluxes, then again with the new ones. An unconditionally stable scheme
needs no operator for ``max_dt``: the move is taken there (each cell keeps its heat, at the fluid
state it happened in) and the operator is assembled once, at the step. Expected: the temperatures
of the former double assembly (the same operator and the same rescaled start, so the same numbers)
and the energy balance of the moving-mesh test (each cell's heat kept through the move).
"""

import numpy as np
import pytest
from thermal_helpers import fields_for
from test_thermal_conservation import advected_box, uniform_flow_mass_flux

from solvers.thermal.fvm import FiniteVolumeHeat


def stepped(eager: bool, monkeypatch, steps: int = 4):
    """The advected box moved and given new fluxes before each implicit step; with ``eager`` the
    operator is brought up to date before the receive, as every max_dt did before."""
    mesh, comp = advected_box()
    store = fields_for(mesh)
    z = mesh.centroids[:, 2]
    store["cell.temperature"] = 300.0 + 10.0 * np.exp(-(((z - 0.012) / 0.002) ** 2))
    store["channel.mass_flux"] = uniform_flow_mass_flux(mesh, [0, 0, 1e-4], 1000.0)
    comp.initialize(mesh, store)
    count = [0]
    assemble = FiniteVolumeHeat._assemble

    def counted(self):
        count[0] += 1
        return assemble(self)

    monkeypatch.setattr(FiniteVolumeHeat, "_assemble", counted)
    x0 = mesh.nodes.copy()
    for k in range(1, steps + 1):
        x = x0.copy()
        x[:, 2] *= 1.0 + 0.01 * k  # stretched along z: every cell changes volume
        mesh.move_nodes(x, 1.0)
        assert comp.max_dt() == np.inf
        if eager:
            comp.stability_limit()  # the full refresh before the receive
        store["channel.mass_flux"] = uniform_flow_mass_flux(mesh, [0, 0, 1e-4 * (1 + 0.1 * k)], 1000.0)
        comp.receive(store)
        comp.step(1.0)
    return comp, count[0]


def test_one_assembly_per_step_on_a_moving_mesh_gives_the_same_temperatures(monkeypatch):
    lazy, n_lazy = stepped(False, monkeypatch)
    monkeypatch.undo()
    eager, n_eager = stepped(True, monkeypatch)
    assert n_lazy == 4 and n_eager == 8  # one assembly per step instead of two
    # the same operator and the same rescaled start (the capacities at the moved nodes, fluid unchanged);
    # the kept factors see the same matrices in the same order: bit-identical
    np.testing.assert_array_equal(lazy.cell_temperature(), eager.cell_temperature())


def test_the_move_taken_in_max_dt_keeps_each_cells_heat(monkeypatch):
    mesh, comp = advected_box()
    store = fields_for(mesh)
    store["cell.temperature"] = 300.0 + 0.25 * np.arange(mesh.n_cells) % 7.0
    comp.initialize(mesh, store)
    heat = comp.cell_temperature() * comp.rho_c * mesh.volumes
    x = mesh.nodes.copy()
    x[:, 2] *= 1.03
    mesh.move_nodes(x, 1.0)
    comp.max_dt()
    # C_i u_i unchanged cell by cell (fixed heat capacity per volume: u scales by V_old / V_new); round-off
    np.testing.assert_allclose(comp.cell_temperature() * comp.rho_c * mesh.volumes, heat, rtol=1e-14)
    assert comp.energy() == pytest.approx(float(heat.sum()), rel=1e-14)  # energy() sees the moved capacities
