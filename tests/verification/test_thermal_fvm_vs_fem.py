"""thermal.fvm against thermal.fem on a heterogeneous bar: water pores (spherical inclusions) in a
solid matrix, the cooled bar of the paper's §3 (eq. 9–10), on the same tetrahedra. No analytical
solution: the two discretisations must approach each other as the mesh resolves the pores."""

import numpy as np
import pytest
from thermal_helpers import COOLED_ENDS, T_INITIAL, fields_for

from cosim.component import BuildContext
from cosim.materials import Material
from cosim.mesh import FLUID, SharedMesh
from solvers.thermal import create_fem, create_fvm

WIDTH, LENGTH, PORE_RADIUS = 0.006, 0.03, 0.0012  # [m]
SOLID = Material(density=2580.8, thermal_conductivity=3.663, heat_capacity=568.3)  # eq. 14 at 10% water
WATER = {"density": 1000.0, "thermal_conductivity": 0.6, "heat_capacity": 4180.0}
OPTIONS = {"scheme": "crank_nicolson", "initial_temperature": T_INITIAL, "boundary": COOLED_ENDS, "fluid": WATER}
PORE_CENTRES = np.random.default_rng(1).random((40, 3)) * [WIDTH, WIDTH, LENGTH]  # ~21% water by volume


def porous_bar(n: int) -> SharedMesh:
    """n x n x 5n cubes, each six tetrahedra; a cell is water when its centroid lies in a pore."""
    mesh = SharedMesh.structured_box([[0, 0, 0], [WIDTH, WIDTH, LENGTH]], (n, n, 5 * n))
    distance = np.linalg.norm(mesh.centroids[:, None, :] - PORE_CENTRES[None], axis=2).min(axis=1)
    pore = distance < PORE_RADIUS
    kind, particle = mesh.cell_kind.copy(), mesh.cell_particle.copy()
    kind[pore], particle[pore] = FLUID, -1
    return SharedMesh(mesh.nodes, mesh.cells, kind, particle, mesh.box)


def slab_mean_difference(n: int) -> float:
    """Largest difference of the volume-mean temperature of 1 mm slabs after 100 s [K]."""
    mesh = porous_bar(n)
    result = []
    for factory in (create_fvm, create_fem):
        comp = factory(OPTIONS, BuildContext(None, [SOLID]))
        comp.initialize(mesh, fields_for(mesh))
        for _ in range(200):
            comp.step(0.5)
        t = comp.cell_temperature()
        slab = np.floor(mesh.centroids[:, 2] / 0.001).astype(int)
        result.append(np.bincount(slab, t * mesh.volumes) / np.bincount(slab, mesh.volumes))
    return float(np.abs(result[0] - result[1]).max())


@pytest.fixture(scope="module")
def differences():
    return {n: slab_mean_difference(n) for n in (6, 8)}  # h = 1 mm and 0.75 mm; the pores are 2.4 mm wide


def test_fvm_and_fem_agree_on_the_porous_bar(differences):
    # measured 0.96 K at h = 1 mm (0.80 K at 0.75 mm, 0.50 K at 0.5 mm): both discretise the pores'
    # staircase boundaries differently, an O(h) effect; 1.2 K bounds it with 25% margin
    assert differences[6] < 1.2, differences


def test_fvm_and_fem_approach_each_other_under_refinement(differences):
    # both converge to the same solution of the heterogeneous problem, so the gap shrinks
    assert differences[8] < 0.95 * differences[6], differences


@pytest.mark.slow
def test_fvm_and_fem_gap_at_half_millimetre():
    # measured 0.50 K at h = 0.5 mm (52k cells, iterative solver)
    assert slab_mean_difference(12) < 0.6
