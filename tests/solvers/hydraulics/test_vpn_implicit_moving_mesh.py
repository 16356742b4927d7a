"""The implicit single-phase VPN on a moving mesh: the kept LU serves the slightly moved network.

Expected values: the same step solved with a fresh factorisation of the moved network's Newton
matrix (the reference: scipy SuperLU of that matrix itself); refinement with the kept factors goes
to a relative residual of 1e-13 (solvers.thermal.linear_solvers.REFINE_RTOL), so both agree to
round-off of the pressures.
"""

import numpy as np

from cosim.fields import FieldStore
from cosim.mesh import SharedMesh
from solvers.hydraulics import create_vpn_implicit
from solvers.thermal.linear_solvers import SparseSolver

BOX = [[0, 0, 0], [4e-3, 2e-3, 2e-3]]
OPTIONS = {"gamma": 0.2, "liquid": {"backend": "linear", "fluid": "water"},
           "boundary": {"xmin": {"kind": "pressure", "value": 3e5}, "xmax": {"kind": "pressure", "value": 1e5}}}
DT = 1e-6  # [s]: ~30 pore relaxation times, so the pressures carry the flow, not only the compression


def moved_network(shift: float, fresh_after: int | None = None, steps: int = 6):
    """A fluid box network stepped ``steps`` times while its nodes drift by ``shift`` of the box
    per step (a DEM-like motion, every cell's volume changing); with ``fresh_after = k`` the
    solver is replaced before step k, so that step factorises its own matrix."""
    mesh = SharedMesh.structured_box(BOX, (8, 4, 4), solid=False)
    comp = create_vpn_implicit(OPTIONS)
    fields = FieldStore()
    comp.initialize(mesh, fields)
    rng = np.random.default_rng(3)
    direction = rng.uniform(-1.0, 1.0, mesh.nodes.shape) * 4e-3
    for k in range(steps):
        fields["cell.volume_rate"] = mesh.move_nodes(mesh.nodes + shift * direction, DT)
        comp.receive(fields)
        if k == fresh_after:
            comp._solver = SparseSolver("direct", "hydraulics.vpn_implicit")
            comp._solver.refactor_after = 8
        comp.step(DT)
    return comp


def test_a_slightly_moved_network_reuses_its_factorisation():
    comp = moved_network(1e-5)
    # one LU for six steps on six different meshes: each later Newton matrix (within ~1e-5 of the
    # first) is solved by refinement with it
    assert comp.factorisations == 1
    assert comp._solver.reuses >= 5
    # linear water at fixed conductances: the Newton matrix is the exact Jacobian, so one update per step
    # converges when its linear solve is exact (a solve refined only to 1e-4 needs a second update)
    assert comp.newton_iterations == 6


def test_refinement_with_the_kept_factors_gives_the_fresh_factorisation_result():
    reused, fresh = moved_network(1e-5), moved_network(1e-5, fresh_after=5)
    assert fresh.factorisations == 1 and reused.factorisations == 1  # the fresh run: its own LU at step 5
    # both solve the same Newton systems to relative residuals <= 1e-13 (refined) and ~1e-16 (fresh LU);
    # pressures ~1e5 Pa, so 1e-9 relative (1e-4 Pa) is far above that round-off and far below a stale answer
    # (the matrix changed by ~1e-5 relative per step: a solve with the old matrix would be off by ~1 Pa)
    np.testing.assert_allclose(reused.pressure, fresh.pressure, rtol=1e-9, atol=0)
    np.testing.assert_allclose(reused.liquid_mass, fresh.liquid_mass, rtol=1e-12, atol=0)


def test_a_large_move_refactorises():
    # 5 % of the box per step changes the Newton matrix beyond REUSE_MAX_CHANGE: new factors each time
    comp = moved_network(5e-3, steps=3)
    assert comp.factorisations >= 2
