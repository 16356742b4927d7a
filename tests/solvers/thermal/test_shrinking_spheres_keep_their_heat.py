"""A sphere that shrinks thermally keeps its mass, so its cells keep their heat capacity and temperature.

With a fixed rho c_p per volume, a mesh that follows spheres shrinking by 3% in radius (the
paper's §4: beta = 8.3e-4 1/K over ~39 K) would keep each cell's heat in a 9% smaller heat
capacity and reheat the solid by ~9% of its absolute temperature (~34 K at 370 K). Expected
values: the solid density rho_0 (r_0/r)^3 of :func:`solvers.thermal.properties.solid_density_factor`
keeps the solid's heat capacity and its mean temperature, and the total energy stays exact (each unknown keeps its heat).
"""

import numpy as np
import pytest

from cosim.component import BuildContext
from cosim.fields import FieldStore
from cosim.materials import Material
from cosim.mesh import SOLID, build_mesh
from cosim.specimen import bar_specimen
from solvers.thermal import create_fvm

T0, SHRINK = 370.0, 0.985  # 1.5% in radius: no cell of this mesh inverts (3% inverts one)


@pytest.fixture(scope="module")
def packed():
    specimen = bar_specimen(0.003, 0.004, (0.0004, 0.0006), porosity=0.4, overlap=0.4, seed=2)
    return specimen, build_mesh(specimen, 8, seed=2)


def test_solid_cells_keep_their_temperature_as_their_spheres_shrink(packed):
    specimen, mesh = packed
    solid = Material(density=2600.0, thermal_conductivity=3.0, heat_capacity=800.0)
    comp = create_fvm({"initial_temperature": T0}, BuildContext(None, [solid]))  # adiabatic walls
    store = FieldStore(mesh.entity_sizes())
    store.set_size("particle", specimen.n_particles)
    comp.initialize(mesh, store)
    e0 = comp.energy()
    v0 = mesh.volumes.copy()
    radii0 = mesh.particle_radii_built
    radii = radii0 * SHRINK
    nodes = mesh.node_positions(mesh.sphere_centres, None, radii, radii0)
    mesh.move_nodes(nodes, 1.0, spheres=(mesh.sphere_centres, radii))
    comp.max_dt()  # the component takes up the motion (each unknown keeps its heat)
    t = comp.cell_temperature()
    cells = mesh.cell_kind == SOLID
    shrink = 1 - mesh.volumes[cells].sum() / v0[cells].sum()
    assert shrink > 0.003 and np.all(mesh.volumes > 0)  # the solid cells did shrink (contact and box nodes stay: less than r^3)
    capacity = comp.rho_c[cells] * mesh.volumes[cells]
    # the solid's heat capacity is unchanged (each particle keeps its mass): its mean temperature stays
    # T0; a fixed rho c_p would raise it by shrink / (1 - shrink) x T0 (1.8 K here). 1e-12: round-off
    assert capacity.sum() == pytest.approx(2600.0 * 800.0 * v0[cells].sum(), rel=1e-12)
    assert np.dot(capacity, t[cells]) / capacity.sum() == pytest.approx(T0, rel=1e-12)
    # 1e-12 relative: each unknown keeps its heat through the move
    assert comp.energy() == pytest.approx(e0, rel=1e-12)
