"""The monotone limiter's flux-corrected-transport fallback with advection (solvers/thermal/limited_correction.py).

When the corrected (non-orthogonal) step overshoots where its neighbours have no room to take the excess
(the 39 K step at a held end of the §4 bar rings by ~2 K), the repair fails and the step is the two-point
step plus the limited difference of the two. The advection's share of that difference,
A (x^H - x^L), used to be added unlimited: the ringing, ~1e-6 K through the whole bar after the implicit
solve, was advected into pores at the field's maximum. The full §4 scene with advection and held ends
rose to 372.16 + 2.1e-5 K in its first 2 ms; the shrunk bar below (solid conductivity 42 W/(m K), so
that its interior is still at the start temperature when the fluid moves) to 372.16 + 1.67e-6 K in 1 ms.

Expected: the discrete maximum principle (the two-point step is an M-matrix step in the conservative form
when the capacities change by the fluxes' inflow, and Zalesak's weights keep the combination within its
local range), so no cell leaves [333.16, 372.16] K, the held and the initial temperatures; and the whole
run's energy balances: the heat a limited step books through its held faces and with the advected enthalpy
is the low-order step's plus the limited face fluxes of its one-sided faces, which is what its accepted
temperatures take (solvers/thermal/time_scheme.py ``last_step``, scenarios/balance.py).
"""

from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest
import scipy.sparse as sp

from scenarios.balance import BalanceMonitor
from scenarios.thermal_contraction_bar import run_coupled
from solvers.thermal.advection_operator import upwind_advection_operator
from solvers.thermal.finite_volume_operator import ConductionParts
from solvers.thermal.limited_correction import CorrectionLimiter, advection_face_fluxes
from solvers.thermal.properties import capacity_inflow
from solvers.thermal.time_scheme import TimeScheme

SCENE = Path(__file__).resolve().parents[3] / "scenarios" / "thermal_contraction_bar.toml"
HELD, START = 333.16, 372.16  # [K] the held ends and the initial temperature
SHRUNK = ["specimen.size=[0.008, 0.008, 0.016]", "mesh.resolution=8", "time.end=0.001",
          "materials.solid.thermal_conductivity=42.0",
          *(f'thermal.boundary.{end}={{kind="temperature", value={HELD}}}' for end in ("zmin", "zmax")),
          "thermal.advection=true"]


@pytest.fixture(scope="module")
def advected():
    monitor, extremes, limited, closures = {}, [], [], []

    def on_step(c, record):
        closures.extend((s["limited"], s["closure"]) for s in monitor["m"]._pending)  # this macro step's thermal steps
        monitor["m"].on_step(c, record)
        thermal = next(x for x in c.components if x.name == "thermal")
        t = thermal.cell_temperature()
        extremes.append((t.min(), t.max()))
        limited.append(thermal._scheme.last_step["limited_out"])

    coupler = run_coupled(SCENE, SHRUNK, on_step, lambda c: monitor.setdefault("m", BalanceMonitor(c).attach()))
    return coupler, monitor["m"], np.array(extremes), limited, closures


def test_the_fallback_keeps_the_maximum_principle(advected):
    coupler, _, extremes, limited, _ = advected
    thermal = next(x for x in coupler.components if x.name == "thermal")
    assert thermal.advection and thermal.conservative
    assert any(np.any(p.channel) or np.any(p.contact) for p in thermal.advected_phases())  # the fluid moves
    assert any(out is not None for out in limited)  # flux-corrected transport took steps: the fallback is tested here
    # the round-off of the refined LU solves of the two-point step (measured 7.7e-12 K, 2e-14 relative,
    # here and 9.1e-12 K on the full §4 bar); the unlimited advection share gave 1.67e-6 K
    slack = 1e-11 * START
    assert extremes[:, 1].max() <= START + slack, extremes[:, 1].max() - START
    assert extremes[:, 0].min() >= HELD - slack, extremes[:, 0].min() - HELD


