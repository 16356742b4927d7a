"""A remesh that a refused step made for the cells' quality is kept by its shorter retry
(couplers/remesh_policy.py, "kept across a retry").

The scene: sphere 0 of the two-sphere box moves up at 0.02 m/s, so the worst cell's volume ratio
falls by 0.15 per 0.1 s step (0.85 at 0.1 s, 0.70 at 0.2 s: the squeezer of test_remesh_policy).
Quality 0.45. The step 0.2 -> 0.3 s reaches 0.55 and predicts 0.55 - 0.15 = 0.40 < 0.45 for the
next step, so it remeshes; a later component refuses that step on the new mesh (as the pore
network did on the §4 flux bar at 3.90 s). Its halved retry (0.2 -> 0.25 s) reaches 0.626 and, on
its own, predicts 0.626 - 2 * 0.075 = 0.476 > 0.45 (its motion is half, over the policy's horizon
of the refused step), so without the kept remesh the later component steps on the very cells
the longer step had to rebuild (ratio 0.626 instead of a fresh mesh), and the remesh comes a step
later. Expected values: the linear trend above (the policy's own extrapolation formula).
"""

import math

from cosim.component import StepFailed
from couplers import RemeshPolicy, SequentialCoupler
from tests.couplers.test_remesh_policy import Squeezer, packing_run


class RefusesTheFirstNewMesh:
    """A component after the motion that refuses its first step on the first rebuilt mesh (once:
    its refusal count is not part of its saved state), and records the mesh of each step it takes."""

    name = "hydraulics"
    reads = frozenset()
    writes = frozenset()

    def __init__(self):
        self.coupler, self.refused, self.stepped = None, 0, []

    def initialize(self, mesh, fields):
        pass

    max_dt = lambda self: math.inf  # noqa: E731
    receive = publish = on_remesh = lambda self, *a: None  # noqa: E731
    save_state = lambda self: {}  # noqa: E731
    restore_state = lambda self, state: None  # noqa: E731

    def step(self, dt):
        mesh = self.coupler.mesh
        if mesh.epoch == 1 and not self.refused:
            self.refused += 1
            raise StepFailed("refuses the first step on a new mesh")
        self.stepped.append((round(self.coupler.time + dt, 9), mesh.epoch, float(RemeshPolicy.ratios(mesh).min())))


def refused_coupler(velocity, breaks=(), on_bond_break=False):
    spec, mesh, run = packing_run()
    later = RefusesTheFirstNewMesh()
    c = SequentialCoupler([Squeezer(spec, velocity, breaks=breaks), later], dt=0.1, mesh=mesh, particle_count=2,
                          remesher=run.remesher, remesh_policy=RemeshPolicy(quality=0.45, on_bond_break=on_bond_break),
                          adaptive=True, dt_min=1e-3, growth=1.0)
    later.coupler = c
    return c, later


def squeezed_and_refused(end):
    c, later = refused_coupler([0, 0, 0.02])
    reasons = []
    c.run(end, on_step=lambda coupler, record: reasons.append(coupler.scheme_state["remesh.reason"]))
    return c, later, reasons


def test_the_retry_of_a_step_refused_after_a_quality_remesh_remeshes_too():
    c, later, reasons = squeezed_and_refused(0.4)
    assert later.refused == 1
    retried = c.records[2]
    assert (round(retried.time, 9), retried.retries) == (0.25, 1)
    assert retried.remeshed
    assert reasons[2].startswith("kept from the refused longer step: cell volume ratio predicted to fall to 0.4")
    # the later component stepped on the fresh mesh in the retry, not on the old cells (0.626 there)
    assert later.stepped[2][:2] == (0.25, 1)
    assert later.stepped[2][2] == 1.0  # the mesh rebuilt from that packing: every ratio is 1
    # the kept order was used once: the next steps run on that mesh (0.947, 0.895, ... by 0.05 per
    # 0.05 s step, the same sphere speed on the new cells)
    assert [r.remeshed for r in c.records[3:]] == [False] * (len(c.records) - 3)
    assert "remesh.kept" not in c.scheme_state
    assert min(q for _, _, q in later.stepped) >= 0.45  # no component ever stepped on a cell below quality


def test_a_remesh_for_bond_breaks_is_not_kept_by_the_retry():
    """The squeezer at rest breaks a bond at 0.28 s: the step 0.2 -> 0.3 s remeshes for that alone
    and is refused; its retry to 0.25 s breaks no bond and has no reason to remesh; the step after
    it, to 0.3 s, breaks the bond and remeshes for it."""
    c, later = refused_coupler([0, 0, 0], breaks=[0.28], on_bond_break=True)
    c.run(0.3)
    assert later.refused == 1
    assert [(round(r.time, 9), r.retries, r.remeshed) for r in c.records] == [(0.1, 0, False), (0.2, 0, False),
                                                                            (0.25, 1, False), (0.3, 0, True)]
    assert [epoch for _, epoch, _ in later.stepped] == [0, 0, 0, 1]
    assert "remesh.kept" not in c.scheme_state
