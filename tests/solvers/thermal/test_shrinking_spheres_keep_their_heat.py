"""A sphere that shrinks thermally keeps its mass, its heat, and its cells' temperatures in range.

With a fixed rho c_p per volume, a mesh that follows spheres shrinking by 3% in radius (the
paper's §4: beta = 8.3e-4 1/K over ~39 K) would keep each cell's heat in a 9% smaller heat
capacity and reheat the solid by ~9% of its absolute temperature (~34 K at 370 K). Expected
values: the solid density rho_0 V_p0 / V_p of :func:`solvers.thermal.properties.solid_density_factor`
keeps each sphere's heat capacity, so its mean temperature; the move's update
(:func:`solvers.thermal.move.redistribute_group_heat`) keeps each sphere's heat to round-off and
puts every cell inside the range its sphere's cells had before the move (the derivation is in its
docstring and docs/thermal.md). The cells of one sphere do not shrink alike (the box and contact nodes stay), so keeping
each cell's heat at the sphere's common density, T C_old / C_new, puts a cell of this mesh at 605 K
from a uniform 370 K under a 1.5% shrink; the tests check that their scene does that.
"""

import numpy as np
import pytest

from cosim.component import BuildContext
from cosim.fields import FieldStore
from cosim.materials import Material
from cosim.mesh import SOLID, build_mesh
from cosim.specimen import bar_specimen
from solvers.thermal import create_fvm

T0, SHRINK = 370.0, 0.985  # 1.5% in radius: no cell of this mesh inverts
SOLID_MATERIAL = Material(density=2600.0, thermal_conductivity=3.0, heat_capacity=800.0)
#: round-off of temperatures ~370 K through one rescale and one shift [K]
SLACK = 1e-9


@pytest.fixture(scope="module")
def specimen():
    return bar_specimen(0.003, 0.004, (0.0004, 0.0006), porosity=0.4, overlap=0.4, seed=2)


def shrunk(specimen, temperature=None, jitter=0.0):
    """Shrink every sphere of a fresh packing mesh by SHRINK in radius (nodes moved by jitter x the
    smallest edge at random on top, a deformation), with the cells at ``temperature`` (or T0).
    Returns (mesh, component, temperatures before, capacities before, capacities after)."""
    mesh = build_mesh(specimen, 8, seed=2)
    comp = create_fvm({"initial_temperature": T0}, BuildContext(None, [SOLID_MATERIAL]))  # adiabatic walls
    store = FieldStore(mesh.entity_sizes())
    store.set_size("particle", specimen.n_particles)
    if temperature is not None:
        store["cell.temperature"] = temperature(mesh)
    comp.initialize(mesh, store)
    t0, c0 = comp.cell_temperature(), comp.rho_c * mesh.volumes
    radii0 = mesh.particle_radii_built
    radii = radii0 * SHRINK
    nodes = mesh.node_positions(mesh.sphere_centres, None, radii, radii0)
    if jitter:
        edge = np.linalg.norm(mesh.nodes[mesh.cells[:, 0]] - mesh.nodes[mesh.cells[:, 1]], axis=1).min()
        nodes = nodes + jitter * edge * np.random.default_rng(5).uniform(-1.0, 1.0, nodes.shape)
    mesh.move_nodes(nodes, 1.0, spheres=(mesh.sphere_centres, radii))
    comp.max_dt()  # the component takes up the motion
    assert np.all(mesh.volumes > 0)  # no cell inverted (the scene is a valid move)
    return mesh, comp, t0, c0, comp.rho_c * mesh.volumes


def test_solid_cells_keep_their_temperature_as_their_spheres_shrink(specimen):
    mesh, comp, t0, c0, c1 = shrunk(specimen)
    t = comp.cell_temperature()
    cells = mesh.cell_kind == SOLID
    v0 = c0 / (SOLID_MATERIAL.density * SOLID_MATERIAL.heat_capacity)  # the solid cells' volumes before
    shrink = 1 - mesh.volumes[cells].sum() / v0[cells].sum()
    assert shrink > 0.003  # the solid cells did shrink (contact and box nodes stay: less than r^3)
    # the solid's heat capacity is unchanged (each particle keeps its mass): its mean temperature stays
    # T0; a fixed rho c_p would raise it by shrink / (1 - shrink) x T0 (1.8 K here). 1e-12: round-off
    assert c1[cells].sum() == pytest.approx(c0[cells].sum(), rel=1e-12)
    assert np.dot(c1[cells], t[cells]) / c1[cells].sum() == pytest.approx(T0, rel=1e-12)
    assert comp.energy() == pytest.approx(np.dot(c0, t0), rel=1e-12)  # 1e-12 relative: round-off of the sums
    # a uniform field stays uniform (its range before the move is one value), where keeping each
    # cell's heat at the sphere's density would not: some cells shrink far more than their sphere
    assert np.max(T0 * c0[cells] / c1[cells]) > T0 + 10.0  # the scene tests the bound (605 K here)
    np.testing.assert_allclose(t, T0, rtol=0.0, atol=SLACK)


@pytest.mark.parametrize("jitter", [0.0, 0.01])  # 0.01: cells from 0.1 to 1.8 of their volume, none inverted
def test_shrinking_and_deforming_spheres_keep_their_heat_and_their_range(specimen, jitter):
    # cells at random temperatures within the §4 range: each sphere's cells span most of it
    mesh, comp, t0, c0, c1 = shrunk(specimen, lambda m: np.random.default_rng(3).uniform(333.16, 372.16, m.n_cells),
                                    jitter=jitter)
    t = comp.cell_temperature()
    solid = mesh.cell_kind == SOLID
    p, n = mesh.cell_particle[solid], specimen.n_particles
    lo, hi = np.full(n, np.inf), np.full(n, -np.inf)
    np.minimum.at(lo, p, t0[solid])
    np.maximum.at(hi, p, t0[solid])
    per_cell_heat = t0 * c0 / c1  # the update that keeps each cell's heat
    assert np.any(per_cell_heat[solid] > hi[p] + 1.0)  # leaves its sphere's range in this scene
    # each sphere's heat, sum C T over its cells, kept: 1e-12 relative, round-off of ~40-term sums
    np.testing.assert_allclose(np.bincount(p, weights=(c1 * t)[solid], minlength=n),
                               np.bincount(p, weights=(c0 * t0)[solid], minlength=n), rtol=1e-12)
    # every solid cell within its sphere's range before the move (the move's maximum principle)
    assert np.all(t[solid] >= lo[p] - SLACK) and np.all(t[solid] <= hi[p] + SLACK)
    # the pores keep their fluid mass, so their temperature (1e-13: round-off of V_ref / V)
    np.testing.assert_allclose(t[~solid], t0[~solid], rtol=1e-13)
    assert comp.energy() == pytest.approx(np.dot(c0, t0), rel=1e-12)  # round-off of the sum
