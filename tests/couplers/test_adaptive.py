"""Adaptive macro steps, rollback, stop times, the sub-step limit and non-finite detection."""

import math

import numpy as np
import pytest

from cosim.component import StepFailed, StepTooLargeError
from cosim.mesh import SharedMesh
from couplers import JacobiCoupler, NonFiniteError, SequentialCoupler, StrangCoupler, SubstepLimitError
from couplers.linear_toys import Fragile, gather, monolithic_exact, toy_components, toy_store, toy_system




class Counter:
    """Integrates y' = x (x received); a second component whose state must be rolled back too."""

    name = "counter"
    reads = frozenset({"cell.temperature"})
    writes = frozenset({"vp.pressure"})

    def initialize(self, mesh, fields):
        self.y = np.zeros(mesh.n_vp)

    max_dt = lambda self: math.inf  # noqa: E731

    def receive(self, fields):
        self.x = fields["cell.temperature"].copy()

    def step(self, dt):
        self.y = self.y + dt * self.x

    def publish(self, fields):
        fields["vp.pressure"] = self.y

    def save_state(self):
        return {"y": self.y.copy()}

    def restore_state(self, state):
        self.y = state["y"].copy()

    on_remesh = lambda self, remap: None  # noqa: E731


@pytest.fixture
def mesh():
    return SharedMesh.structured_box([[0, 0, 0], [1, 1, 1]], (1, 1, 1), solid=False)


def test_failed_step_is_rolled_back_and_retried_with_half_the_step(mesh):
    """Counter runs first, so when Fragile refuses, Counter has already stepped: the rollback must
    undo it. With exact sub-flows the answer is Lie's closed form for the steps actually taken:
    y_{k+1} = y_k + h_k x_k, x_{k+1} = x_k exp(-h_k)."""
    frag = Fragile(breaks_above=0.3)
    c = SequentialCoupler([Counter(), frag], dt=1.0, mesh=mesh, adaptive=True, dt_min=0.01, dt_max=1.0, growth=1.5)
    c.run(3.0)
    assert c.time == 3.0
    dts = [r.dt for r in c.records]
    assert max(dts) <= 0.3 and c.records[0].retries == 2  # 1.0 -> 0.5 -> 0.25
    assert c.records[0].dt == 0.25 and c.records[1].dt == 0.25  # no growth right after a retry
    x, y = 1.0, 0.0
    for h in dts:
        y, x = y + h * x, x * math.exp(-h)
    assert np.allclose(c.fields["vp.pressure"], y, rtol=1e-13)  # round-off of the sums
    assert np.allclose(c.fields["cell.temperature"], x, rtol=1e-13)
    assert math.isclose(sum(dts), 3.0, rel_tol=1e-12)


def test_steps_grow_back_after_successes_up_to_dt_max(mesh):
    frag = Fragile(breaks_above=10.0)
    c = SequentialCoupler([frag], dt=0.1, mesh=mesh, adaptive=True, dt_min=0.01, dt_max=0.4, growth=1.5)
    c.run(2.0)
    dts = [r.dt for r in c.records]
    assert dts[:4] == pytest.approx([0.1, 0.15, 0.225, 0.3375], rel=1e-12)  # x1.5 per success
    assert max(dts) == pytest.approx(0.4, rel=1e-12)  # capped at dt_max
    assert c.time == 2.0 and c.scheme_state is not None


def test_below_dt_min_the_failure_is_raised(mesh):
    c = SequentialCoupler([Fragile(breaks_above=1e-3)], dt=1.0, mesh=mesh, adaptive=True, dt_min=0.1)
    with pytest.raises(StepFailed, match=r"failed down to .*coupling.dt_min = 0.1 s.*fragile: Newton not converged"):
        c.advance()
    assert c.time == 0.0 and np.allclose(c.fields["cell.temperature"], 1.0)  # rolled back


def test_without_adaptive_a_failure_propagates(mesh):
    c = SequentialCoupler([Fragile(breaks_above=0.5)], dt=1.0, mesh=mesh)
    with pytest.raises(StepFailed, match="fragile: Newton not converged"):
        c.advance()


def test_stop_times_are_hit_exactly(mesh):
    """Frames at fixed times: 0.25 and 0.6 within steps of 0.2 shorten the steps that cross them."""
    seen = []
    c = SequentialCoupler([Fragile(10.0)], dt=0.2, mesh=mesh)
    c.run(1.0, on_step=lambda cp, r: seen.append(cp.time), stop_times=[0.25, 0.6])
    assert 0.25 in seen and 0.6 in seen and seen[-1] == 1.0
    assert np.all(np.diff(seen) > 0) and np.all(np.diff([0.0] + seen) <= 0.2 * (1 + 1e-12))
    assert np.allclose(c.fields["cell.temperature"], math.exp(-1.0), rtol=1e-13)  # exact flow, round-off