def test_the_whole_run_energy_balances_through_limited_steps(advected):
    # E = sum C T changes by the booked boundary heat (scenarios/balance.py): every thermal step here is
    # taken by flux-corrected transport (the repair failed: the held ends' 39 K step) and books the
    # low-order step's boundary heat plus the limited fluxes of its one-sided faces. Booking the high-order
    # step's instead left 2.6e-6 relative (-1.38e-6 J of -0.529 J, all in part "step").
    _, monitor, _, _, closures = advected
    e = monitor.result()["energy"]
    assert e.stored < 0 and e.boundary < 0  # the bar cools through its held ends
    assert e.sources["unadvected_mass"] == 0.0  # advection on: the moved fluid carries its heat
    assert monitor.limited_steps == len(closures) > 0 and all(limited for limited, _ in closures)
    # the round-off of the refined LU solves (REFINE_RTOL 1e-13 of the right-hand side ~C T / dt) and of the
    # limiter's sums over ~5 steps; measured 4.7e-13 relative (the 1e-10 of issue 13's balances)
    assert e.relative < 1e-10, e.line("energy")
    # each limited step closes on the heat it books (measured 2.2e-14 J in all): the booking is the step's own
    assert abs(e.parts["step"]) < 1e-10 * e.scale
    # the moves and the receives keep the heat (round-off of the capacity rescaling, ~1e-13 J per step)
    assert abs(e.parts["outside_steps"]) < 1e-10 * e.scale


@pytest.mark.parametrize("form", ["flux", "temperature"])
def test_the_advection_face_fluxes_are_the_operator(form):
    # an upwind operator on 6 cells, 5 channels and a boundary outflow at cell 5: the flux form has
    # +g at its upwind cell's diagonal and -g at (downwind, upwind); the temperature form +g at the
    # downwind diagonal and -g at (downwind, upwind). The face fluxes must give A v exactly (their
    # definition in advection_face_fluxes), and the pairs carry the channel enthalpies g v_u
    rng = np.random.default_rng(3)
    up, down = np.array([0, 1, 1, 3, 4]), np.array([1, 2, 3, 4, 5])
    g = rng.uniform(0.5, 2.0, len(up))
    diagonal = up if form == "flux" else down
    rows = np.concatenate([diagonal, down, [5]])
    cols = np.concatenate([diagonal, up, [5]])
    values = np.concatenate([g, -g, [0.7]])
    a = sp.csr_matrix((values, (rows, cols)), shape=(6, 6))
    v = rng.normal(size=6)
    cells_a, cells_b, flux = advection_face_fluxes(a, v)
    result = np.bincount(cells_a, flux, 6) - np.bincount(cells_b[cells_b >= 0], flux[cells_b >= 0], 6)
    assert np.allclose(result, a @ v, rtol=0, atol=1e-14)  # sums of a few products of O(1) numbers
    pairs = cells_b >= 0
    assert sorted(zip(cells_a[pairs], cells_b[pairs])) == sorted(zip(up, down))  # each channel upwind -> downwind
    if form == "flux":  # conservative: only the boundary outflow is one-sided, and carries sum(A v)
        assert np.array_equal(cells_a[~pairs], [5])
        assert np.isclose(flux[~pairs].sum(), (a @ v).sum(), rtol=0, atol=1e-14)  # O(1) sums, round-off


def test_a_limited_step_books_what_its_temperatures_take_through_the_boundary():
    # A chain of 6 pores (tests/verification/test_thermal_conservative_advection.py's: unequal channel
    # fluxes, water in at pore 0 at 290 K, out at pore 5), with a held face at pore 5 (280 K) and
    # Crank-Nicolson at a large step (it rings, so flux-corrected transport limits faces) in the
    # conservative form. Expected (time_scheme.py last_step): sum C^{n+1} x - sum C^n u = dt (enthalpy in -
    # out of the low-order step's state + two-point conduction at it - the limited one-sided fluxes).
    # Both limited parts are needed: through the held face and the advection's boundary outflow.
    n, cp, t_in, t_held = 6, 4180.0, 290.0, 280.0
    mesh = SimpleNamespace(n_cells=n, face_cells=np.array([[i, i + 1] for i in range(n - 1)]), channel_face=np.arange(n - 1),
                           fluid_cells=np.arange(n), contact_channel_vp=np.zeros((0, 2), dtype=int),
                           boundary_cell=np.array([0, n - 1]))
    channel = np.array([1.0, 0.9, 1.2, -0.3, 0.8]) * 1e-6  # [kg/s], one channel backwards
    boundary = np.array([-1.1e-6, 0.7e-6])  # in at face 0, out at face 1 [kg/s]
    i = np.arange(n - 1)
    div = sp.csr_matrix((np.r_[np.ones(n - 1), -np.ones(n - 1)], (np.r_[i, i], np.r_[i, i + 1])), shape=(n - 1, n))
    select = sp.csr_matrix(([1.0], ([0], [n - 1])), shape=(1, n))
    parts = ConductionParts(div=div, select=select, conductance=np.full(n - 1, 1.0), boundary_conductance=np.array([2.0]),
                            held=np.array([t_held]), dirichlet=np.array([1]), flux_source=np.zeros(n))
    cpn = np.full(n, cp)
    a_mat, s_adv = upwind_advection_operator(mesh, channel, cpn, None, boundary, np.array([t_in, np.nan]))
    d = capacity_inflow(mesh, cpn, channel, None, boundary)
    rng = np.random.default_rng(1)
    dt = 50.0
    c_old = cp * 1e-3 * (1.0 + rng.random(n))
    c_new = c_old + dt * d
    u = 300.0 + 40.0 * (np.arange(n) % 2)  # a saw-tooth: the trapezoidal step overshoots
    k_plain, s_plain = parts.plain
    ts = TimeScheme("crank_nicolson", "direct")
    ts.set_system(c_new, (k_plain + a_mat).tocsr(), s_plain + s_adv,
                  CorrectionLimiter(parts, advection=(a_mat, s_adv), method="fct"))
    ts.set_inflow(d)
    x = ts.step(u, dt, start_capacity=c_old)
    last = ts.last_step
    assert ts.limiter.limited_faces > 0 and last["operator"] == "low"  # the fallback limited faces
    (w, v), = last["states"]
    enthalpy = -boundary[0] * cp * t_in - boundary[1] * cp * v[n - 1]
    conduction = -2.0 * (v[n - 1] - t_held)
    out_held, out_advection = last["limited_out"]
    stored = np.dot(c_new, x) - np.dot(c_old, u)
    # round-off of a 6x6 LU solve and of the limiter's sums: ~1e-16 of the energies (~1e4 J) summed
    tolerance = 1e-12 * np.dot(c_old, u)
    assert abs(stored - dt * w * (enthalpy + conduction - out_held - out_advection)) < tolerance
    assert min(abs(dt * out_held), abs(dt * out_advection)) > 1e3 * tolerance  # each part far above it


