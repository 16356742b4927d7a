"""The VPN under the sequential coupler, remeshing, temperature and mass-flow boundaries.

Expected values: exact mass bookkeeping (published average fluxes times the macro step equal the
mass moved; remap keeps totals), the prescribed inflow rate times time, and the EOS at fixed mass.
"""

import numpy as np
import pytest

from cosim.component import BuildContext
from cosim.mesh import Remap, SharedMesh
from cosim.fields import FieldStore
from couplers import SequentialCoupler
from solvers.hydraulics import create_vpn, create_vpn_implicit

BOX = [[0, 0, 0], [2e-3, 1e-3, 1e-3]]
LINEAR_WATER = {"backend": "linear", "fluid": "water"}


def test_coupler_substeps_and_published_flux_moves_the_mass():
    mesh = SharedMesh.structured_box(BOX, (2, 1, 1), solid=False)
    comp = create_vpn({"liquid": LINEAR_WATER, "gamma": 0.1}, BuildContext(None, [], scene=None))
    coupler = SequentialCoupler([comp], dt=1.0, mesh=mesh)  # dt is set below, from max_dt
    coupler.initialize()
    comp.impose(pressure=np.linspace(1e5, 3e5, mesh.n_vp))
    coupler.dt = 25 * comp.max_dt()
    before = comp.liquid_mass.copy()
    record = coupler.advance()
    assert record.substeps["hydraulics"] >= 25
    flux = coupler.fields["channel.mass_flux"]
    moved = -(np.bincount(comp._i, flux, mesh.n_vp) - np.bincount(comp._j, flux, mesh.n_vp)) * coupler.dt
    scale = np.abs(comp.liquid_mass - before).max()
    assert np.allclose(comp.liquid_mass - before, moved, atol=1e-10 * scale)  # round-off of the time average


def test_remesh_keeps_each_phase_total():
    old = SharedMesh.structured_box(BOX, (2, 1, 1), solid=False)
    new = SharedMesh.structured_box(BOX, (3, 2, 2), solid=False)
    comp = create_vpn({"initial_liquid_fraction": 0.6})
    comp.initialize(old, FieldStore())
    comp.impose(pressure=np.linspace(1e5, 5e5, old.n_vp))
    totals = comp.total_masses()
    comp.on_remesh(Remap(old, new))
    assert len(comp.pressure) == new.n_vp and comp.mesh is new
    for before, after in zip(totals, comp.total_masses()):
        assert after == pytest.approx(before, rel=1e-12)  # the remap is exact up to round-off
    comp.step(comp.max_dt())  # and the network on the new mesh runs
    assert np.all(np.isfinite(comp.pressure))


def test_temperature_from_thermal_changes_pressure_at_fixed_mass():
    mesh = SharedMesh.structured_box(BOX, (1, 1, 1), solid=False)
    comp = create_vpn({"initial_liquid_fraction": 0.5, "read_temperature": True})
    assert "cell.temperature" in comp.reads
    fields = FieldStore()
    fields.set_size("cell", mesh.n_cells)
    fields["cell.temperature"] = np.full(mesh.n_cells, 293.15)
    comp.initialize(mesh, fields)
    m = comp.total_masses()
    P0 = comp.pressure.copy()
    fields["cell.temperature"] = np.full(mesh.n_cells, 353.15)
    comp.receive(fields)
    assert comp.total_masses() == m
    assert np.all(comp.pressure > P0)  # heating a closed pore raises its pressure (both phases expand)


@pytest.mark.parametrize("factory", [create_vpn, create_vpn_implicit])
def test_mass_flow_boundary_injects_its_rate(factory):
    mesh = SharedMesh.structured_box(BOX, (2, 1, 1), solid=False)
    rate = 1e-9  # [kg/s]
    comp = factory({"liquid": LINEAR_WATER, "gamma": 0.1, "boundary": {"xmin": {"kind": "mass_flow", "value": rate}}})
    comp.initialize(mesh, FieldStore())
    m0 = comp.total_masses()[0]
    dt = min(comp.max_dt(), 1e-9)
    for _ in range(50):
        comp.step(dt)
    assert comp.total_masses()[0] - m0 == pytest.approx(rate * 50 * dt, rel=1e-6)  # m ~ 1e-9 kg, dm ~ 5e-17: round-off of m


