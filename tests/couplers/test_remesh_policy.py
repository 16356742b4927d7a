"""The remesh policy ([mesh.remesh]): before cells invert (from the quality trend) and on bond breaks."""

import math

import numpy as np
import pytest

from cosim.mesh import Remap, SharedMesh
from couplers import RemeshPolicy, SequentialCoupler


class Squeezer:
    """Moves node-carrying sphere 0 toward the box's zmax face at a constant speed (cells above it shrink)."""

    name = "mechanics"
    reads = frozenset()
    writes = frozenset({"particle.position", "particle.radius", "bond.state"})

    def __init__(self, specimen, velocity, breaks=()):
        self.x, self.r = specimen.positions.copy(), specimen.radii.copy()
        self.v, self.t, self.breaks = np.asarray(velocity, float), 0.0, sorted(breaks)
        self.bonds = np.zeros(4, np.int8)

    def initialize(self, mesh, fields):
        fields.set_size("bond", len(self.bonds))

    max_dt = lambda self: math.inf  # noqa: E731

    def step(self, dt):
        self.x[0] += self.v * dt
        self.t += dt
        self.bonds[: sum(1 for b in self.breaks if b <= self.t + 1e-12)] = 1

    receive = on_remesh = lambda self, *a: None  # noqa: E731

    def publish(self, fields):
        fields["particle.position"] = self.x
        fields["particle.radius"] = self.r
        fields["bond.state"] = self.bonds

    def save_state(self):
        return {"x": self.x.copy(), "t": self.t, "bonds": self.bonds.copy()}

    def restore_state(self, s):
        self.x, self.t, self.bonds = s["x"].copy(), s["t"], s["bonds"].copy()


def packing_run():
    from cosim.build import Run
    from cosim.mesh import build_mesh
    from cosim.scene import scene_from_dict
    from cosim.specimen import Specimen

    spec = Specimen([[0.3, 0.5, 0.5], [0.7, 0.5, 0.5]], [0.15, 0.15], [[0, 0, 0], [1, 1, 1]])
    scene = scene_from_dict({"specimen": {"size": [1, 1, 1], "radius_range": [0.15, 0.15], "n": 2},
                             "thermal": {"backend": "x"}, "coupling": {"dt": 0.1}, "time": {"end": 1.0}})
    return spec, build_mesh(spec, 24), Run(scene, spec, None, [])


def test_remesh_comes_before_the_threshold_is_crossed():
    """Sphere 0 moves up at 0.02 m/s (2 mm per step, its radius is 150 mm): cells above it shrink steadily. With the trend prediction the
    mesh is rebuilt while every cell is still above the quality threshold; without it only after
    a cell has fallen below."""
    spec, mesh, run = packing_run()
    seen = []

    def watch(c, record):
        if record.remeshed:
            seen.append((c.scheme_state["remesh.reason"], float(before[-1])))

    before = []
    c = SequentialCoupler([Squeezer(spec, [0, 0, 0.02])], dt=0.1, mesh=mesh, particle_count=2, remesher=run.remesher,
                          remesh_policy=RemeshPolicy(quality=0.5, on_bond_break=False))
    original = c.remesh_policy.should_remesh

    def spy(coupler, dt, now):
        before.append(RemeshPolicy.ratios(coupler.mesh).min())
        return original(coupler, dt, now)

    c.remesh_policy.should_remesh = spy
    c.run(2.0, on_step=watch)
    assert seen, "the mesh was never rebuilt"
    assert all("predicted" in reason and ratio >= 0.5 for reason, ratio in seen)  # before the threshold
    assert min(before) >= 0.5 * 0.5  # and the worst cell never got anywhere near inversion


def toy_mesh():
    return SharedMesh.structured_box([[0, 0, 0], [1, 1, 1]], (1, 1, 1), solid=False)


def rebuild_same(mesh, fields):
    new = SharedMesh.structured_box(mesh.box, (1, 1, 1), solid=False)
    new.epoch = mesh.epoch + 1
    return new, Remap(mesh, new)


def test_bond_breaks_trigger_a_remesh_at_most_once_per_min_interval():
    """Bonds break at 0.15, 0.25 and 0.45 s; steps of 0.1 s; min_interval 0.25 s: remeshes at the
    end of the steps to 0.2 s (first break) and 0.5 s (0.3 s later; the break at 0.25 s waited)."""
    from cosim.specimen import Specimen

    spec = Specimen([[0.5, 0.5, 0.5], [0.6, 0.5, 0.5]], [0.01, 0.01], [[0, 0, 0], [1, 1, 1]])
    mech = Squeezer(spec, [0, 0, 0], breaks=[0.15, 0.25, 0.45])
    c = SequentialCoupler([mech], dt=0.1, mesh=toy_mesh(), particle_count=2, remesher=rebuild_same,
                          remesh_policy=RemeshPolicy(quality=0.2, on_bond_break=True, min_interval=0.25))
    c.run(1.0)
    times = [round(r.time, 12) for r in c.records if r.remeshed]
    assert times == [0.2, 0.5]
    assert c.mesh.epoch == 2


