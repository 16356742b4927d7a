"""Two-phase advection: each phase upwinded by its own mass flux with its own specific heat
(solvers/thermal/advection_operator.py phase_advection_operator, solvers/thermal/properties.py
phase_capacity_inflow, solvers/thermal/tvd_advection.py).

Expected values from the flux form of the fluid's energy equation per phase (paper eq. 4 written
for each phase k): the heat a channel carries is :math:`\\sum_k |\\dot m_k| c_{p,k}(u_k) T_{u_k}`, u_k
the upwind cell of phase k, and a pore's heat capacity is :math:`\\sum_k c_{p,k} M_k` (the "mass"
average), its phase masses changing by the net inflow of their own fluxes (the network's balance).
The set-up: plug flow through a row of pores, liquid and gas at different mass rates, and a
counter-current case (gas against the liquid), with per-cell specific heats.
"""

from types import SimpleNamespace

import numpy as np
import pytest
import scipy.sparse as sp

from cosim.mesh import SharedMesh
from solvers.thermal.advection_operator import phase_advection_operator, upwind_advection_operator
from solvers.thermal.properties import AdvectedPhase, capacity_inflow, phase_capacity_inflow
from solvers.thermal.time_scheme import TimeScheme
from solvers.thermal.tvd_advection import TvdCorrection

N = 6
HELD = np.array([290.0, 350.0])  # [K] held temperatures of the two boundary faces


def _row():
    """Six pores in a row, channels i -> i+1, boundary face 0 at pore 0 and face 1 at pore 5."""
    return SimpleNamespace(
        n_cells=N, face_cells=np.array([[i, i + 1] for i in range(N - 1)]), channel_face=np.arange(N - 1),
        fluid_cells=np.arange(N), contact_channel_vp=np.zeros((0, 2), dtype=int), boundary_cell=np.array([0, N - 1]))


def _phases(counter: bool, per_cell_cp: bool = True):
    """Liquid ~2e-6 kg/s left to right; gas ~3e-8 kg/s the same way, or (``counter``) right to left;
    the rates differ from channel to channel (a compressible flow: the pores gain or lose mass).
    Per-cell specific heats (``per_cell_cp``: the upwind cell's must be taken), else each phase's constant."""
    rng = np.random.default_rng(3)
    spread = per_cell_cp * rng.random((2, N))
    cp_l, cp_g = 4180.0 + 50.0 * spread[0], 1006.0 + 20.0 * spread[1]
    m_l = 1e-6 * np.array([2.0, 1.9, 2.2, 2.1, 2.0]), 1e-6 * np.array([-2.05, 2.1])  # channels; faces in at 0, out at 1
    m_g = 1e-8 * np.array([3.0, 3.6, 2.7, 3.3, 3.0]), 1e-8 * np.array([-3.1, 2.9])
    sign = -1.0 if counter else 1.0
    liquid = AdvectedPhase(cp_l, m_l[0], None, m_l[1])
    gas = AdvectedPhase(cp_g, sign * m_g[0], None, sign * m_g[1])
    return liquid, gas


def _flux_form(phases, t, held=HELD):
    """Net heat into each pore [W] from the formula, phase by phase, in a loop: what enters from the
    upwind neighbour (or through a held face) at its temperature and the phase's c_p there, minus
    what leaves at the pore's own."""
    q = np.zeros(N)
    for phase in phases:
        for c, m in enumerate(phase.channel):
            up, down = (c, c + 1) if m >= 0 else (c + 1, c)
            q[down] += abs(m) * phase.specific_heat[up] * t[up]
            q[up] -= abs(m) * phase.specific_heat[up] * t[up]
        for j, (cell, m) in enumerate(zip((0, N - 1), phase.boundary)):
            q[cell] += -m * phase.specific_heat[cell] * (held[j] if m < 0 else t[cell])
    return q


@pytest.mark.parametrize("counter", [False, True])
def test_operator_and_capacity_inflow_book_each_phase_at_its_upwind_cell(counter):
    mesh = _row()
    phases = _phases(counter)
    a_mat, source = phase_advection_operator(mesh, phases, HELD)
    d = phase_capacity_inflow(mesh, phases)
    t = 300.0 + 40.0 * np.random.default_rng(1).random(N)
    expected = _flux_form(phases, t)
    got = source - (a_mat @ t - d * t)  # the conservative operator K' = A - diag(d) of time_scheme.py
    # terms ~1e-2 W summed over 2 phases and 2 neighbours: round-off of a few ulps of the largest term
    np.testing.assert_allclose(got, expected, rtol=0, atol=1e-13 * np.abs(expected).max())
    # one phase gives the single-phase operator bit for bit (the single-phase path is unchanged)
    a1, s1 = upwind_advection_operator(mesh, phases[0].channel, phases[0].specific_heat, None, phases[0].boundary,
                                       HELD)
    a2, s2 = phase_advection_operator(mesh, phases[:1], HELD)
    assert np.array_equal(a1.toarray(), a2.toarray()) and np.array_equal(s1, s2)
    assert np.array_equal(capacity_inflow(mesh, *phases[0]), phase_capacity_inflow(mesh, phases[:1]))


