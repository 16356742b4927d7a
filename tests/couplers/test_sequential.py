"""The sequential coupler with small fake components whose coupled answer is known exactly."""

import math

import numpy as np
import pytest

from cosim.component import Component, StepTooLargeError
from cosim.mesh import SharedMesh
from couplers import SequentialCoupler, WiringError


class Decay:
    """dx/dt = -a x on cell.temperature, exact sub-steps (x *= exp(-a h)); stability limit max_dt."""

    name = "decay"
    reads = frozenset()
    writes = frozenset({"cell.temperature"})

    def __init__(self, a, limit):
        self.a, self.limit, self.steps = a, limit, 0

    def initialize(self, mesh, fields):
        self.x = np.ones(mesh.n_cells)

    def max_dt(self):
        return self.limit

    def step(self, dt):
        if dt > self.limit * (1 + 1e-12):
            raise StepTooLargeError(f"decay: dt = {dt} exceeds max_dt = {self.limit}")
        self.x = self.x * math.exp(-self.a * dt)
        self.steps += 1

    def receive(self, fields):
        pass

    def publish(self, fields):
        fields["cell.temperature"] = self.x

    def save_state(self):
        return self.x.copy()

    def restore_state(self, state):
        self.x = state.copy()

    def on_remesh(self, remap):
        pass


class Integrate:
    """dy/dt = x on vp.pressure with x frozen over the macro step (what Lie splitting does)."""

    name = "integrate"
    reads = frozenset({"cell.temperature"})
    writes = frozenset({"vp.pressure"})

    def initialize(self, mesh, fields):
        self.y = np.zeros(mesh.n_vp)
        self.cells = mesh.fluid_cells

    def max_dt(self):
        return math.inf

    def step(self, dt):
        self.y = self.y + dt * self.x

    def receive(self, fields):
        self.x = fields["cell.temperature"][self.cells]

    def publish(self, fields):
        fields["vp.pressure"] = self.y

    save_state = lambda self: self.y.copy()  # noqa: E731
    restore_state = lambda self, s: setattr(self, "y", s)  # noqa: E731
    on_remesh = lambda self, remap: None  # noqa: E731


@pytest.fixture
def mesh():
    return SharedMesh.structured_box([[0, 0, 0], [1, 1, 1]], (1, 1, 1), solid=False)


def test_fakes_satisfy_the_contract():
    assert isinstance(Decay(1.0, 1.0), Component)
    assert isinstance(Integrate(), Component)


def test_lie_splitting_gives_the_exact_discrete_answer(mesh):
    """x_{n+1} = x_n e^{-a dt}; y_{n+1} = y_n + dt x_{n+1} (B sees A's new value): closed form
    y_N = dt sum_{k=1..N} e^{-a k dt}."""
    a, dt, n = 0.7, 0.1, 25
    dec = Decay(a, limit=0.03)
    c = SequentialCoupler([dec, Integrate()], dt=dt, mesh=mesh, safety=0.9)
    c.run(n * dt)
    expected = dt * sum(math.exp(-a * k * dt) for k in range(1, n + 1))
    assert np.allclose(c.fields["vp.pressure"], expected, rtol=1e-12, atol=0)  # round-off only
    assert np.allclose(c.fields["cell.temperature"], math.exp(-a * n * dt), rtol=1e-12, atol=0)
    # sub-cycling: n = ceil(0.1 / (0.9 * 0.03)) = 4 per macro step, recorded
    assert all(r.substeps == {"decay": 4, "integrate": 1} for r in c.records)
    assert dec.steps == 4 * n
    # a wall time is recorded for every component of every macro step (its value is not asserted: timing)
    assert all(set(r.wall) == {"decay", "integrate"} and all(np.isfinite(list(r.wall.values()))) for r in c.records)


def test_order_changes_the_answer_as_lie_splitting_predicts(mesh):
    """Integrate first sees the old x: y_N = dt sum_{k=0..N-1} e^{-a k dt}."""
    a, dt, n = 0.7, 0.1, 10
    c = SequentialCoupler([Decay(a, 1.0), Integrate()], dt=dt, mesh=mesh, order=["integrate", "decay"])
    c.run(n * dt)
    expected = dt * sum(math.exp(-a * k * dt) for k in range(0, n))
    assert np.allclose(c.fields["vp.pressure"], expected, rtol=1e-12)


