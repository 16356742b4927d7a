"""The discrete maximum principle of thermal.fvm on a packing mesh (the monotone correction of
solvers.thermal.limited_correction): cooling from 333.16 K with both z faces at 293.16 K, the §4
materials (solid 420 W/(m K) against water 6, the paper's x10) and contrasts 1 to 1e3, steps 1e-4
to 10 s, backward Euler. No cell may leave [293.16, 333.16] K by more than 1e-9 K."""

import numpy as np
import pytest
from thermal_helpers import fields_for

from cosim.component import BuildContext
from cosim.materials import Material
from cosim.mesh import build_mesh
from cosim.specimen import random_packing
from solvers.thermal import create_fvm

T_HOT, T_COLD = 333.16, 293.16
WATER = {"density": 1000.0, "thermal_conductivity": 6.0, "heat_capacity": 4180.0}  # the paper's §4 (x10)
ENDS = {"zmin": {"kind": "temperature", "value": T_COLD}, "zmax": {"kind": "temperature", "value": T_COLD}}
BOUND = 1e-9  # [K] the requirement: round-off of the solves only


@pytest.fixture(scope="module")
def packing():
    """A 6 x 6 x 12 mm packing, porosity 0.3, ~2,700 cells (skewed, mixed tetrahedra)."""
    spec = random_packing([0.006, 0.006, 0.012], (0.001, 0.0015), porosity=0.3, overlap=0.6, cut=True, seed=1)
    return spec, build_mesh(spec, 12)


def cooled(packing, solid_conductivity, dt, n_steps=5, **options):
    spec, mesh = packing
    solid = Material(density=2600.0, thermal_conductivity=solid_conductivity, heat_capacity=800.0)
    comp = create_fvm({"initial_temperature": T_HOT, "boundary": ENDS, "scheme": "implicit", "advection": False,
                       "fluid": WATER, **options}, BuildContext(spec, [solid]))
    comp.initialize(mesh, fields_for(mesh, spec.n_particles))
    lowest, highest = np.inf, -np.inf
    for _ in range(n_steps):
        comp.step(dt)
        t = comp.cell_temperature()
        lowest, highest = min(lowest, t.min()), max(highest, t.max())
    return comp, lowest, highest


@pytest.mark.parametrize("solid_conductivity", [6.0, 420.0, 6000.0], ids=["contrast1", "paper_s4", "contrast1e3"])
@pytest.mark.parametrize("dt", [1e-4, 1e-2, 1.0, 10.0])
def test_no_new_extrema(packing, solid_conductivity, dt):
    comp, lowest, highest = cooled(packing, solid_conductivity, dt)
    assert lowest >= T_COLD - BOUND and highest <= T_HOT + BOUND, (lowest - T_COLD, highest - T_HOT)
    assert comp._scheme.high_order_failures == 0  # the corrected solve itself succeeded: no silent fallback


def test_the_linear_correction_breaks_the_maximum_principle_there(packing):
    # the test above can fail: the unlimited correction undershoots on this mesh (measured -2.8 K at
    # 1e-4 s, -4.1 K at 1e-2 s with the §4 materials); 0.1 K is far above round-off
    _, lowest, _ = cooled(packing, 420.0, 1e-2, correction_limiter="none")
    assert lowest < T_COLD - 0.1, lowest - T_COLD


def test_the_limited_correction_conserves_energy(packing):
    # adiabatic walls, a non-uniform start: the limited face fluxes leave one cell and enter the other
    spec, mesh = packing
    solid = Material(density=2600.0, thermal_conductivity=420.0, heat_capacity=800.0)
    comp = create_fvm({"scheme": "implicit", "advection": False, "fluid": WATER}, BuildContext(spec, [solid]))
    store = fields_for(mesh, spec.n_particles)
    store["cell.temperature"] = T_COLD + 40.0 * (mesh.centroids[:, 2] > 0.006)
    comp.initialize(mesh, store)
    e0 = comp.energy()
    for _ in range(5):
        comp.step(1e-2)
    limiter = comp._scheme.limiter
    assert limiter.limited_faces > 0  # the limiter acted (so this checks its fluxes, not just the linear ones)
    # 1e-12 relative: LU solves and the flux sums at round-off of ~3e6 J
    assert abs(comp.energy() - e0) <= 1e-12 * abs(e0), (comp.energy() - e0) / e0


def test_the_limiter_changes_the_corrected_step_only_around_the_cells_it_would_push_out_of_bounds(packing):
    # "limit only where an extremum would be created": one backward-Euler step from the same start with
    # the linear and the monotone correction; the corrected solution x_H is kept bit for bit except in
    # the cells outside their bounds and the face neighbours that took their excess heat (the former
    # flux-corrected transport from the two-point step changed ~4,000 faces here, and moved the §3 bar's
    # centre line 1.4 K off the linear correction's)
    spec, mesh = packing
    solid = Material(density=2600.0, thermal_conductivity=420.0, heat_capacity=800.0)
    steps = {}
    start = None
    dt = 0.1  # a step at which the (dissipative) linear correction still leaves the range from this start
    for limiter in ("monotone", "none"):
        comp = create_fvm({"initial_temperature": T_HOT, "boundary": ENDS, "scheme": "implicit", "advection": False,
                           "fluid": WATER, "correction_limiter": limiter}, BuildContext(spec, [solid]))
        comp.initialize(mesh, fields_for(mesh, spec.n_particles))
        if start is None:  # a cooled state within the bounds, from which the linear correction steps out of them
            comp.step(dt)
            start = comp.u.copy()
        comp.u = start.copy()
        comp.step(dt)
        steps[limiter] = comp
    lin, mono = steps["none"].cell_temperature(), steps["monotone"].cell_temperature()
    limiter = steps["monotone"]._scheme.limiter
    assert limiter.repair_failures == 0 and limiter.limited_faces > 0  # repaired, not by the fallback
    changed = np.flatnonzero(lin != mono)
    assert 0 < len(changed) < 0.02 * mesh.n_cells, len(changed)  # measured: 10 of 2,667 cells
    assert lin.min() < T_COLD - 1e-3  # the linear correction does leave the range in this step
    assert mono.min() >= T_COLD - BOUND and mono.max() <= T_HOT + BOUND
    assert abs(steps["monotone"].energy() - steps["none"].energy()) <= 1e-12 * steps["none"].energy()  # heat moved, not made
