"""A homogeneous bar cooled at both ends against the Fourier series of the paper's eq. 11–12
(T0 = 323.16 K, ends at 293.16 K, lambda = 3.357 W/(m K), c_p = 929.51 J/(kg K),
rho = 2422.74 kg/m^3 from §3, t = 100 s), for both backends."""

import numpy as np
import pytest
from thermal_helpers import COOLED_ENDS, DIFFUSIVITY, T_END, T_INITIAL, bar_mesh, fields_for, run

from solvers.thermal import create_fem, create_fvm
from solvers.thermal.fourier import bar_cooling_fourier_series

LENGTH = 0.1  # [m]: 100 mm, the two cooling fronts (sqrt(alpha t) = 12 mm) stay apart
DEFAULT_MESH = dict(nz=50, n_cross=2, width=0.01)  # 10 x 10 x 100 mm, 2 mm hexahedra, 1,200 tetrahedra
OPTIONS = {"scheme": "crank_nicolson", "initial_temperature": T_INITIAL, "boundary": COOLED_ENDS}


@pytest.fixture(scope="module", params=["fvm", "fem"])
def cooled_bar(request):
    factory = {"fvm": create_fvm, "fem": create_fem}[request.param]
    mesh = bar_mesh(**DEFAULT_MESH, length=LENGTH)
    comp = run(factory, mesh, OPTIONS, t_end=100.0, dt=0.5)
    return request.param, mesh, comp


def test_bar_matches_fourier_series(cooled_bar):
    backend, mesh, comp = cooled_bar
    reference = bar_cooling_fourier_series(mesh.centroids[:, 2], 100.0, LENGTH, T_INITIAL, T_END, DIFFUSIVITY)
    error = np.abs(comp.cell_temperature() - reference).max()
    # measured 0.018 K (fvm) and 0.028 K (fem) at h = 2 mm, dt = 0.5 s; second order, so 0.05 K is 2x margin
    assert error < 0.05, f"{backend}: largest deviation from the Fourier series {error:.4f} K"


def test_bar_stays_between_the_boundary_and_initial_temperature(cooled_bar):
    _, _, comp = cooled_bar
    t = comp.cell_temperature()
    # maximum principle of the heat equation; 1e-6 K allows round-off and the non-orthogonal correction
    assert t.min() >= T_END - 1e-6 and t.max() <= T_INITIAL + 1e-6


def test_bar_is_one_dimensional(cooled_bar):
    _, mesh, comp = cooled_bar
    t = comp.cell_temperature()
    # cells of one z layer differ only by their centroid z inside the layer (the exact solution is 1D):
    # compare to the Fourier series evaluated at each centroid instead, already bounded above; here the
    # spread about the series across a layer must be below the 0.05 K accuracy
    reference = bar_cooling_fourier_series(mesh.centroids[:, 2], 100.0, LENGTH, T_INITIAL, T_END, DIFFUSIVITY)
    layer = np.floor(mesh.centroids[:, 2] / (LENGTH / DEFAULT_MESH["nz"])).astype(int)
    dev = t - reference
    spread = max(np.ptp(dev[layer == k]) for k in np.unique(layer))
    assert spread < 0.05


def test_published_fields(cooled_bar):
    _, mesh, comp = cooled_bar
    store = fields_for(mesh)
    comp.publish(store)
    t = comp.cell_temperature()
    np.testing.assert_allclose(store["cell.temperature"], t)
    # one particle (the structured box is particle 0): particle.temperature is the volume mean
    np.testing.assert_allclose(store["particle.temperature"], [np.average(t, weights=mesh.volumes)], rtol=1e-12)  # summation order only
