"""A motion that inverts cells whatever the step (a quasi-static packing snapping when a bond breaks):
the adaptive coupler accepts that step and remeshes at its end instead of halving it to dt_min.
The rule (couplers.base.Coupler._maybe_remesh): an inversion that does not shrink in proportion to
the step is a jump."""

import numpy as np
import pytest
from scipy import sparse

from cosim.component import StepFailed
from couplers import RemeshPolicy, SequentialCoupler
from tests.couplers.test_remesh_policy import Squeezer, packing_run


class Jumper(Squeezer):
    """Sphere 0 jumps by ``velocity`` [m] (a displacement, not a speed) in the step that reaches
    ``at`` [s], however short that step is (as a quasi-static DEM's snap after a bond break)."""

    def __init__(self, specimen, jump, at):
        super().__init__(specimen, jump)
        self.at = at

    def step(self, dt):
        if self.t < self.at <= self.t + dt * (1 + 1e-12):
            self.x[0] += self.v
        self.t += dt


def jump_coupler(dt_min=1e-9, seen=None):
    spec, mesh, run = packing_run()

    def remesher(old, fields):  # records the smallest cell volume of each mesh handed to the remap
        if seen is not None:
            seen.append(float(old.volumes.min()))
        return run.remesher(old, fields)
    # 0.1 m up: the sphere (radius 0.15 m) from z = 0.5 to 0.6 m; cells above it invert (the smooth
    # squeezer inverts cells with 30 mm in one step)
    return SequentialCoupler([Jumper(spec, [0, 0, 0.1], at=0.25)], dt=0.1, mesh=mesh, particle_count=2,
                             remesher=remesher, remesh_policy=RemeshPolicy(quality=0.2, on_bond_break=False),
                             adaptive=True, dt_min=dt_min, growth=1.5)


def test_a_jump_that_inverts_cells_whatever_the_step_is_accepted_and_remeshed():
    seen = []
    c = jump_coupler(seen=seen)
    c.run(0.6)
    assert c.time == pytest.approx(0.6, abs=1e-12)
    accepted = [r for r in c.records if r.accepted_inversion]
    assert len(accepted) == 1 and accepted[0].remeshed  # the one jump, remeshed at the end of its step
    assert np.all(c.mesh.volumes > 0)  # the rebuilt mesh has no inverted cell
    # the cell data are handed on from the mesh at the step's start, which had none either (from the
    # inverted one, a cell's capacity rho c V would be negative)
    assert seen and min(seen) > 0
    # the rule needs one refused step and one shorter one that inverts as much: a handful of halvings,
    # not the ~27 that reach dt_min = 1e-9 s from 0.1 s
    assert sum(r.retries for r in c.records) <= 3
    assert min(r.dt for r in c.records) > 1e-3  # no Zeno steps toward the jump
    # the halving that led to the accepted step did not help: the next step is not shorter than the refused one
    k = c.records.index(accepted[0])
    assert c.records[k + 1].dt >= 2 * accepted[0].dt * (1 - 1e-12)


def test_jumps_at_every_step_do_not_shrink_the_step():
    """A bond breaking (a jump) in every step: the step size stays (it would halve every step if the
    accepted step's halving counted)."""
    spec, mesh, run = packing_run()

    class EveryStep(Jumper):
        def step(self, dt):
            self.x[0] += self.v * (1 if self.t >= 0.05 else 0)  # a jump in every step after 0.05 s
            self.v = -self.v  # back and forth, so the sphere stays in the box
            self.t += dt

    c = SequentialCoupler([EveryStep(spec, [0, 0, 0.1], at=0.0)], dt=0.1, mesh=mesh, particle_count=2,
                          remesher=run.remesher, remesh_policy=RemeshPolicy(quality=0.2, on_bond_break=False),
                          adaptive=True, dt_min=1e-6, growth=1.0)
    c.run(1.0)
    steps = [r.dt for r in c.records]
    assert min(steps) >= 0.025 * (1 - 1e-12), steps  # one halving per jump at most, not one more per step


def test_without_the_rule_the_jump_halves_the_step_to_the_floor():
    """The failure this rule removes: if every inversion is refused, the step halves down to dt_min."""
    c = jump_coupler(dt_min=1e-4)
    c._inversion_is_a_jump = lambda volume, dt: False  # the old behaviour: every inversion refused
    with pytest.raises(StepFailed, match="failed down to"):
        c.run(0.6)


def test_a_smooth_motion_is_still_refused_and_retried_before_inversion():
    """Proportional motion (0.3 m/s, inverting cells within a 0.1 s step): the inverted volume falls
    at least in proportion to the step, so nothing is accepted inverted (as before the rule)."""
    spec, mesh, run = packing_run()
    c = SequentialCoupler([Squeezer(spec, [0, 0, 0.3])], dt=0.1, mesh=mesh, particle_count=2, remesher=run.remesher,
                          remesh_policy=RemeshPolicy(quality=0.2, on_bond_break=False), adaptive=True, dt_min=1e-4)
    c.run(0.3)
    assert any(r.retries for r in c.records) and not any(r.accepted_inversion for r in c.records)


def test_remap_from_an_inverted_mesh_keeps_energy_and_mass_per_phase():
    """Cell energy [J] and pore masses per phase [kg] on a mesh with inverted cells, remapped to a
    fresh mesh: totals kept to 1e-12 relative (the fractions' columns sum to 1 exactly up to
    round-off, cosim.mesh.remap), and no fraction is negative (an inverted cell gives with |V|)."""
    spec, mesh, run = packing_run()
    moved = mesh.nodes.copy()
    top = np.argsort(moved[:, 2])[-len(moved) // 3:]
    moved[top[: len(top) // 2], 2] -= 0.6  # fold part of the upper nodes through their neighbours
    mesh.move_nodes(moved, 1.0)
    assert np.count_nonzero(mesh.volumes <= 0) > 0  # the old mesh really has inverted cells
    assert mesh.n_vp > 0
    new, remap = run.remesher(mesh, {"particle.position": spec.positions, "particle.radius": spec.radii})
    assert remap.F.min() >= 0 and sparse.find(remap.F_vp)[2].min() >= 0
    rng = np.random.default_rng(3)
    energy = rng.uniform(-1.0, 2.0, mesh.n_cells) * mesh.volumes  # signed like rho c V T of an inverted cell
    moved_energy = remap.cells_extensive(energy)
    assert len(moved_energy) == new.n_cells
    assert abs(moved_energy.sum() - energy.sum()) <= 1e-12 * np.abs(energy).sum()  # round-off of a sparse product
    for phase in range(2):  # liquid and gas mass per pore
        mass = rng.uniform(0.0, 1.0, mesh.n_vp)
        moved_mass = remap.vp_extensive(mass)
        assert abs(moved_mass.sum() - mass.sum()) <= 1e-12 * mass.sum()  # round-off
        assert moved_mass.min() >= 0
