"""Energy conservation with adiabatic walls, the explicit stability limit, advection, remapping."""

import numpy as np
import pytest
from thermal_helpers import EQUIVALENT_SOLID, bar_mesh, fields_for, with_random_pores

from cosim.component import BuildContext, StepTooLargeError
from cosim.materials import Material
from cosim.mesh import SharedMesh
from solvers.thermal import create_fem, create_fvm

FACTORIES = {"fvm": create_fvm, "fem": create_fem}
SOLID = Material(density=2580.8, thermal_conductivity=3.663, heat_capacity=568.3)


def porous_box():
    """A heterogeneous box (30% water cells among solid ones) with a smooth initial temperature."""
    mesh = with_random_pores(SharedMesh.structured_box([[0, 0, 0], [0.01, 0.01, 0.02]], (3, 3, 6)), 0.3, seed=2)
    x = mesh.centroids
    t0 = 300.0 + 20.0 * np.sin(np.pi * x[:, 2] / 0.02) + 5.0 * np.cos(np.pi * x[:, 0] / 0.01)
    return mesh, t0


def initialised(backend, scheme, mesh, t0, **extra):
    comp = FACTORIES[backend]({"scheme": scheme, **extra}, BuildContext(None, [SOLID]))
    store = fields_for(mesh)
    store["cell.temperature"] = t0
    comp.initialize(mesh, store)
    return comp


@pytest.mark.parametrize("backend", ["fvm", "fem"])
@pytest.mark.parametrize("scheme", ["explicit", "implicit", "crank_nicolson"])
def test_energy_conserved_with_adiabatic_walls(backend, scheme):
    mesh, t0 = porous_box()
    comp = initialised(backend, scheme, mesh, t0)  # every face adiabatic by default
    e0 = comp.energy()
    dt = comp.max_dt() if scheme == "explicit" else 0.05
    for _ in range(1000):
        comp.step(dt)
    drift = abs(comp.energy() - e0) / e0
    # each face flux leaves one cell and enters the other (the matrix columns sum to zero), so only
    # round-off remains: ~1e-16 per step, 1e-10 after 1,000 steps is the bound
    assert drift < 1e-10, f"{backend} {scheme}: relative energy drift {drift:.3e}"
    # and the temperature relaxed towards the mean without leaving the initial range (max principle, 0.5 K
    # allowed for the non-orthogonal correction at the water/solid interfaces)
    t = comp.cell_temperature()
    assert np.ptp(t) < np.ptp(t0) and t.min() > t0.min() - 0.5 and t.max() < t0.max() + 0.5


@pytest.mark.parametrize("backend", ["fvm", "fem"])
def test_explicit_step_beyond_the_limit_is_refused(backend):
    mesh, t0 = porous_box()
    comp = initialised(backend, "explicit", mesh, t0, safety=0.8)
    limit = comp.stability_limit()
    assert comp.max_dt() == 0.8 * limit and 0 < limit < np.inf
    with pytest.raises(StepTooLargeError, match="exceeds the stability limit"):
        comp.step(1.01 * limit)
    comp.step(comp.max_dt())  # allowed


@pytest.mark.parametrize("backend", ["fvm", "fem"])
def test_explicit_steps_at_the_limit_stay_stable(backend):
    # Gershgorin's bound is sufficient for forward Euler: 500 steps at the limit may not amplify anything
    mesh, t0 = porous_box()
    comp = initialised(backend, "explicit", mesh, t0, safety=1.0)
    for _ in range(500):
        comp.step(comp.max_dt())
    t = comp.cell_temperature()
    assert np.all(np.isfinite(t)) and np.ptp(t) < np.ptp(t0)


@pytest.mark.parametrize("scheme", ["implicit", "crank_nicolson"])
def test_implicit_schemes_have_no_step_limit_and_reuse_the_factorisation(scheme):
    mesh, t0 = porous_box()
    comp = initialised("fvm", scheme, mesh, t0)
    assert comp.max_dt() == np.inf
    for _ in range(10):
        comp.step(1.0)
    # mesh, step and properties unchanged: one LU for ten steps of each of the two operators of the
    # monotone correction (the corrected and the two-point one)
    assert comp.factorizations == 2
    comp.step(0.5)
    assert comp.factorizations == 4  # a new step size needs new factorisations


def test_iterative_solver_matches_direct():
    mesh, t0 = porous_box()
    direct = initialised("fvm", "crank_nicolson", mesh, t0, linear_solver="direct")
    iterative = initialised("fvm", "crank_nicolson", mesh, t0, linear_solver="iterative")
    for _ in range(20):
        direct.step(0.5)
        iterative.step(0.5)
    # BiCGSTAB stops at a residual of 1e-10 of the right-hand side (~300 K C/dt): ~1e-8 K; 1e-6 K bounds it
    np.testing.assert_allclose(iterative.cell_temperature(), direct.cell_temperature(), atol=1e-6)
    assert iterative.factorizations == 0


