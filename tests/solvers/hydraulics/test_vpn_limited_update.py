"""The limited step's update (solvers/hydraulics/vpn/implicit_limited.py): the part correction taken from the
limited solve's own residual, one flux-form residual per limited step after the start's.

Expected values:
- the limited solve's residual is :math:`R - J\\,\\delta` (the affine residual at :math:`P - \\delta`,
  newton_lu.py "Limited solves"), here against the sparse product ``R - J @ delta``;
- the count of residual evaluations: the step's start and the corrected pressures (implicit_limited.py's
  module docstring), against three before (the line search's at ``P - delta`` as well);
- mass: the total after the steps is the initial one minus what left through the held faces (the commit's
  per-part conservation, implicit.py).
"""

import numpy as np
import pytest

from cosim.component import StepFailed

from solvers.hydraulics.vpn.implicit_system import StepSystem
from solvers.hydraulics.vpn.newton_lu import RECYCLED, NewtonLU

from tests.solvers.hydraulics.test_vpn_limited_refinements import LINEAR, grid_network, newton_matrix, stepped


def test_the_limited_solve_keeps_its_residual_r_minus_j_delta():
    pattern, ends, g, compliance = grid_network()
    rng = np.random.default_rng(2)
    drift = rng.uniform(-1.0, 1.0, len(compliance))
    smooth = np.linspace(0.0, 1.0, len(compliance))
    solver = NewtonLU()
    for t in range(RECYCLED + 1):
        J = newton_matrix(pattern, ends, g, compliance * (1.0 + 1e-2 * t * drift))
        R = np.sin(3.0 * smooth + 0.1 * t) + 1e-2 * rng.standard_normal(len(smooth))
        delta = solver.solve(J, R, pattern, recycle=True, max_refinements=1)
    assert solver.limited
    expected = R - J @ delta
    # nonzero: one refinement step leaves a residual (it is not the exact solve)
    assert np.max(np.abs(expected)) > 1e-8 * np.max(np.abs(R))
    # 1e-12 of |R|: round-off of the two products (J's entries are O(10), cond ~1e2)
    np.testing.assert_allclose(solver.limited_residual, expected, rtol=0, atol=1e-12 * np.max(np.abs(R)))


def test_a_limited_step_evaluates_two_flux_residuals(monkeypatch):
    calls = []
    inner = StepSystem.residual_norm

    def counted(self, P, rho):
        calls.append(1)
        return inner(self, P, rho)

    monkeypatch.setattr(StepSystem, "residual_norm", counted)
    counts = []
    import solvers.hydraulics.vpn.implicit as implicit
    step = implicit.ImplicitPoreNetwork.step

    def counted_step(self, dt):
        calls.clear()
        step(self, dt)
        counts.append((len(calls), self._solver.limited))

    monkeypatch.setattr(implicit.ImplicitPoreNetwork, "step", counted_step)
    comp, mass0, pairs = stepped(LINEAR | {"max_refinements": 1}, steps=12)
    limited = [n for n, was_limited in counts if was_limited]
    assert limited and all(n == 2 for n in limited)  # the start's and the corrected pressures'
    # the others: the start's, the line search's and the part shift's check (not limited: no correction)
    assert all(n >= 2 for n, was_limited in counts if not was_limited)
    # the total: the initial mass minus what left through the held faces; 1e-13 relative is round-off of
    # the sums of 128 pore masses over 12 steps (test_vpn_limited_refinements.py's bound)
    assert abs(float(comp.liquid_mass.sum()) - (mass0 - comp.boundary_outflow)) <= 1e-13 * mass0


def test_a_failed_commit_after_a_receive_restores_the_pores_and_keeps_the_restart_pending(monkeypatch):
    # the commit's rollback snapshot (implicit._commit_snapshot) keeps the pore arrays by reference and, after a
    # receive, the sums too (the commit replaces them): a commit that fails there (_update_state raises after the
    # sums were restarted and added to) must leave the state of save_state as before, and the averages'
    # restart still pending (the next step starts them again, as without the failure)
    from cosim.testing import states_equal

    comp, _, _ = stepped(LINEAR, steps=2)
    comp.step(1e-6)  # a second step since the last receive: the sums hold two steps
    fields = {"cell.volume_rate": np.zeros(comp.mesh.n_cells)}
    comp.receive(fields)
    assert comp._reset_pending
    before = comp.save_state()

    def broken(*args, **kwargs):
        raise FloatingPointError("pore 0 has a non-finite pressure")

    monkeypatch.setattr(comp, "_update_state", broken)
    with pytest.raises(StepFailed, match="vpn_implicit"):
        comp.step(1e-6)
    monkeypatch.undo()
    after = comp.save_state()
    before.pop("lu"), after.pop("lu")
    assert states_equal(before, after) is None
    assert comp._reset_pending
    # and the step then taken restarts the averages: their time is its own step's alone (without the pending
    # restart, the two steps' before it as well)
    assert comp._sum_t > 1e-6
    comp.step(1e-6)
    assert comp._sum_t == 1e-6
