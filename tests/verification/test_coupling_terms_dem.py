"""A bonded DEM bar's Young's modulus against the analytical modulus of a regular lattice of the
same contact law.

A simple cubic lattice of equal spheres (radius R, spacing d = 2R - overlap) bonded to its six
nearest neighbours, pulled along z between its end layers: each z-chain of n spheres is n - 1 normal
springs in series, and the springs across the pull are not stretched (no Poisson coupling in a
simple cubic lattice of central springs; no tangential slip, so the shear springs stay idle). Per
chain the force is :math:`F = k_n \\varepsilon d` over a cross-section :math:`d^2`, so

.. math:: E = k_n / d = E_c R / d, \\qquad k_n = E_c \\frac{2 R_a R_b}{R_a + R_b} = E_c R

(the paper's eq. for kn, YADE CohFrictMat). Halving kn, a factor in the stiffness mean, or a wrong
spring sign all change E in proportion.
"""

import numpy as np
import pytest

from cosim.fields import FieldStore
from cosim.materials import Material
from cosim.specimen import Specimen
from solvers.mechanics.dem import DemMechanics

RADIUS = 0.5e-3  # [m]
SPACING = 1.6 * RADIUS  # [m], an overlap of 0.4 R as the packings of the paper
SHAPE = (3, 3, 6)
MATERIAL = Material(young_modulus=11e9, stiffness_ratio=0.2)


def simple_cubic_lattice():
    nx, ny, nz = SHAPE
    grid = np.stack(np.meshgrid(*[np.arange(n) for n in SHAPE], indexing="ij"), axis=-1).reshape(-1, 3)
    index = lambda g: (g[..., 0] * ny + g[..., 1]) * nz + g[..., 2]  # noqa: E731
    bonds = []
    for step in np.eye(3, dtype=int):
        inside = np.all(grid + step < np.array(SHAPE), axis=1)
        bonds.append(np.stack([index(grid[inside]), index(grid[inside] + step)], axis=1))
    upper = (np.array(SHAPE) - 1) * SPACING + 2 * RADIUS
    return Specimen(grid * SPACING + RADIUS, np.full(len(grid), RADIUS), [[0, 0, 0], upper], np.concatenate(bonds))


@pytest.fixture(scope="module")
def pulled_lattice():
    v = 1e-4  # [m/s] per end layer; 3 increments of 1e-4 s: strain 1.5e-5, far below bond failure (~3e-3)
    dem = DemMechanics(simple_cubic_lattice(), [MATERIAL], options={
        "mode": "quasi_static", "tolerance": 1e-6, "boundaries": [
            {"region": "zmin", "kind": "velocity", "velocity": [0, 0, -v]},
            {"region": "zmax", "kind": "velocity", "velocity": [0, 0, v]}]})
    dem.initialize(None, FieldStore())
    x0 = dem.positions.copy()
    for _ in range(3):
        dem.step(1e-4)
    return dem, x0


def test_lattice_modulus_is_kn_over_spacing(pulled_lattice):
    dem, x0 = pulled_lattice
    bottom, top = dem.groups["zmin"], dem.groups["zmax"]
    assert len(bottom) == len(top) == SHAPE[0] * SHAPE[1]  # the end layers, one sphere per chain
    gauge0 = x0[top, 2].mean() - x0[bottom, 2].mean()
    strain = (dem.positions[top, 2].mean() - dem.positions[bottom, 2].mean()) / gauge0 - 1
    area = SHAPE[0] * SHAPE[1] * SPACING**2
    stress = 0.5 * (dem.group_force("zmin")[2] - dem.group_force("zmax")[2]) / area
    expected = MATERIAL.young_modulus * RADIUS / SPACING  # E_c R / d = 6.875 GPa
    assert strain > 0 and stress > 0  # a pull gives tension
    # each increment is relaxed to an unbalanced force of 1e-6 of the mean contact force: ~1e-6 of the
    # stress (measured 1e-7); 1e-5 bounds it, a kn off by any factor fails
    assert stress / strain == pytest.approx(expected, rel=1e-5)


def test_lattice_has_no_poisson_coupling(pulled_lattice):
    dem, x0 = pulled_lattice
    lateral = np.abs(dem.positions[:, :2] - x0[:, :2]).max()
    axial = np.abs(dem.positions[:, 2] - x0[:, 2]).max()
    # central springs across the pull stay at their length: lateral motion is relaxation residue only
    assert lateral < 1e-4 * axial, (lateral, axial)


def test_shear_force_spins_a_sphere_by_its_moment_of_inertia():
    # a bonded pair, sphere 0 fixed, sphere 1 sliding sideways: the shear spring's force F on sphere 1
    # acts at the contact point, a lever l = R - u/2 from its centre towards sphere 0, so Newton's laws
    # give dv_y = int F dt / m and dw_z = -l int F dt / I: their ratio is -l m / I whatever F(t) is, with
    # I = 2/5 m R^2 for a solid sphere
    spec = Specimen([[0, 0, 0], [SPACING, 0, 0]], [RADIUS, RADIUS], [[-RADIUS] * 3, [SPACING + RADIUS] * 3], [[0, 1]])
    dem = DemMechanics(spec, [MATERIAL], options={"damping": 0.0, "boundaries": [{"indices": [0], "kind": "fixed"}]})
    dem.initialize(None, FieldStore())
    v0 = 1e-4  # [m/s]
    dem.velocities[1] = [0, v0, 0]
    dt = 0.5 * dem.max_dt()
    for _ in range(5):
        dem.step(dt)
    dv, dw = dem.velocities[1, 1] - v0, dem.angular_velocities[1, 2]
    assert dv < 0  # the spring holds the sphere back
    lever = RADIUS - 0.5 * (2 * RADIUS - SPACING)  # to the middle of the overlap [m]
    mass = MATERIAL.density * 4 / 3 * np.pi * RADIUS**3
    expected = -lever * mass / (0.4 * mass * RADIUS**2)  # [1/m]
    # the sphere moves ~1e-11 m in these steps: lever and contact plane stay put to ~1e-8; 1e-6 bounds it
    assert dw / dv == pytest.approx(expected, rel=1e-6), (dw / dv, expected)
