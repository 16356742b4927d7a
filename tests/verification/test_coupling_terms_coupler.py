"""The coupler carries the mesh motion into the pores: after a macro step in which mechanics moved a
sphere, every pore's volume in the network is the moved mesh's cell volume.

Reference: the mesh's own cell volumes after the move (V' = |det[x1-x0, x2-x0, x3-x0]| / 6 of the
moved nodes, checked against a moved tetrahedron in test_coupling_terms_hydraulics.py); the network
integrates V' = V + dt dV/dt with the rate the coupler publishes, so a sign or a factor on that rate
shows here. With the pores sealed, their total mass is unchanged.
"""

import math

import numpy as np

from cosim.mesh import build_mesh
from cosim.specimen import Specimen
from couplers.sequential import SequentialCoupler
from solvers.hydraulics import create_vpn_implicit


class Mover:
    """A stand-in for mechanics: sphere 1 approaches sphere 0 at 2 nm/s (pores of ~0.1 mm change by ~1e-5: ~2e4 Pa in water)."""

    name, reads, writes = "mechanics", frozenset(), frozenset({"particle.position"})

    def __init__(self, x):
        self.x = np.array(x, float)

    def initialize(self, mesh, fields):
        pass

    def max_dt(self):
        return math.inf

    def step(self, dt):
        self.x[1, 0] -= 2e-9 * dt

    def receive(self, fields):
        pass

    def publish(self, fields):
        fields["particle.position"] = self.x

    save_state = restore_state = on_remesh = lambda self, *a: None  # noqa: E731


def test_pore_volumes_follow_the_moved_mesh_through_the_coupler():
    spec = Specimen([[1.0e-3, 1e-3, 1e-3], [2.2e-3, 1e-3, 1e-3]], [5e-4, 5e-4], [[0, 0, 0], [3.2e-3, 2e-3, 2e-3]])
    mesh = build_mesh(spec, 16)
    vpn = create_vpn_implicit({"liquid": {"backend": "linear", "fluid": "water"}})
    coupler = SequentialCoupler([Mover(spec.positions), vpn], dt=1.0, mesh=mesh, particle_count=2)
    coupler.initialize()
    v0, m0 = vpn.volume.copy(), vpn.liquid_mass.sum()
    for _ in range(2):
        coupler.advance()
        # the network's pore volumes are the moved mesh's (one product and sum per step: round-off,
        # cells of ~1e-12 m^3 against rates of ~1e-14 m^3/s)
        np.testing.assert_allclose(vpn.volume, mesh.volumes[mesh.fluid_cells], rtol=1e-9, atol=0)
    moved = np.abs(vpn.volume / v0 - 1)
    assert moved.max() > 1e-6  # the motion did change the pores (by ~1e-5), 1e4 times the tolerance above
    assert abs(vpn.liquid_mass.sum() - m0) <= 1e-12 * m0  # sealed: the mass stays
