"""A move of the mesh keeps the energy exactly and every temperature in the range it had before.

Keeping each cell's heat, T <- T C_old / C_new, heats a cell that collapses to 1e-3 of its volume by
a factor ~1000 (the coupled benchmark reached 5.1e4 K). Expected, from the derivation in
:func:`solvers.thermal.move.redistribute_group_heat`: each sphere keeps its mass (so its heat
capacity) and its heat, redistributed over its cells as convex combinations of their old
temperatures; a pore keeps its fluid mass and its temperature; the total energy sum C T is that
before the move to round-off (1e-12 relative, the moving-mesh tests' bound).
"""

import numpy as np
import pytest
from thermal_helpers import fields_for

from cosim.component import BuildContext
from cosim.fields import FieldStore
from cosim.materials import Material
from cosim.mesh import FLUID, SOLID, SharedMesh, build_mesh
from cosim.specimen import bar_specimen
from solvers.thermal import create_fvm
from solvers.thermal.move import redistribute_group_heat

SOLID_MATERIAL = Material(density=2600.0, thermal_conductivity=3.0, heat_capacity=800.0)
#: round-off of temperatures ~370 K through one rescale and one shift [K]
SLACK = 1e-9


def tet_volumes(nodes, cells):
    a, b, c, d = (nodes[cells[:, k]] for k in range(4))
    return np.einsum("ij,ij->i", np.cross(b - a, c - a), d - a) / 6.0


def collapse_one_cell(mesh, candidates, factor=1e-3):
    """New nodes that bring one cell of ``candidates`` to ``factor`` of its volume by moving one of its
    nodes towards the opposite face (the volume is linear in that node's height over it), leaving
    every other cell positive; returns (nodes, cell, node)."""
    for cell in candidates:
        for k in range(4):
            node = mesh.cells[cell, k]
            face = mesh.nodes[np.delete(mesh.cells[cell], k)]
            normal = np.cross(face[1] - face[0], face[2] - face[0])
            normal /= np.linalg.norm(normal)
            height = np.dot(mesh.nodes[node] - face[0], normal)
            nodes = mesh.nodes.copy()
            nodes[node] -= (1.0 - factor) * height * normal
            volumes = tet_volumes(nodes, mesh.cells)
            if np.all(volumes > 0) and volumes[cell] == pytest.approx(factor * mesh.volumes[cell], rel=1e-6):
                return nodes, cell, node
    raise AssertionError("no cell collapses without inverting a neighbour")


@pytest.fixture(scope="module")
def packed():
    specimen = bar_specimen(0.003, 0.004, (0.0004, 0.0006), porosity=0.4, overlap=0.4, seed=2)
    return specimen, build_mesh(specimen, 8, seed=2)


def test_a_collapsing_solid_cell_stays_within_its_spheres_old_temperatures(packed):
    specimen, mesh = packed
    mesh = build_mesh(specimen, 8, seed=2)  # a fresh copy: this test moves it
    comp = create_fvm({}, BuildContext(None, [SOLID_MATERIAL]))  # adiabatic walls
    store = FieldStore(mesh.entity_sizes())
    store.set_size("particle", specimen.n_particles)
    rng = np.random.default_rng(3)
    store["cell.temperature"] = rng.uniform(333.16, 372.16, mesh.n_cells)
    comp.initialize(mesh, store)
    t0, e0, v0 = comp.cell_temperature(), comp.energy(), mesh.volumes.copy()
    c0 = comp.rho_c * v0
    solid = mesh.cell_kind == SOLID
    order = np.argsort(np.where(solid, -mesh.volumes, np.inf))  # large solid cells first
    nodes, cell, node = collapse_one_cell(mesh, order[:200])
    mesh.move_nodes(nodes, 1.0)
    comp.max_dt()  # the component takes up the motion
    t = comp.cell_temperature()
    assert mesh.volumes[cell] == pytest.approx(1e-3 * v0[cell], rel=1e-6)  # it did collapse (round-off)
    # the move keeps the energy; 1e-12 relative: round-off of sums of ~1e3 terms
    assert comp.energy() == pytest.approx(e0, rel=1e-12)
    # every temperature within the initial range (keeping each cell's heat gives ~1000 x 350 K)
    assert t.min() >= t0.min() - SLACK and t.max() <= t0.max() + SLACK, (t.min(), t.max())
    # and within its own sphere's old range, each sphere keeping its heat
    p = mesh.cell_particle[solid]
    n = specimen.n_particles
    lo, hi = np.full(n, np.inf), np.full(n, -np.inf)
    np.minimum.at(lo, p, t0[solid])
    np.maximum.at(hi, p, t0[solid])
    assert np.all(t[solid] >= lo[p] - SLACK) and np.all(t[solid] <= hi[p] + SLACK)
    heat_new = np.bincount(p, weights=(comp.rho_c * mesh.volumes * t)[solid], minlength=n)
    heat_old = np.bincount(p, weights=(c0 * t0)[solid], minlength=n)
    np.testing.assert_allclose(heat_new, heat_old, rtol=1e-12)  # round-off of a sphere's sum
    # the pores (the moved node's among them) keep their temperatures: 1e-13, round-off of V_ref / V
    fluid = ~solid
    np.testing.assert_allclose(t[fluid], t0[fluid], rtol=1e-13)
    # the spheres the move did not touch keep every cell's temperature (their defect is round-off)
    touched = np.unique(mesh.cell_particle[solid & np.any(mesh.cells == node, axis=1)])
    calm = solid & ~np.isin(mesh.cell_particle, touched)
    np.testing.assert_allclose(t[calm], t0[calm], rtol=1e-13)