class Stiff:
    """An explicit component with a tiny stability limit (as the explicit VPN on a packing mesh)."""

    name = "hydraulics"
    reads = frozenset()
    writes = frozenset({"vp.pressure"})

    def initialize(self, mesh, fields):
        self.p, self.steps = np.zeros(mesh.n_vp), 0

    max_dt = lambda self: 2e-15  # noqa: E731

    def step(self, dt):
        self.steps += 1

    receive = on_remesh = restore_state = lambda self, *a: None  # noqa: E731
    save_state = lambda self: {}  # noqa: E731

    def publish(self, fields):
        fields["vp.pressure"] = self.p


def test_absurd_sub_cycling_is_refused_before_it_starts(mesh):
    stiff = Stiff()
    c = SequentialCoupler([stiff], dt=1.0, mesh=mesh, backends={"hydraulics": "hydraulics.vpn"},
                          alternatives={"hydraulics": 'hydraulics.backend = "vpn_implicit"'})
    with pytest.raises(SubstepLimitError, match=r'^hydraulics.vpn would need 5.56e\+14 sub-steps of its max_dt 2e-15 s '
                       r'for a macro step of 1 s, more than coupling.max_substeps = 1e\+06: use the implicit backend '
                       r'hydraulics.backend = "vpn_implicit"'):
        c.advance()
    assert stiff.steps == 0  # refused before a single sub-step


def test_scene_alternative_comes_from_the_registry():
    from cosim.scene import scene_from_dict
    from couplers.options import implicit_alternatives

    scene = scene_from_dict({"specimen": {"size": [1, 1, 1]}, "mesh": {"structured": [1, 1, 1]},
                             "hydraulics": {"backend": "vpn"}, "coupling": {"dt": 1.0}, "time": {"end": 1.0}})
    assert implicit_alternatives(scene) == {"hydraulics": 'hydraulics.backend = "vpn_implicit"'}


class Blows:
    """Publishes NaN at cell 3 once its clock passes 0.25 s."""

    name = "thermal"
    reads = frozenset()
    writes = frozenset({"cell.temperature"})

    def initialize(self, mesh, fields):
        self.t, self.n = 0.0, mesh.n_cells

    max_dt = lambda self: math.inf  # noqa: E731

    def step(self, dt):
        self.t += dt

    def publish(self, fields):
        x = np.ones(self.n)
        if self.t > 0.25:
            x[3] = np.nan
        fields["cell.temperature"] = x

    receive = on_remesh = lambda self, *a: None  # noqa: E731
    save_state = lambda self: {"t": self.t}  # noqa: E731

    def restore_state(self, s):
        self.t = s["t"]


def test_non_finite_values_are_reported_naming_component_field_and_entity(mesh):
    c = SequentialCoupler([Blows()], dt=0.1, mesh=mesh, backends={"thermal": "thermal.fvm"})
    with pytest.raises(NonFiniteError, match=r"^thermal.fvm published a non-finite cell.temperature at cell 3 "):
        c.run(1.0)
    assert len(c.records) == 2  # steps to 0.1 and 0.2 were good


@pytest.mark.parametrize("cls", [SequentialCoupler, StrangCoupler, JacobiCoupler])
def test_adaptive_rollback_restores_every_component_bit_for_bit(cls):
    """A run retried from a rollback equals a run that never failed: toy blocks refusing steps
    above 0.3 s (limit = StepTooLarge) after a first try of 0.8 s, against the same steps taken directly."""
    m, x0 = toy_system(3, 3, seed=3)

    class Limited(type(toy_components(m, x0, 3, 3)[0])):
        def step(self, dt):
            if dt > 0.3:
                raise StepTooLargeError(f"{self.name}: {dt} > 0.3")
            super().step(dt)

    comps = [Limited(m, i, 3, x0, "exact", math.inf, 3) for i in range(3)]
    c = cls(comps, dt=0.8, fields=toy_store(3), adaptive=True, dt_min=0.01, dt_max=0.8, growth=1.0)
    c.run(1.2)
    dts = [r.dt for r in c.records]
    ref = cls(toy_components(m, x0, 3, 3), dt=dts[0], fields=toy_store(3))
    for h in dts:
        ref.advance(h)
    np.testing.assert_array_equal(gather(c.fields, 3), gather(ref.fields, 3))
    assert c.records[0].retries >= 1
    assert np.linalg.norm(gather(c.fields, 3) - monolithic_exact(m, x0, 1.2)) < 0.5  # sanity: a solution of the system
