"""The conservative remap (cosim/mesh/remap.py) after a remesh of a moved packing: totals kept,
no new extrema, and the thermal backend's energy through it."""

import numpy as np
import pytest

from cosim.component import BuildContext
from cosim.fields import FieldStore
from cosim.materials import Material
from cosim.mesh import build_mesh, remesh


@pytest.fixture(scope="module")
def meshes(small_specimen):
    s = small_specimen  # ~180 spheres in a 10 x 10 x 20 mm box (tests/conftest.py)
    old = build_mesh(s, 12)
    rng = np.random.default_rng(0)
    moved = s.positions + rng.normal(scale=0.05 * s.radii.min(), size=s.positions.shape)
    new, remap = remesh(old, s, moved, s.radii)
    return s, old, new, remap


def test_overlap_matrix_columns_are_the_old_volumes_and_rows_near_the_new(meshes):
    """Columns sum to the old cell volumes exactly (conservation); rows to the new volumes within
    the sampling error (32 samples per cell pair estimate: ~1/sqrt(32) per cell, far less in total)."""
    _, old, new, remap = meshes
    np.testing.assert_allclose(np.asarray(remap.W.sum(axis=0)).ravel(), old.volumes, rtol=1e-12)  # round-off
    rows = np.asarray(remap.W.sum(axis=1)).ravel()
    assert rows.sum() == pytest.approx(new.volumes.sum(), rel=1e-12)  # both meshes fill the box
    assert np.median(np.abs(rows / new.volumes - 1)) < 0.3  # Monte-Carlo error of 32 samples per cell


def test_correct_total_stays_within_bounds_and_hits_the_total():
    from cosim.mesh.remap import correct_total

    rng = np.random.default_rng(3)
    v, c = 280 + 20 * rng.random(50), rng.random(50)
    for total in (np.dot(c, v) * (1 + 1e-3), np.dot(c, v) * (1 - 1e-3)):
        w = correct_total(v, c, total)
        assert np.dot(c, w) == pytest.approx(total, rel=1e-14)  # round-off
        assert w.min() >= v.min() - 1e-12 and w.max() <= v.max() + 1e-12  # round-off, K
    flat = correct_total(np.full(5, 300.0), np.ones(5), 1510.0)  # uniform: the total wins, uniformly
    np.testing.assert_allclose(flat, 302.0, rtol=1e-14)


def test_extensive_totals_kept_and_no_new_extrema(meshes):
    _, old, new, remap = meshes
    rng = np.random.default_rng(1)
    temperature = 290.0 + 40.0 * rng.random(old.n_cells)
    energy = 2.2e6 * old.volumes * temperature  # rho c V T [J]
    assert remap.cells_extensive(energy).sum() == pytest.approx(energy.sum(), rel=1e-12)  # round-off
    t_new = remap.cells_intensive(temperature)
    assert t_new.min() >= temperature.min() * (1 - 1e-14) and t_new.max() <= temperature.max() * (1 + 1e-14)
    liquid, gas = rng.random(old.n_vp) * 1e-9, rng.random(old.n_vp) * 1e-12  # per-phase masses [kg]
    for mass in (liquid, gas):
        assert remap.vp_extensive(mass).sum() == pytest.approx(mass.sum(), rel=1e-12)  # round-off
    p = 1e5 + 1e6 * rng.random(old.n_vp)
    p_new = remap.vp_intensive(p)
    assert p_new.min() >= p.min() * (1 - 1e-14) and p_new.max() <= p.max() * (1 + 1e-14)


def test_thermal_energy_through_a_remesh(meshes):
    """thermal.fvm on_remesh, solid rho c = 2.0e6 and water 4.18e6 J/(m^3 K): the energy is kept to
    1e-12 and the remapped temperatures stay within the old min/max (the capacity the new cells
    have differs from the remapped one; the difference is spread within the bounds)."""
    from solvers.thermal import create_fvm

    s, old, new, remap = meshes
    solid = Material(density=2500.0, heat_capacity=800.0, thermal_conductivity=2.0)
    comp = create_fvm({"initial_temperature": 300.0, "scheme": "implicit", "advection": False,
                       "fluid": {"density": 1000.0, "heat_capacity": 4180.0, "thermal_conductivity": 0.6,
                                 "liquid_fraction": 1.0},
                       "boundary": {"zmin": {"kind": "temperature", "value": 330.0}}},
                      BuildContext(s, [solid]))
    fields = FieldStore(old.entity_sizes())
    fields.set_size("particle", s.n_particles)
    comp.initialize(old, fields)
    comp.step(20.0)  # a graded temperature field, 300-330 K: the bulk at 300 K is the minimum
    t_old = comp.cell_temperature().copy()
    e_old = comp.energy()
    comp.on_remesh(remap)
    t_new = comp.cell_temperature()
    assert comp.energy() == pytest.approx(e_old, rel=1e-12)  # the 1e-12
    assert t_new.min() >= t_old.min() - 1e-9 and t_new.max() <= t_old.max() + 1e-9  # 1e-9 K: round-off of the correction


def test_pore_fluid_mass_per_phase_through_a_remesh(meshes):
    """hydraulics.vpn on_remesh, two phases (80 % water, 20 % air, linear models): each phase's total
    mass is kept to 1e-12 (the issue's figure). (Its liquid fraction and pressure move uniformly when
    the re-discretised pore space has another volume, as documented in the backend.)"""
    from solvers.hydraulics import create_vpn

    s, old, new, remap = meshes
    comp = create_vpn({"liquid": {"backend": "linear", "fluid": "water"}, "gas": {"backend": "linear", "fluid": "air"},
                       "initial_liquid_fraction": 0.8, "initial_pressure": 2e5}, BuildContext(s, [Material()]))
    fields = FieldStore(old.entity_sizes())
    fields.set_size("particle", s.n_particles)
    comp.initialize(old, fields)
    liquid, gas = comp.total_masses()
    comp.on_remesh(remap)
    liquid_new, gas_new = comp.total_masses()
    assert liquid_new == pytest.approx(liquid, rel=1e-12) and gas_new == pytest.approx(gas, rel=1e-12)  # round-off