def uniform_flow_mass_flux(mesh, velocity, density):
    """Channel mass fluxes of a uniform velocity [m/s]: rho v . n A per face (balanced in interior cells)."""
    faces = mesh.channel_face
    return density * mesh.face_area[faces] * (mesh.face_normal[faces] @ np.asarray(velocity))


def advected_box(scheme="implicit"):
    mesh = SharedMesh.structured_box([[0, 0, 0], [0.004, 0.004, 0.04]], (2, 2, 40), solid=False)
    options = {"scheme": scheme, "advection": True,
               "fluid": {"density": 1000.0, "thermal_conductivity": 1e-6, "heat_capacity": 4180.0}}
    comp = create_fvm(options, BuildContext(None, []))
    return mesh, comp


def test_advection_carries_heat_with_the_flow():
    mesh, comp = advected_box()
    assert "channel.mass_flux" in comp.reads
    store = fields_for(mesh)
    z = mesh.centroids[:, 2]
    store["cell.temperature"] = 300.0 + 10.0 * np.exp(-(((z - 0.012) / 0.002) ** 2))
    v = 1e-4  # [m/s]
    store["channel.mass_flux"] = uniform_flow_mass_flux(mesh, [0, 0, v], 1000.0)
    comp.initialize(mesh, store)
    excess = comp.cell_temperature() - 300.0
    z0 = np.average(z, weights=excess * mesh.volumes)
    for _ in range(100):
        comp.step(1.0)
    excess = comp.cell_temperature() - 300.0
    z1 = np.average(z, weights=excess * mesh.volumes)
    # the heat's centre moves with the flow, v t = 10 mm (upwinding diffuses it, does not move it); 5%
    # allows the pulse's upstream tail and the coarse mesh
    assert abs((z1 - z0) - v * 100.0) < 0.05 * v * 100.0, (z0, z1)
    assert excess.min() > -1e-9  # upwinding is monotone: no undershoot


def test_advection_keeps_a_uniform_temperature_uniform():
    mesh, comp = advected_box()
    store = fields_for(mesh)
    store["cell.temperature"] = np.full(mesh.n_cells, 310.0)
    store["channel.mass_flux"] = np.random.default_rng(0).normal(size=mesh.n_channels) * 1e-6  # unbalanced
    comp.initialize(mesh, store)
    for _ in range(10):
        comp.step(1.0)
    np.testing.assert_allclose(comp.cell_temperature(), 310.0, rtol=1e-13)


def test_no_flow_wired_means_no_advection_read():
    comp = create_fvm({}, BuildContext(None, [EQUIVALENT_SOLID]))
    assert comp.reads == frozenset() and comp.advection is False
    assert comp.writes == {"cell.temperature", "particle.temperature"}


class _PermutedRemap:
    """A remap onto the same tetrahedra listed in another order (totals conserved trivially)."""

    def __init__(self, mesh, perm):
        self.perm = perm
        self.new_mesh = SharedMesh(mesh.nodes, mesh.cells[perm], mesh.cell_kind[perm], mesh.cell_particle[perm], mesh.box)

    def cells_extensive(self, values):
        return np.asarray(values)[self.perm]


@pytest.mark.parametrize("backend", ["fvm", "fem"])
def test_remesh_conserves_energy_and_moves_the_field(backend):
    mesh, t0 = porous_box()
    comp = initialised(backend, "implicit", mesh, t0)
    comp.step(1.0)
    before, e_before = comp.cell_temperature(), comp.energy()
    perm = np.random.default_rng(3).permutation(mesh.n_cells)
    comp.on_remesh(_PermutedRemap(mesh, perm))
    assert comp.mesh.n_cells == mesh.n_cells
    assert abs(comp.energy() - e_before) < 1e-12 * e_before  # exact up to round-off
    if backend == "fvm":
        np.testing.assert_allclose(comp.cell_temperature(), before[perm], rtol=1e-13)
    comp.step(1.0)  # and it carries on


def test_save_and_restore_state():
    mesh, t0 = porous_box()
    comp = initialised("fvm", "implicit", mesh, t0)
    state = comp.save_state()
    comp.step(1.0)
    after = comp.cell_temperature()
    comp.restore_state(state)
    np.testing.assert_allclose(comp.cell_temperature(), t0)
    comp.step(1.0)
    np.testing.assert_allclose(comp.cell_temperature(), after)