def test_wiring_refuses_an_unwritten_read_with_one_sentence(mesh):
    with pytest.raises(WiringError, match=r"^integrate reads cell.temperature, which no component writes"):
        SequentialCoupler([Integrate()], dt=0.1, mesh=mesh)
    # prescribing it makes the scene valid
    c = SequentialCoupler([Integrate()], dt=0.1, mesh=mesh, prescribed={"cell.temperature": 2.0})
    c.run(0.5)
    assert np.allclose(c.fields["vp.pressure"], 1.0)


def test_two_writers_of_one_field_are_refused(mesh):
    with pytest.raises(WiringError, match="written by both"):
        SequentialCoupler([Decay(1, 1), Decay(1, 1)], dt=0.1, mesh=mesh)


def test_the_last_step_is_shortened_to_hit_the_end_exactly(mesh):
    """dt = 0.3 over 1.0 s: 0.3, 0.3, 0.3, then 0.1; the clock lands on 1.0 exactly, and the exact
    decay exp(-a t) (the component's own sub-steps are exact) is reached to round-off."""
    c = SequentialCoupler([Decay(1.0, 1.0)], dt=0.3, mesh=mesh)
    c.run(1.0)
    assert [r.dt for r in c.records] == pytest.approx([0.3, 0.3, 0.3, 0.1], rel=1e-12)  # round-off of 1.0 - 0.9
    assert c.time == 1.0 and c.records[-1].time == 1.0
    assert np.allclose(c.fields["cell.temperature"], math.exp(-1.0), rtol=1e-12)  # round-off only


class Mover:
    """Moves sphere 0 at a constant velocity (a stand-in for mechanics)."""

    name = "mechanics"
    reads = frozenset()
    writes = frozenset({"particle.position", "particle.radius"})

    def __init__(self, specimen, velocity):
        self.x, self.r, self.v = specimen.positions.copy(), specimen.radii.copy(), np.asarray(velocity)

    def initialize(self, mesh, fields):
        pass

    max_dt = lambda self: math.inf  # noqa: E731

    def step(self, dt):
        self.x[0] += self.v * dt

    receive = lambda self, fields: None  # noqa: E731

    def publish(self, fields):
        fields["particle.position"] = self.x
        fields["particle.radius"] = self.r

    save_state = restore_state = on_remesh = lambda self, *a: None  # noqa: E731


class Energy:
    """Holds an extensive energy per cell; publishes it as a 'temperature' = energy / volume."""

    name = "thermal"
    reads = frozenset()
    writes = frozenset({"cell.temperature"})

    def initialize(self, mesh, fields):
        self.mesh = mesh
        self.energy = mesh.volumes * (1.0 + mesh.centroids[:, 2])
        self.remeshes = 0

    max_dt = lambda self: math.inf  # noqa: E731
    step = receive = lambda self, *a: None  # noqa: E731

    def publish(self, fields):
        fields["cell.temperature"] = self.energy / self.mesh.volumes

    def on_remesh(self, remap):
        self.energy = remap.cells_extensive(self.energy)
        self.mesh = remap.new_mesh
        self.remeshes += 1

    save_state = restore_state = lambda self, *a: None  # noqa: E731


def test_degenerating_cells_trigger_a_conservative_remesh():
    from cosim.build import Run
    from cosim.mesh import build_mesh
    from cosim.scene import scene_from_dict
    from cosim.specimen import Specimen

    spec = Specimen([[0.3, 0.5, 0.5], [0.7, 0.5, 0.5]], [0.15, 0.15], [[0, 0, 0], [1, 1, 1]])
    mesh = build_mesh(spec, 24)
    scene = scene_from_dict({"specimen": {"size": [1, 1, 1], "radius_range": [0.15, 0.15], "n": 2},
                             "thermal": {"backend": "x"}, "coupling": {"dt": 0.1}, "time": {"end": 1.0}})
    run = Run(scene, spec, mesh, [])
    energy = Energy()
    c = SequentialCoupler([Mover(spec, [0.0, 0.0, 0.3]), energy], dt=0.1, mesh=mesh, particle_count=2,
                          remesher=run.remesher)
    c.initialize()
    total = energy.energy.sum()
    c.run(1.0)
    assert energy.remeshes >= 1 and any(r.remeshed for r in c.records)
    assert c.mesh.epoch == energy.remeshes and c.mesh.check() == []
    assert np.isclose(energy.energy.sum(), total, rtol=1e-12)  # the remap keeps totals to round-off
    assert c.fields["cell.temperature"].shape == (c.mesh.n_cells,)