@pytest.mark.parametrize("counter", [False, True])
@pytest.mark.parametrize("scheme, dt", [("implicit", 20.0), ("tr_bdf2", 20.0)])
def test_a_step_books_the_enthalpy_of_each_phase_exactly(counter, scheme, dt):
    """One step of the conservative form from the pore masses before to those after the network's
    per-phase balance: the stored energy changes by sum over phases of m_k c_k T_upwind dt at the
    faces, and a uniform row fed at its own temperature stays uniform (the maximum principle)."""
    mesh = _row()
    phases = _phases(counter, per_cell_cp=False)  # a phase's c_p constant, so that its capacity is c_p M
    cp_l, cp_g = phases[0].specific_heat, phases[1].specific_heat
    rng = np.random.default_rng(0)
    m_l0, m_g0 = 1e-3 * (1.0 + rng.random(N)), 2e-6 * (1.0 + rng.random(N))  # [kg] per pore
    # the network's per-phase mass balance over dt (independent of the thermal code): in minus out
    def moved(phase):
        net = np.zeros(N)
        np.add.at(net, np.arange(1, N), phase.channel)
        np.add.at(net, np.arange(N - 1), -phase.channel)
        net[[0, N - 1]] -= phase.boundary
        return dt * net
    m_l1, m_g1 = m_l0 + moved(phases[0]), m_g0 + moved(phases[1])
    c0, c1 = cp_l * m_l0 + cp_g * m_g0, cp_l * m_l1 + cp_g * m_g1  # [J/K] the "mass" average's capacities
    d = phase_capacity_inflow(mesh, phases)

    def step(u, held):
        a_mat, source = phase_advection_operator(mesh, phases, held)
        ts = TimeScheme(scheme, "direct")
        ts.set_system(c1, sp.csr_matrix(a_mat), source)
        ts.set_inflow(d)
        return ts.step(u, dt, start_capacity=c0), ts.last_step["states"]

    u = 300.0 + 40.0 * rng.random(N)
    x, states = step(u, HELD)
    faces = sum(w * _flux_form(phases, v).sum() for w, v in states)  # interior terms cancel: the faces' enthalpy
    stored = float(np.dot(c1, x) - np.dot(c0, u))
    assert abs(faces) > 1e-3  # W: a real exchange (the liquid enters 60 K colder than it leaves)
    # ~4 J/K per pore at 300 K: the LU solve's round-off of C T (1e-13 relative of ~1e4 J)
    assert abs(stored - dt * faces) < 1e-12 * float(np.dot(c1, x))
    # the maximum principle: both faces held at the row's temperature keep it uniform
    x, _ = step(np.full(N, 320.0), np.array([320.0, 320.0]))
    assert np.abs(c1 - c0).max() > 1e-3 * c0.max()  # the pores' capacities do change
    np.testing.assert_allclose(x, 320.0, rtol=1e-13)  # round-off of the solve
    # the former booking, the total flux at the upwind cell's mixture c_p, changes the capacities by
    # another amount than the phases do: the same uniform row leaves its temperature
    mix = (cp_l * m_l0 + cp_g * m_g0) / (m_l0 + m_g0)
    total = AdvectedPhase(mix, phases[0].channel + phases[1].channel, None, phases[0].boundary + phases[1].boundary)
    ts = TimeScheme(scheme, "direct")
    a_mix, s_mix = phase_advection_operator(mesh, [total], np.array([320.0, 320.0]))
    ts.set_system(c1, sp.csr_matrix(a_mix), s_mix)
    ts.set_inflow(phase_capacity_inflow(mesh, [total]))
    assert np.abs(ts.step(np.full(N, 320.0), dt, start_capacity=c0) - 320.0).max() > 1e-6


def test_tvd_correction_limits_each_phase_on_its_own_upwind_side():
    """On a box of cells with a linear temperature (every limiter gives psi(1) = 1: the correction
    is exactly half the jump, T_f = (T_u + T_w) / 2), the two-phase correction is the sum over the
    phases of |m_k| c_k,u_k (T_w - T_u) / 2 with each phase's own upwind cell u_k."""
    mesh = SharedMesh.structured_box([[0, 0, 0], [4e-3, 1e-3, 1e-3]], (4, 1, 1), solid=False)
    faces = mesh.face_cells[mesh.channel_face]
    rng = np.random.default_rng(2)
    m_l = rng.normal(0.0, 1e-6, len(faces))
    m_g = -np.sign(m_l) * 1e-8 * (1 + rng.random(len(faces)))  # gas against the liquid in every channel
    cp_l, cp_g = 4180.0 + 50 * rng.random(mesh.n_cells), 1006.0 + 10 * rng.random(mesh.n_cells)
    t = 300.0 + 1e3 * mesh.centroids @ np.array([2.0, -1.0, 0.5])  # linear: the least-squares gradient is exact
    n = mesh.n_cells
    gmat = sp.csr_matrix((3 * n, n))
    g0 = np.tile([2e3, -1e3, 0.5e3], n)  # its gradient [K/m], given (the correction's ratio r is then 1)
    tvd = TvdCorrection(mesh, [(m_l, cp_l), (m_g, cp_g)], (gmat, g0), "van_leer")
    source, _ = tvd(t)
    expected = np.zeros(n)
    for (a, b), ml, mg in zip(faces, m_l, m_g):
        for m, cp in ((ml, cp_l), (mg, cp_g)):
            up, down = (a, b) if m >= 0 else (b, a)
            phi = abs(m) * cp[up] * 0.5 * (t[down] - t[up])
            expected[down] += phi
            expected[up] -= phi
    # sums of ~1e-3 W terms: round-off
    np.testing.assert_allclose(source, expected, rtol=0, atol=1e-12 * np.abs(expected).max())