def test_the_compiled_face_increments_equal_the_array_forms_bit_for_bit():
    # the reference: the array code the faces and increments were formed by before (tocoo, bincount of the
    # columns, concatenations), on an operator with stored zeros (a channel whose flux is zero: still a pair
    # face), a column summing to exactly zero (no one-sided face) and one to non-zero
    from solvers.thermal.limiter_kernels import face_increments

    rng = np.random.default_rng(7)
    n = 40
    a = sp.random(n, n, density=0.15, random_state=rng, format="csr")
    a.data[:5] = 0.0  # stored zeros
    a = (a + sp.diags(rng.uniform(1, 2, n))).tocsr()
    a.data[a.indices == 3] = 0.0  # column 3 sums to zero: no one-sided face there
    v, factor = rng.normal(size=n), rng.uniform(0.5, 2.0, n)
    faces_a, faces_b = rng.integers(0, n, 30), np.concatenate([rng.integers(0, n, 25), np.full(5, -1)])
    conduction = rng.normal(size=30)

    coo = a.tocoo()
    off = coo.row != coo.col
    column = np.bincount(coo.col, coo.data, n)
    one_sided = np.flatnonzero(column)
    ref_a = np.concatenate([faces_a, coo.col[off], one_sided])
    ref_b = np.concatenate([faces_b, coo.row[off], np.full(len(one_sided), -1)])
    ref_flux = np.concatenate([conduction, -coo.data[off] * v[coo.col[off]], column[one_sided] * v[one_sided]])
    ref_d_a = factor[ref_a] * ref_flux
    ref_d_b = np.where(ref_b >= 0, factor[np.maximum(ref_b, 0)] * ref_flux, 0.0)
    assert 3 not in one_sided and np.count_nonzero(coo.data[off] == 0.0) > 0  # the cases named above occur

    got = face_increments(faces_a, faces_b, conduction, a.indptr, a.indices, a.data, v, factor)
    for value, ref in zip(got, (ref_a, ref_b, ref_flux, ref_d_a, ref_d_b)):
        assert np.array_equal(value, ref)
    cells_a, cells_b, flux = advection_face_fluxes(a, v)  # the advection's faces alone
    assert np.array_equal(cells_a, ref_a[30:]) and np.array_equal(cells_b, ref_b[30:]) and np.array_equal(flux, ref_flux[30:])
    # no advection operator: the conduction faces alone
    empty = face_increments(faces_a, faces_b, conduction, np.zeros(1, dtype=np.int64), np.zeros(0, dtype=np.int64),
                            np.zeros(0), factor, factor)
    for value, ref in zip(empty, (ref_a, ref_b, ref_flux, ref_d_a, ref_d_b)):
        assert np.array_equal(value, ref[:30])
