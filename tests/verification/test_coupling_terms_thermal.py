"""Independent references for the thermal terms that cross an interface or the specimen boundary.

* Two conductors in series (a solid half and a water half of a bar, ends held at T0 and T1): the
  steady temperature is piecewise linear with the interface at
  :math:`T_i = (\\lambda_A T_0 + \\lambda_B T_1)/(\\lambda_A + \\lambda_B)` (equal half lengths; Carslaw &
  Jaeger §2.3, composite wall). A face conductance that is not the harmonic (series) one moves T_i.
* A flux-heated bar (``kind = "flux"``, q [W/m^2] into the specimen at zmin, zmax held at T1): the
  steady solution is :math:`T(z) = T_1 + q (L - z)/\\lambda` (Fourier's law, uniform flux).
* Energy balance with open faces: with only flux and adiabatic faces the stored energy changes by
  exactly :math:`\\sum_f q_f A_f \\, t` (first law; every interior face flux cancels in pairs).
"""

import numpy as np
import pytest
from thermal_helpers import fields_for, with_random_pores

from cosim.component import BuildContext
from cosim.materials import Material
from cosim.mesh import FLUID, SharedMesh
from solvers.thermal import create_fem, create_fvm

FACTORIES = {"fvm": create_fvm, "fem": create_fem}
LENGTH = 0.02  # [m]
LAMBDA_SOLID, LAMBDA_WATER = 3.0, 0.3  # [W/(m K)], ratio 10 so the mean used at the interface matters
SOLID = Material(density=2000.0, thermal_conductivity=LAMBDA_SOLID, heat_capacity=800.0)
WATER = {"density": 1000.0, "thermal_conductivity": LAMBDA_WATER, "heat_capacity": 4000.0}
T0, T1 = 350.0, 300.0  # [K]
STEADY_DT = 1e7  # [s], >> L^2/alpha ~ 100 s: backward Euler steps land on the steady state


def half_water_bar(nz=8):
    """A 1 x 1 x nz Kuhn-split bar along z: solid below z = L/2, water (FLUID cells) above.

    One hexahedron across keeps the centroids of each layer symmetric about the bar's axis, so the
    corrected two-point flux is exact for piecewise-linear fields whose kink lies on a face plane.
    """
    mesh = SharedMesh.structured_box([[0, 0, 0], [LENGTH / nz, LENGTH / nz, LENGTH]], (1, 1, nz))
    upper = mesh.centroids[:, 2] > LENGTH / 2
    kind, particle = mesh.cell_kind.copy(), mesh.cell_particle.copy()
    kind[upper], particle[upper] = FLUID, -1
    return SharedMesh(mesh.nodes, mesh.cells, kind, particle, mesh.box)


def steady(backend, mesh, boundary, steps=3):
    options = {"scheme": "implicit", "boundary": boundary, "fluid": WATER}
    if backend == "fvm":  # the operator itself: the monotone limiter bounds each step against a two-point
        options["correction_limiter"] = "none"  # step, which leaves ~1e-5 K on the way to this steady state
    comp = FACTORIES[backend](options, BuildContext(None, [SOLID]))
    comp.initialize(mesh, fields_for(mesh))
    for _ in range(steps):
        comp.step(STEADY_DT)
    return comp


def series_conductor_profile(z):
    """Exact steady temperature [K] of the two-material bar (composite wall, equal halves)."""
    t_i = (LAMBDA_SOLID * T0 + LAMBDA_WATER * T1) / (LAMBDA_SOLID + LAMBDA_WATER)
    half = LENGTH / 2
    return np.where(z < half, T0 + (t_i - T0) * z / half, t_i + (T1 - t_i) * (z - half) / half)