def test_no_remesh_on_bond_breaks_when_off():
    from cosim.specimen import Specimen

    spec = Specimen([[0.5, 0.5, 0.5], [0.6, 0.5, 0.5]], [0.01, 0.01], [[0, 0, 0], [1, 1, 1]])
    c = SequentialCoupler([Squeezer(spec, [0, 0, 0], breaks=[0.15])], dt=0.1, mesh=toy_mesh(), particle_count=2,
                          remesher=rebuild_same, remesh_policy=RemeshPolicy(on_bond_break=False))
    c.run(0.5)
    assert not any(r.remeshed for r in c.records)


def test_bad_policy_values_name_the_key():
    with pytest.raises(ValueError, match=r"^mesh.remesh.quality = 1.2: must lie in \(0, 1\)$"):
        RemeshPolicy(quality=1.2)
    with pytest.raises(ValueError, match=r"^mesh.remesh.min_interval = -1: must be >= 0 s$"):
        RemeshPolicy(min_interval=-1)


def test_adaptive_steps_limit_the_motion_so_no_cell_inverts():
    """Sphere 0 at 0.3 m/s inverts cells within one 0.1 s step. With adaptive steps an inversion
    is a failed step: it is retried smaller, so every remesh happens before any cell inverted."""
    spec, mesh, run = packing_run()
    worst = []
    c = SequentialCoupler([Squeezer(spec, [0, 0, 0.3])], dt=0.1, mesh=mesh, particle_count=2, remesher=run.remesher,
                          remesh_policy=RemeshPolicy(quality=0.2, on_bond_break=False), adaptive=True, dt_min=1e-3)
    original = c.remesh_policy.should_remesh

    def spy(coupler, dt, now):
        worst.append(int(np.count_nonzero(coupler.mesh.volumes <= 0)))
        return original(coupler, dt, now)

    c.remesh_policy.should_remesh = spy
    c.run(0.3)
    assert c.time == 0.3 and any(r.retries for r in c.records) and any(r.remeshed for r in c.records)
    assert max(worst) == 0  # the policy never saw an inverted cell


class _Stub:
    """What should_remesh reads of a coupler: its mesh's volumes, the macro step and the scheme state."""

    def __init__(self, volumes, built, dt):
        self.mesh = type("Mesh", (), {"volumes": volumes, "built_volumes": built})()
        self.dt, self.scheme_state, self.fields = dt, {}, {}


@pytest.mark.parametrize("case", ["fine", "low", "trend", "inverted"])
def test_the_single_pass_gives_the_numpy_forms_ratio_and_reason(case):
    """should_remesh's compiled pass against q = V / max(V_built, 1e-300), min q, V <= 0 and the trend
    q + (q - q_prev) dt_next / dt in numpy (the form it replaced): the stored ratio to the bit, the reason's value."""
    rng = np.random.default_rng(4)
    built = rng.uniform(1e-12, 2e-12, 500)
    previous = rng.uniform(0.6, 1.0, 500)
    volumes = built * previous * rng.uniform(0.97, 1.0, 500)
    if case == "low":
        volumes[-1] = 0.05 * built[-1]  # the last cell below quality 0.2
    elif case == "trend":
        previous[-1], volumes[-1] = 0.5, 0.3 * built[-1]  # falls by 0.2 a step: 0.3 now, 0.1 predicted
    elif case == "inverted":
        volumes[[3, -1]] = -1e-15
    coupler = _Stub(volumes, built, dt=0.1)
    coupler.scheme_state["remesh.ratio"] = previous.copy()
    policy = RemeshPolicy(quality=0.2, on_bond_break=False)
    remesh = policy.should_remesh(coupler, 0.1, 1.0)
    q = volumes / np.maximum(built, 1e-300)
    assert np.array_equal(coupler.scheme_state["remesh.ratio"], q)
    reason = coupler.scheme_state["remesh.reason"]
    expected = {"fine": "", "low": f"cell volume ratio {q.min():.3g} < quality 0.2",
                "trend": f"cell volume ratio predicted to fall to {(q + (q - previous)).min():.3g} < quality 0.2 next step",
                "inverted": "2 cells inverted"}[case]
    assert reason == expected and remesh == bool(expected)