def test_gas_inflow_into_single_phase_liquid_is_refused():
    mesh = SharedMesh.structured_box(BOX, (1, 1, 1), solid=False)
    with pytest.raises(ValueError, match="hydraulics.boundary.xmin"):  # refused by the factory already
        comp = create_vpn({"phases": "liquid", "boundary": {"xmin": {"kind": "mass_flow", "value": 1e-9, "phase": "gas"}}})
        comp.initialize(mesh, FieldStore())


@pytest.mark.slow
def test_remesh_of_a_packing_keeps_pressures_bounded(small_specimen, small_mesh):
    # a fresh mesh of the same packing: totals kept exactly, pressures stay near the old range
    # (the raw sampled remap of liquid masses would give 0.03-22x densities, i.e. GPa pressures)
    from cosim.mesh import remesh

    comp = create_vpn({"initial_liquid_fraction": 0.8, "boundary": {"zmin": {"kind": "pressure", "value": 3e5}}})
    comp.initialize(small_mesh, FieldStore())
    for _ in range(20):
        comp.step(comp.max_dt())
    totals, p_range = comp.total_masses(), (comp.pressure.min(), comp.pressure.max())
    new, remap = remesh(small_mesh, small_specimen, small_specimen.positions, small_specimen.radii)
    comp.on_remesh(remap)
    for before, after in zip(totals, comp.total_masses()):
        assert after == pytest.approx(before, rel=1e-12)  # one scale factor per phase: round-off
    assert p_range[0] * 0.9 < comp.pressure.min() and comp.pressure.max() < p_range[1] * 1.1  # fluid volume changes ~0.2 %


def test_gap_apertures_follow_the_moving_spheres():
    # two spheres pulled apart by a stand-in for mechanics: the coupler moves the mesh and the
    # packing, and the network's apertures are the pore gaps of the new positions
    import math

    from cosim.mesh import build_mesh
    from cosim.specimen import Specimen

    class Mover:
        name, reads, writes = "mechanics", frozenset(), frozenset({"particle.position"})

        def __init__(self, x):
            self.x = np.array(x, float)

        def initialize(self, mesh, fields):
            pass

        def max_dt(self):
            return math.inf

        def step(self, dt):
            self.x[1, 0] += 1e-5 * dt  # sphere 1 moves away from sphere 0 at 10 um/s

        def receive(self, fields):
            pass

        def publish(self, fields):
            fields["particle.position"] = self.x

        save_state = restore_state = on_remesh = lambda self, *a: None  # noqa: E731

    spec = Specimen([[1.0e-3, 1e-3, 1e-3], [2.2e-3, 1e-3, 1e-3]], [5e-4, 5e-4], [[0, 0, 0], [3.2e-3, 2e-3, 2e-3]])
    mesh = build_mesh(spec, 24)
    vpn = create_vpn_implicit({"liquid": LINEAR_WATER, "aperture": "gap"})
    coupler = SequentialCoupler([Mover(spec.positions), vpn], dt=1.0, mesh=mesh, particle_count=2)
    coupler.initialize()
    before = vpn._h.copy()
    coupler.advance()
    np.testing.assert_allclose(mesh.sphere_centres[1, 0], 2.2e-3 + 1e-5)  # the mesh's packing moved
    faces = mesh.face_centroid[mesh.channel_face]
    # by hand: with two spheres the gap is the sum of the distances to both surfaces (0 inside one)
    centres = np.array([[1.0e-3, 1e-3, 1e-3], [2.2e-3 + 1e-5, 1e-3, 1e-3]])
    surface = np.linalg.norm(faces[:, None, :] - centres[None], axis=2) - 5e-4
    expected = np.maximum(surface, 0.0).sum(axis=1)  # [m], gamma = 1 (the default): h = H
    # distances of ~1e-3 m differenced to gaps >= ~1e-6 m: round-off 1e-19 m; 1e-15 m bounds it
    np.testing.assert_allclose(vpn._h, expected, rtol=0, atol=1e-15)
    assert np.max(np.abs(vpn._h - before)) > 1e-6  # and they did change (by up to the 10 um move)