def test_a_collapsing_pore_keeps_its_temperature():
    # a pore keeps its fluid mass (no fluid state from a pore network: the constant density until then)
    mesh = SharedMesh.structured_box([[0, 0, 0], [0.004, 0.004, 0.008]], (3, 3, 6), solid=False)
    options = {"fluid": {"density": 1000.0, "thermal_conductivity": 0.6, "heat_capacity": 4180.0}}
    comp = create_fvm(options, BuildContext(None, []))
    store = fields_for(mesh)
    store["cell.temperature"] = 300.0 + 30.0 * np.sin(np.pi * mesh.centroids[:, 2] / 0.008)
    comp.initialize(mesh, store)
    t0, e0 = comp.cell_temperature(), comp.energy()
    interior = np.argsort(np.linalg.norm(mesh.centroids - mesh.centroids.mean(axis=0), axis=1))
    nodes, cell, _ = collapse_one_cell(mesh, interior[:50])
    mesh.move_nodes(nodes, 1.0)
    comp.max_dt()
    assert mesh.volumes[cell] < 2e-3 * mesh.volumes.mean()  # it did collapse
    # every pore keeps its temperature (its heat capacity is its fluid mass's); 1e-13: round-off of V_ref / V
    np.testing.assert_allclose(comp.cell_temperature(), t0, rtol=1e-13)
    assert comp.energy() == pytest.approx(e0, rel=1e-12)  # round-off of the sum


def test_redistribution_keeps_each_groups_heat_and_range():
    rng = np.random.default_rng(7)
    n, groups = 400, 17
    group = rng.integers(-1, groups, n)
    t = rng.uniform(300.0, 400.0, n)
    c_old = rng.uniform(0.1, 2.0, n)
    c_new = c_old * rng.uniform(1e-3, 3.0, n)  # cells collapse and swell
    g = group >= 0
    # each group keeps its capacity (a sphere keeping its mass): rescale its new capacities to it
    total_old = np.bincount(group[g], weights=c_old[g], minlength=groups)
    total_new = np.bincount(group[g], weights=c_new[g], minlength=groups)
    c_new[g] *= (total_old / total_new)[group[g]]
    out = redistribute_group_heat(t, c_old, c_new, group, groups)
    # each group keeps its heat (1e-12 relative: round-off of ~25-term sums)
    np.testing.assert_allclose(np.bincount(group[g], weights=(c_new * out)[g], minlength=groups),
                               np.bincount(group[g], weights=(c_old * t)[g], minlength=groups), rtol=1e-12)
    for k in range(groups):  # every value within its group's old range (round-off of the shift)
        members = group == k
        assert t[members].min() - SLACK <= out[members].min() and out[members].max() <= t[members].max() + SLACK
    np.testing.assert_allclose(out[~g] * c_new[~g], t[~g] * c_old[~g], rtol=1e-14)  # group -1 keeps its heat
    # a small change of capacity (1e-4) changes the temperatures little: the pattern stays (the defect
    # moves them by ~1e-4 x 100 K = 0.01 K; 0.1 K: a tenfold margin, a flattening to the mean gives ~30 K)
    c_small = c_old * (1.0 + 1e-4 * rng.standard_normal(n))
    small = redistribute_group_heat(t, c_old, c_small, group, groups)
    assert np.max(np.abs(small - t)) < 0.1
