"""Shared set-up of the thermal verification tests (not a test module)."""

from __future__ import annotations

import numpy as np

from cosim.component import BuildContext
from cosim.fields import FieldStore
from cosim.materials import Material
from cosim.mesh import FLUID, SharedMesh

#: the paper's §3 equivalent solid (eq. 14 values)
LAMBDA, HEAT_CAPACITY, DENSITY = 3.357, 929.51, 2422.74
DIFFUSIVITY = LAMBDA / (HEAT_CAPACITY * DENSITY)  # eq. 13, 1.4907e-6 m^2/s
T_INITIAL, T_END = 323.16, 293.16  # eq. 9-10 [K]
EQUIVALENT_SOLID = Material(density=DENSITY, thermal_conductivity=LAMBDA, heat_capacity=HEAT_CAPACITY)

COOLED_ENDS = {"zmin": {"kind": "temperature", "value": T_END}, "zmax": {"kind": "temperature", "value": T_END}}


def bar_mesh(nz: int, n_cross: int = 1, length: float = 0.1, width: float | None = None) -> SharedMesh:
    """A homogeneous bar along z, ``n_cross`` x ``n_cross`` x ``nz`` hexahedra (cubes when width is None)."""
    width = length * n_cross / nz if width is None else width
    return SharedMesh.structured_box([[0, 0, 0], [width, width, length]], (n_cross, n_cross, nz))


def with_random_pores(mesh: SharedMesh, fraction: float, seed: int = 0) -> SharedMesh:
    """The same tetrahedra with a random ``fraction`` of them turned into FLUID cells (pores)."""
    rng = np.random.default_rng(seed)
    kind = mesh.cell_kind.copy()
    particle = mesh.cell_particle.copy()
    pores = rng.random(mesh.n_cells) < fraction
    kind[pores] = FLUID
    particle[pores] = -1
    return SharedMesh(mesh.nodes, mesh.cells, kind, particle, mesh.box)


def fields_for(mesh: SharedMesh, n_particles: int = 1) -> FieldStore:
    store = FieldStore(mesh.entity_sizes())
    store.set_size("particle", n_particles)
    return store


def run(factory, mesh, options, t_end, dt, materials=(EQUIVALENT_SOLID,), context=None):
    """Build a thermal component, initialise it on ``mesh``, step to ``t_end`` by ``dt``; return it."""
    comp = factory(options, context or BuildContext(None, list(materials)))
    comp.initialize(mesh, fields_for(mesh))
    n = int(round(t_end / dt))
    for _ in range(n):
        comp.step(dt)
    return comp
