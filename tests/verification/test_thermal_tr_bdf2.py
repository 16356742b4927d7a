"""TR-BDF2 (thermal.scheme = "tr_bdf2"): second order in time on the structured bar, and no
ringing after the initial temperature step where Crank–Nicolson rings (structured bar at
dt = L^2/alpha/100, and the packing bar at the scene's step of 1 s)."""

import numpy as np
import pytest
from test_thermal_monotone import T_COLD, T_HOT, cooled, packing  # noqa: F401 (the fixture)
from thermal_helpers import COOLED_ENDS, DIFFUSIVITY, T_END, T_INITIAL, bar_mesh, run

from solvers.thermal import create_fem, create_fvm
from solvers.thermal.fourier import bar_cooling_fourier_series

LENGTH, T_FINAL = 0.1, 100.0
FACTORIES = {"fvm": create_fvm, "fem": create_fem}
OPTIONS = {"initial_temperature": T_INITIAL, "boundary": COOLED_ENDS}


def time_errors(backend, dts, nz=20, **extra):
    """Max difference to the same mesh's Crank–Nicolson solution at a 16x finer step: the time error alone."""
    mesh = bar_mesh(nz, n_cross=1, length=LENGTH)
    fine = run(FACTORIES[backend], mesh, {**OPTIONS, "scheme": "crank_nicolson", **extra}, T_FINAL, min(dts) / 16)
    return np.array([np.abs(run(FACTORIES[backend], mesh, {**OPTIONS, "scheme": "tr_bdf2", **extra}, T_FINAL, dt)
                            .cell_temperature() - fine.cell_temperature()).max() for dt in dts])


DTS = np.array([4.0, 2.0, 1.0, 0.5])


@pytest.mark.parametrize("backend, extra", [("fem", {}), ("fvm", {"correction_limiter": "none"})], ids=["fem", "fvm_linear"])
def test_order_two(backend, extra):
    errors = time_errors(backend, DTS, **extra)
    order = np.polyfit(np.log(DTS), np.log(errors), 1)[0]
    # measured 2.008 on both; 0.05 for round-off and the pre-asymptotic largest step
    assert abs(order - 2.0) < 0.05, (order, errors)


def test_order_two_with_the_monotone_correction():
    # the limiter (vertex-neighbourhood bounds, iterated) leaves the smooth bar alone: measured errors
    # 1.16e-3 ... 1.78e-5 K, order 2.008, the unlimited scheme's to 1e-8 K
    errors = time_errors("fvm", DTS)
    linear = time_errors("fvm", DTS[-1:], correction_limiter="none")
    order = np.polyfit(np.log(DTS), np.log(errors), 1)[0]
    assert abs(order - 2.0) < 0.05, (order, errors)  # as the unlimited scheme
    assert errors[-1] < 1.01 * linear[-1], (errors[-1], linear[-1])  # 1%: the same error at the smallest step


@pytest.mark.parametrize("backend", ["fvm", "fem"])
def test_no_ringing_at_a_large_step(backend):
    # dt = L^2 / alpha / 100 = 67 s, three steps: Crank-Nicolson's stiff modes flip sign each step
    # (measured 6.2 K (fvm, unlimited) and 8.1 K (fem) below the held 293.16 K); TR-BDF2 damps them
    dt = LENGTH**2 / DIFFUSIVITY / 100
    mesh = bar_mesh(50, n_cross=1, length=LENGTH)
    reference = bar_cooling_fourier_series(mesh.centroids[:, 2], 3 * dt, LENGTH, T_INITIAL, T_END, DIFFUSIVITY)
    t = run(FACTORIES[backend], mesh, {**OPTIONS, "scheme": "tr_bdf2"}, 3 * dt, dt).cell_temperature()
    assert t.min() >= T_END - 1e-9 and t.max() <= T_INITIAL + 1e-9  # 1e-9 K: solver round-off
    # measured 0.14 K (fem) and 0.12 K (fvm; 0.27 K without the limiter), backward Euler 1.30 K,
    # Crank-Nicolson 7.2 K (fvm, unlimited) and 10.6 K (fem); 0.5 K separates TR-BDF2 from both
    assert np.abs(t - reference).max() < 0.5
    cn = run(FACTORIES[backend], mesh, {**OPTIONS, "scheme": "crank_nicolson", "correction_limiter": "none"}, 3 * dt, dt)
    assert cn.cell_temperature().min() < T_END - 1.0  # the test can fail: Crank-Nicolson rings here


@pytest.mark.parametrize("solid_conductivity", [3.66, 420.0], ids=["solid3.66", "solid420"])
def test_no_ringing_on_the_packing_bar_at_the_scene_step(packing, solid_conductivity):
    # scene step 1 s, ten steps, water 6 W/(m K); without the limiter this mesh undershoots by
    # 37 / 44 K (Crank-Nicolson) and 3.3 / 8.2 K (TR-BDF2: its trapezoidal stage rings in the
    # stiff small cells); the monotone correction bounds TR-BDF2 by the two-point backward-Euler step
    _, lowest, highest = cooled(packing, solid_conductivity, 1.0, n_steps=10, scheme="tr_bdf2")
    assert lowest >= T_COLD - 1e-9 and highest <= T_HOT + 1e-9, (lowest - T_COLD, highest - T_HOT)
