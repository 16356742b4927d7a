"""The pore pressure's force on the particles as the transpose of the pores' volume rates
(``hydraulics.pressure_force = "volume_work"``, solvers/hydraulics/vpn/network.py ``add_volume_work_forces``).

Expected values:
- the power of the forces on any rigid translation of the particles equals the network's pressure-volume
  work, :math:`\\sum_o F_o \\cdot v_o = \\sum_c (P_c - P_{ref}) \\dot V_c`, with :math:`\\dot V_c` the volume rate the
  coupler computes from the moved mesh (``SharedMesh.move_nodes``, a finite difference here: round-off and
  the O(dt) curvature of the volumes in the nodes);
- the network publishes it with ``hydraulics.pressure_force = "volume_work"`` (the channels' wall shear on top,
  as with the face law);
- it differs from the face law ``(P - P_ref) A n`` (the paper's) on a single pore by the factor 1/3 of a tetrahedron's
  volume derivative, :math:`V = A h / 3` (closed form).
"""

import numpy as np

from cosim.mesh import build_mesh
from cosim.specimen import random_packing
from cosim.fields import FieldStore
from solvers.hydraulics import create_vpn_implicit
from solvers.hydraulics.vpn.network import add_volume_work_forces, interface_faces, particle_fluid_forces


def _mesh():
    s = random_packing([0.006, 0.006, 0.012], (0.001, 0.0015), porosity=0.3, overlap=0.6, cut=True, seed=1)
    return s, build_mesh(s, 8)


def test_the_power_on_a_rigid_motion_is_the_pressure_volume_work():
    s, m = _mesh()
    rng = np.random.default_rng(0)
    p = rng.normal(scale=1e5, size=m.n_vp)
    force = np.zeros((s.n_particles, 3))
    add_volume_work_forces(force, m, p)
    v = rng.normal(size=(s.n_particles, 3))  # a velocity per particle [m/s]
    dt = 1e-9
    ride = m.node_particle >= 0
    nodes = m.nodes.copy()
    nodes[ride] += dt * v[m.node_particle[ride]]
    rate = m.move_nodes(nodes, dt)[m.fluid_cells]
    power = float(np.sum(force * v))
    work = float(np.sum(p * rate))
    # the finite-difference rate carries the volumes' second order in the motion (dt |v| ~ 1e-9 m of
    # ~1e-4 m cells: ~1e-5 relative) and the round-off of differences of 1e-12 m^3 volumes
    assert abs(power - work) < 1e-4 * np.sum(np.abs(p * rate)), (power, work)
    # a factor 2 or a sign would miss by far more
    assert abs(power) > 1e-3 * np.sum(np.abs(p * rate))


def test_the_network_publishes_the_volume_work_force_when_asked():
    s, m = _mesh()
    forces, excess = {}, {}
    for law in ("faces", "volume_work"):
        comp = create_vpn_implicit({"liquid": {"backend": "linear", "fluid": "water"}, "pressure_force": law,
                                    "contact_channels": False})
        fields = FieldStore()
        fields.set_size("particle", s.n_particles)
        comp.initialize(m, fields)
        comp.impose(pressure=np.linspace(1e5, 3e5, m.n_vp))
        forces[law], excess[law] = comp.fluid_forces(s.n_particles), comp.pressure - comp.reference_pressure
    expected = np.zeros((s.n_particles, 3))
    add_volume_work_forces(expected, m, excess["volume_work"])
    shear = forces["faces"] - particle_fluid_forces(s.n_particles, m, interface_faces(m), excess["faces"], None)
    assert np.abs(shear).max() > 0  # the face channels' wall shear is there, on top of either law
    # the same shear on top of the volume work: round-off of sums of ~0.1 N terms
    assert np.allclose(forces["volume_work"], expected + shear, rtol=0, atol=1e-12 * np.abs(forces["faces"]).max())
    assert np.abs(forces["volume_work"] - forces["faces"]).max() > 0.1 * np.abs(forces["faces"]).max()  # two laws


def test_one_pore_against_the_face_law():
    # a single tetrahedron: three nodes on particle 0 (the base, area A in z = 0), the apex on particle 1
    class Mesh:
        nodes = np.array([[0.0, 0, 0], [1e-3, 0, 0], [0, 1e-3, 0], [0, 0, 2e-3]])
        cells = np.array([[0, 1, 2, 3]])
        fluid_cells = np.array([0])
        node_particle = np.array([0, 0, 0, 1])
        n_vp = 1

    force = np.zeros((2, 3))
    add_volume_work_forces(force, Mesh, np.array([3e5]))
    area = 0.5e-6  # the base triangle [m^2]
    # V = A h / 3: moving the base down by dz grows V by A dz / 3, so the fluid pushes particle 0 down by p A / 3
    # and the apex's particle up by as much (the face law would push particle 0 by the whole p A)
    assert np.allclose(force[0], [0.0, 0.0, -3e5 * area / 3], rtol=1e-12, atol=0)
    assert np.allclose(force[1], [0.0, 0.0, 3e5 * area / 3], rtol=1e-12, atol=0)