@pytest.mark.parametrize("backend", ["fvm", "fem"])
def test_two_material_bar_matches_the_series_conductor(backend):
    mesh = half_water_bar()
    held = {"zmin": {"kind": "temperature", "value": T0}, "zmax": {"kind": "temperature", "value": T1}}
    comp = steady(backend, mesh, held)
    exact = series_conductor_profile(mesh.centroids[:, 2])
    # the exact solution is in both discrete spaces (linear per material, kink on a node plane):
    # only the LU's round-off remains, ~1e-12 K; an arithmetic-mean face conductance errs by 2.7 K
    np.testing.assert_allclose(comp.cell_temperature(), exact, rtol=0, atol=1e-8)
    # the heat flow through the bar is the series one, q = (T0 - T1) / (L_A/lam_A + L_B/lam_B)
    q = (T0 - T1) / (LENGTH / 2 / LAMBDA_SOLID + LENGTH / 2 / LAMBDA_WATER)
    t = comp.cell_temperature()
    lower = mesh.centroids[:, 2] < LENGTH / 2
    z = mesh.centroids[:, 2]
    slope_solid = np.polyfit(z[lower], t[lower], 1)[0]
    slope_water = np.polyfit(z[~lower], t[~lower], 1)[0]
    # Fourier's law on each side; rtol 1e-9 for the fit's round-off on 50 K over 20 mm
    np.testing.assert_allclose([-LAMBDA_SOLID * slope_solid, -LAMBDA_WATER * slope_water], [q, q], rtol=1e-9)


@pytest.mark.parametrize("backend", ["fvm", "fem"])
def test_flux_heated_bar_matches_fouriers_law(backend):
    mesh = SharedMesh.structured_box([[0, 0, 0], [LENGTH / 8, LENGTH / 8, LENGTH]], (1, 1, 8))
    q = 2000.0  # [W/m^2] into the specimen through zmin
    heated = {"zmin": {"kind": "flux", "value": q}, "zmax": {"kind": "temperature", "value": T1}}
    comp = steady(backend, mesh, heated)
    exact = T1 + q * (LENGTH - mesh.centroids[:, 2]) / LAMBDA_SOLID  # 300 .. 313 K
    # linear fields are exact for both schemes: round-off only; a flipped flux sign errs by ~27 K,
    # a load of 3x the flux by ~27 K (q L / lambda = 13.3 K)
    np.testing.assert_allclose(comp.cell_temperature(), exact, rtol=0, atol=1e-8)


def heterogeneous_open_box():
    """30% water cells among solid ones, a smooth initial field, heat in at zmin and xmin, out at zmax."""
    mesh = with_random_pores(SharedMesh.structured_box([[0, 0, 0], [0.01, 0.01, 0.02]], (3, 3, 6)), 0.3, seed=4)
    x = mesh.centroids
    t0 = 300.0 + 10.0 * np.sin(np.pi * x[:, 2] / 0.02) + 3.0 * np.cos(np.pi * x[:, 0] / 0.01)
    faces = {"zmin": 4000.0, "xmin": 1500.0, "zmax": -2500.0}  # [W/m^2] into the specimen
    return mesh, t0, faces


@pytest.mark.parametrize("backend", ["fvm", "fem"])
@pytest.mark.parametrize("scheme", ["explicit", "implicit", "crank_nicolson"])
def test_stored_energy_change_equals_the_boundary_heat_flow(backend, scheme):
    from cosim.mesh.geometry import BOUNDARY_TAGS

    mesh, t0, faces = heterogeneous_open_box()
    boundary = {tag: {"kind": "flux", "value": q} for tag, q in faces.items()}
    comp = FACTORIES[backend]({"scheme": scheme, "boundary": boundary, "fluid": WATER}, BuildContext(None, [SOLID]))
    store = fields_for(mesh)
    store["cell.temperature"] = t0
    comp.initialize(mesh, store)
    e0 = comp.energy()
    dt = comp.max_dt() if scheme == "explicit" else 0.5
    n = 200
    for _ in range(n):
        comp.step(dt)
    power = sum(q * mesh.boundary_area[mesh.boundary_tag == BOUNDARY_TAGS.index(tag)].sum() for tag, q in faces.items())
    expected = power * n * dt  # [J], first law: the faces are the only source
    assert abs(expected) > 1.0, expected  # the balance is not trivially zero: > 1 J of the ~2e4 J stored
    change = comp.energy() - e0
    # round-off of the stored energy (~2e4 J, 1e-16 per operation, 200 steps) is ~1e-10 J; the issue's
    # bound, 1e-10 of the change, leaves a factor 10 000; a flux off by a sign or a factor 3 errs by O(1)
    assert abs(change - expected) <= 1e-10 * abs(expected), (change, expected)
