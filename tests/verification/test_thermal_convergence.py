"""Convergence orders of both thermal backends on the cooled bar of the paper's §3 (eq. 11–12),
fitted with np.polyfit on log(error) against log(h) and log(dt)."""

import numpy as np
import pytest
from thermal_helpers import COOLED_ENDS, DIFFUSIVITY, T_END, T_INITIAL, bar_mesh, run

from solvers.thermal import create_fem, create_fvm
from solvers.thermal.fourier import bar_cooling_fourier_series

LENGTH, T_FINAL = 0.1, 100.0
FACTORIES = {"fvm": create_fvm, "fem": create_fem}


def fitted_order(sizes, errors):
    return np.polyfit(np.log(sizes), np.log(errors), 1)[0]


def bar_error(backend, nz, dt, scheme="crank_nicolson", t_final=T_FINAL):
    mesh = bar_mesh(nz, n_cross=1, length=LENGTH)  # cubes of side h = L / nz, each six tetrahedra
    comp = run(FACTORIES[backend], mesh, {"scheme": scheme, "initial_temperature": T_INITIAL, "boundary": COOLED_ENDS},
               t_final, dt)
    reference = bar_cooling_fourier_series(mesh.centroids[:, 2], t_final, LENGTH, T_INITIAL, T_END, DIFFUSIVITY)
    return np.abs(comp.cell_temperature() - reference).max()


@pytest.mark.parametrize("backend", ["fvm", "fem"])
def test_spatial_order_is_two(backend):
    nz = np.array([10, 20, 40, 80])
    # Crank-Nicolson at dt = 0.1 s: its time error (~1e-5 K) is far below the finest spatial error (~5e-3 K)
    errors = [bar_error(backend, n, dt=0.1) for n in nz]
    order = fitted_order(LENGTH / nz, errors)
    # second order expected (exact for linear fields, smooth solution); +-0.2 covers the pre-asymptotic coarsest mesh
    assert 1.8 < order < 2.2, f"{backend}: spatial order {order:.3f}, errors {errors}"


def semi_discrete_error(backend, scheme, dts, nz=20):
    """Max difference to the same mesh's solution at a 16x finer Crank-Nicolson step: the time error alone."""
    mesh = bar_mesh(nz, n_cross=1, length=LENGTH)
    options = {"initial_temperature": T_INITIAL, "boundary": COOLED_ENDS}
    fine = run(FACTORIES[backend], mesh, {**options, "scheme": "crank_nicolson"}, T_FINAL, min(dts) / 16).cell_temperature()
    return [np.abs(run(FACTORIES[backend], mesh, {**options, "scheme": scheme}, T_FINAL, dt).cell_temperature() - fine).max()
            for dt in dts]


@pytest.mark.parametrize("backend", ["fvm", "fem"])
@pytest.mark.parametrize("scheme, expected", [("implicit", 1.0), ("crank_nicolson", 2.0)])
def test_temporal_order(backend, scheme, expected):
    dts = np.array([4.0, 2.0, 1.0, 0.5])
    errors = semi_discrete_error(backend, scheme, dts)
    order = fitted_order(dts, errors)
    # backward Euler is first and Crank-Nicolson second order (measured within 0.002 of both); 0.05 for round-off
    assert abs(order - expected) < 0.05, f"{backend} {scheme}: temporal order {order:.3f}, errors {errors}"


@pytest.mark.slow
@pytest.mark.parametrize("backend", ["fvm", "fem"])
def test_spatial_order_on_finer_meshes(backend):
    nz = np.array([20, 40, 80, 160])
    errors = [bar_error(backend, n, dt=0.025) for n in nz]
    order = fitted_order(LENGTH / nz, errors)
    assert 1.9 < order < 2.1, f"{backend}: spatial order {order:.3f}, errors {errors}"  # asymptotic range: tighter
