"""Quasi-static relaxation of a body cut off from its supports (``floating.relieve_floating``).

On the §4 bar the cooled ends broke off and the bar floated between its fixed end spheres with a net
pore-network force of 0.65 N; the relaxation's fictitious dynamics accelerated it for ever and
stalled at an unbalanced-force ratio 2.8e-3 (tolerance 1e-3). Here four mutually bonded spheres
(each on three bonds, so none is a rattler) touch no fixed sphere and carry a sideways force on one
of them: a net force and a net moment about their centre of mass.
"""

import numpy as np
import pytest

from cosim.component import StepFailed
from cosim.fields import FieldStore
from cosim.specimen import Specimen
from solvers.mechanics.dem import DemMechanics

R = 1e-3  # [m]
F = 2e-2  # [N] on sphere 0, along y


def floating_tetrahedron(options=None):
    """Spheres 0-3 on a regular tetrahedron of edge 1.9 R, all six pairs bonded; sphere 4 fixed, 6 R away, touching none."""
    e = 1.9 * R
    tet = np.array([[0, 0, 0], [e, 0, 0], [e / 2, e * np.sqrt(3) / 2, 0], [e / 2, e / (2 * np.sqrt(3)), e * np.sqrt(2 / 3)]])
    pos = np.vstack([tet, [[0, 0, 6 * R]]])
    bonds = [[a, b] for a in range(4) for b in range(a + 1, 4)]
    spec = Specimen(pos, [R] * 5, [[-2 * R] * 3, [4 * R, 4 * R, 8 * R]], bonds=bonds)
    dem = DemMechanics(spec, options={"mode": "quasi_static", "boundaries": [{"indices": [4], "kind": "fixed"}],
                                      "fluid_forces": True, **(options or {})})
    fields = FieldStore()
    dem.initialize(None, fields)
    force = np.zeros((5, 3))
    force[0, 1] = F
    fields["particle.fluid_force"] = force
    dem.receive(fields)
    return dem


def test_a_body_cut_off_from_its_supports_relaxes_in_place():
    dem = floating_tetrahedron()
    x0 = dem.positions.copy()
    dem.step(1e-3)
    assert dem.last_unbalanced < dem.options.tolerance
    # inertia relief: the rigid motion is held, so the centre of mass stays (rigid drift would be F/M t^2/2 per step)
    centre = lambda x: x[:4].mean(axis=0)  # equal masses
    np.testing.assert_allclose(centre(dem.positions), centre(x0), rtol=0, atol=1e-6 * R)  # 1e-6 R: relaxation residual
    # inertia relief by hand: the relieved load on sphere 0 is F - m (a + alpha x d0), a = F / 4m,
    # alpha = J^-1 (d0 x F), J = sum_i m (|d_i|^2 1 - d_i d_i^T) + I_i 1 (rigid body of four spheres); its three bonds carry it
    m, inertia = dem.masses[0], dem.inertias[0]
    d = x0[:4] - centre(x0)
    J = sum(m * (di @ di * np.eye(3) - np.outer(di, di)) + inertia * np.eye(3) for di in d)
    load = np.array([0, F, 0])
    alpha = np.linalg.solve(J, np.cross(d[0], load))
    relieved0 = load - m * (load / (4 * m) + np.cross(alpha, d[0]))
    assert abs(relieved0[1]) < 0.74 * F  # the rotational part matters: the translational share alone would be 0.75 F
    fn, fs = dem.bond_forces()
    bonds0 = [0, 1, 2]  # pairs (0,1), (0,2), (0,3): force on sphere j, the one on sphere 0 is minus it
    x = dem.positions
    n = (x[[1, 2, 3]] - x[0]) / np.linalg.norm(x[[1, 2, 3]] - x[0], axis=1)[:, None]
    on0 = -(fn[bonds0, None] * n + fs[bonds0]).sum(axis=0)
    np.testing.assert_allclose(on0, -relieved0, rtol=0, atol=5e-3 * F)  # 5e-3 F: the 1e-3 unbalanced-ratio tolerance x 4 spheres


def test_without_inertia_relief_the_body_accelerates_and_the_step_fails():
    """The pre-fix behaviour (``rattler_contacts = 0`` turns the relief off with the rattler rules): no equilibrium."""
    dem = floating_tetrahedron({"rattler_contacts": 0, "max_iterations": 20_000})
    with pytest.raises(StepFailed, match="mechanics.max_iterations"):
        dem.step(1e-3)
