"""The conservative form of the fluid's energy equation (solvers/thermal/time_scheme.py): on a chain
of pores whose mass fluxes do not balance (a compressible flow: each pore gains or loses mass), every
time scheme changes sum C T by exactly the enthalpy in minus out (the flux form of upwind advection,
paper eq. 4), and keeps a uniform temperature uniform when the capacities change by the fluxes' net
inflow (the pore network's mass balance). The temperature form of main does neither.
"""

from types import SimpleNamespace

import numpy as np
import pytest
import scipy.sparse as sp

from solvers.thermal.advection_operator import upwind_advection_operator
from solvers.thermal.properties import capacity_inflow
from solvers.thermal.time_scheme import TimeScheme

N = 6
CP = 4180.0  # [J/(kg K)] water
T_IN = 290.0  # [K] held temperature of the inflow face


def _chain():
    """Six pores in a row, channels i -> i+1 with unequal mass fluxes [kg/s]; water enters at pore 0
    through boundary face 0 (held T_IN) and leaves at pore 5 through face 1."""
    mesh = SimpleNamespace(
        n_cells=N, face_cells=np.array([[i, i + 1] for i in range(N - 1)]), channel_face=np.arange(N - 1),
        fluid_cells=np.arange(N), contact_channel_vp=np.zeros((0, 2), dtype=int), boundary_cell=np.array([0, N - 1]))
    channel = np.array([1.0, 0.9, 1.2, -0.3, 0.8]) * 1e-6  # one channel flows backwards
    boundary = np.array([-1.1e-6, 0.7e-6])  # in at face 0 (negative: into the specimen), out at face 1
    return mesh, channel, boundary


def _system(mesh, channel, boundary, conductance=2e-3):
    """Capacities, operator and source: conduction between neighbours (no boundary conduction, so the
    boundary terms are the enthalpy alone) plus the upwind advection of main's temperature form."""
    cp = np.full(N, CP)
    i = np.arange(N - 1)
    lap = sp.coo_matrix((np.r_[np.full(N - 1, conductance), np.full(N - 1, conductance), np.full(N - 1, -conductance),
                               np.full(N - 1, -conductance)], (np.r_[i, i + 1, i, i + 1], np.r_[i, i + 1, i + 1, i])),
                        shape=(N, N)).tocsr()
    a_mat, s_adv = upwind_advection_operator(mesh, channel, cp, None, boundary, np.array([T_IN, np.nan]))
    return cp, (lap + a_mat).tocsr(), s_adv


def _enthalpy(boundary, states):
    """Enthalpy in minus out [W] over a step, at its states [(w, v)]: in at T_IN, out at the last pore's."""
    return sum(w * (-boundary[0] * CP * T_IN - boundary[1] * CP * v[N - 1]) for w, v in states)


@pytest.mark.parametrize("scheme, dt", [("implicit", 5.0), ("crank_nicolson", 5.0), ("tr_bdf2", 5.0), ("explicit", 0.05)])
def test_energy_changes_by_the_enthalpy_in_minus_out(scheme, dt):
    mesh, channel, boundary = _chain()
    cp, k_mat, source = _system(mesh, channel, boundary)
    d = capacity_inflow(mesh, cp, channel, None, boundary)
    rng = np.random.default_rng(0)
    c_old = CP * 1e-3 * (1.0 + rng.random(N))  # ~1 g of water per pore [J/K]
    c_new = c_old + dt * d
    u = 300.0 + 20.0 * rng.random(N)
    ts = TimeScheme(scheme, "direct")
    ts.set_system(c_new, k_mat, source)
    ts.set_inflow(d)
    x = ts.step(u, dt, start_capacity=c_old)
    stored = np.dot(c_new, x) - np.dot(c_old, u)
    expected = dt * _enthalpy(boundary, ts.last_step["states"])
    # LU round-off of a 6x6 system: ~1e-16 of the energies (~30 J) summed
    assert abs(stored - expected) < 1e-12 * np.dot(c_old, u)
    assert abs(expected) > 1e-6 * np.dot(c_old, u)  # the enthalpy is a million times the tolerance above

    # main's temperature form, C^{n+1} (x - u) = dt (s - K x) from the new capacities, misses c_p dM dT
    # (measured 1e-3 of the enthalpy exchanged here, against 1e-12 of the energy above); not so the
    # explicit step, which evaluates the advection at u^n, where the capacity change books c_p dM too
    if scheme == "explicit":
        return
    ts.set_inflow(None)
    x = ts.step(u, dt)
    stored = np.dot(c_new, x) - np.dot(c_old, u)
    assert abs(stored - dt * _enthalpy(boundary, ts.last_step["states"])) > 1e-4 * abs(expected)


@pytest.mark.parametrize("scheme, dt", [("implicit", 5.0), ("crank_nicolson", 5.0), ("tr_bdf2", 5.0), ("explicit", 0.05)])
def test_a_uniform_temperature_stays_uniform_when_the_masses_follow_the_fluxes(scheme, dt):
    mesh, channel, boundary = _chain()
    cp, k_mat, source = _system(mesh, channel, boundary)
    d = capacity_inflow(mesh, cp, channel, None, boundary)
    c_old = np.full(N, CP * 1e-3)
    c_new = c_old + dt * d  # C^{n+1} - C^n = dt d: the network's mass balance per pore
    ts = TimeScheme(scheme, "direct")
    ts.set_system(c_new, k_mat, source)
    ts.set_inflow(d)
    x = ts.step(np.full(N, T_IN), dt, start_capacity=c_old)
    assert np.abs(x - T_IN).max() < 1e-10  # round-off of ~300 K (the solve's 1e-13 relative residual)
    # the capacity change taken at the start temperature without the capacity inflow (start capacities
    # given, d left out) moves it: by c_p dM / C, ~1e-2 here
    ts.set_inflow(None)
    x = ts.step(np.full(N, T_IN), dt, start_capacity=c_old)
    assert np.abs(x - T_IN).max() > 1e-3


def test_capacity_inflow_is_the_net_heat_capacity_inflow():
    """d_i = sum in |m| c_p,up - sum out |m| c_p,i - boundary outflow m_j c_p,i: by hand on the chain."""
    mesh, channel, boundary = _chain()
    cp = CP * np.array([1.0, 1.1, 1.2, 1.3, 1.4, 1.5])  # unequal, so that the upwind cell's c_p matters
    d = capacity_inflow(mesh, cp, channel, None, boundary)
    m = 1e-6
    expected = np.array([
        1.1 * m * cp[0] - 1.0 * m * cp[0],  # boundary inflow 1.1, channel 0 out 1.0
        1.0 * m * cp[0] - 0.9 * m * cp[1],
        0.9 * m * cp[1] - 1.2 * m * cp[2],
        1.2 * m * cp[2] + 0.3 * m * cp[4],  # channel 3 flows backwards: from pore 4 into pore 3
        -0.3 * m * cp[4] - 0.8 * m * cp[4],
        0.8 * m * cp[4] - 0.7 * m * cp[5],  # boundary outflow 0.7
    ])
    assert np.allclose(d, expected, rtol=1e-14, atol=0.0)  # the same sums in another order
