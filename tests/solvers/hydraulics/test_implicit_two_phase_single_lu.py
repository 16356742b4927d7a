"""The two-phase pressure system's LU in single precision where it is accurate enough
(solvers/hydraulics/vpn/pressure_factors.py ``single_or_double_lu``, implicit_two_phase_pressure.py
``PressureFactor`` / ``solve_pressure_system``).

Matrices: the volume-balance shape C + dt L (L a graph Laplacian of a 3-D grid, C a diagonal
capacitance). With C / diag ~1e-2 the float32 factors leave ~1e-6 of a random vector's residual:
kept in single precision; with C / diag ~1e-11 (a closed part at long steps, below float32's 6e-8)
their solve is noise: double precision. Expected solutions: scipy's direct solve (spsolve) of the
same matrix; GMRES on either factor stops at a relative residual of 1e-12.
"""

import numpy as np
import pytest
from scipy import sparse
from scipy.sparse.linalg import spsolve

from solvers.hydraulics.vpn.implicit_two_phase_pressure import PressureFactor, solve_pressure_system
from solvers.hydraulics.vpn.pressure_factors import SINGLE_PRECISION_RESIDUAL, single_or_double_lu


def _volume_balance(capacitance_share, k=12):
    """C + L on a k^3 grid (unit conductances, slightly unsymmetric rows as the 1/rho weights make
    them), C = share x the Laplacian's diagonal."""
    line = sparse.diags([-1.0, 2.0, -1.0], [-1, 0, 1], shape=(k, k))
    eye = sparse.identity(k)
    L = (sparse.kron(sparse.kron(line, eye), eye) + sparse.kron(sparse.kron(eye, line), eye)
         + sparse.kron(sparse.kron(eye, eye), line)).tocsr()
    L = L - sparse.diags(np.asarray(L.sum(axis=1)).ravel())  # row sums zero: a closed network
    rows = 1.0 + 0.01 * np.random.default_rng(2).random(k**3)
    A = sparse.diags(rows) @ L + sparse.diags(capacitance_share * L.diagonal() * rows)
    return A.tocsc()


@pytest.mark.parametrize("share, precision", [(1e-2, np.float32), (1e-11, np.float64)])
def test_single_precision_only_where_its_solve_is_accurate(share, precision):
    A = _volume_balance(share)
    lu = single_or_double_lu(A)
    assert lu.precision == precision
    v = np.random.default_rng(0).standard_normal(A.shape[0])
    residual = np.linalg.norm(v - A @ lu.solve(v)) / np.linalg.norm(v)
    assert residual <= SINGLE_PRECISION_RESIDUAL  # what was kept is accurate enough
    b = A @ np.cos(np.arange(A.shape[0]) / 100.0)
    x, factor = solve_pressure_system(A, b)
    # GMRES stops at a relative residual of 1e-12 or at the round-off floor of a backward-stable
    # solve, 64 ulps of |A| |x| + |b| (~1e-14 here): 1e-11 leaves a margin of 10
    assert np.linalg.norm(A @ x - b) <= 1e-11 * np.linalg.norm(b)
    if precision == np.float32:  # well conditioned (~4e2): the direct solve's x to 1e-10
        np.testing.assert_allclose(x, spsolve(A, b), rtol=1e-10, atol=1e-10 * np.max(np.abs(x)))
    # a saved factor is rebuilt the same (precision chosen by the same deterministic check)
    assert PressureFactor.from_data(factor.as_data()).lu.precision == factor.lu.precision


def test_a_failed_single_precision_factor_is_redone_in_double(monkeypatch):
    """A fresh single-precision factor whose GMRES fails (forced here by a factor that is noise) is
    replaced by a double-precision one of the same matrix before the exact LU."""
    import solvers.hydraulics.vpn.implicit_two_phase_pressure as pressure
    from solvers.hydraulics.vpn.pressure_factors import OrderedLU

    A = _volume_balance(1e-2)
    noisy = OrderedLU(A, np.float32)
    noisy.solve = lambda v: np.random.default_rng(1).standard_normal(len(v))  # a useless preconditioner
    monkeypatch.setattr(pressure, "single_or_double_lu", lambda matrix: noisy)
    b = A @ np.ones(A.shape[0])
    x, factor = solve_pressure_system(A, b)
    assert factor.lu is not noisy and factor.lu.precision == np.float64 and not factor.exact
    assert factor.as_data()["double"]  # and a restart rebuilds it in double precision
    np.testing.assert_allclose(x, spsolve(A, b), rtol=1e-10)  # well conditioned (~4e2), as above


def test_a_factor_exactly_singular_in_single_precision_is_made_in_double():
    # the scaled block of a closed pair of pores at a step ~1e10 times their relaxation time (the §4
    # bar's, logged at 0.30 s and after its remeshes): det = 1 - (1 - 7e-6)(1 + 7e-6) ~ 5e-11, which
    # float32 rounds to an exactly zero pivot; in double precision the block is regular
    e = 7.03e-6
    A = sparse.csc_matrix(np.array([[1.0, -(1.0 - e)], [-(1.0 + e - 2e-11), 1.0]]))
    lu = single_or_double_lu(A)  # (raised "Factor is exactly singular" before)
    assert lu.precision == np.float64
    b = np.array([1.0, -0.5])
    x = lu.solve(b)
    np.testing.assert_allclose(A @ x, b, rtol=0, atol=1e-4)  # cond ~1e11: backward error ~1e-16 x 1e11 x |x|


def test_a_closed_pair_of_pores_at_a_long_step_is_solved():
    """Two tetrahedral pores sharing a face, sealed from everything else (the closed two-pore pockets the
    §4 bar's meshes hold), 13% gas, one of them squeezed by 5% of its volume in a 1 s step: a step 1e10
    times the pair's relaxation time, whose pressure system's float32 factor was exactly singular
    ("singular Newton matrix", a retried step). Expected: the pair is closed, so each phase's mass is
    conserved, and at dt >> tau it ends at one pressure, which the pair's own mass balance and EOS
    give: the split of the pair's phase masses in the pair's end volume (solvers.fluids.split_two_phase)."""
    from cosim.fields import FieldStore
    from cosim.mesh import FLUID, SharedMesh
    from solvers.fluids import split_two_phase
    from solvers.hydraulics import create_vpn_implicit

    s = 1e-3
    nodes = np.array([[0, 0, 0], [s, 0, 0], [0, s, 0], [0, 0, s], [0, 0, -s]], float)
    mesh = SharedMesh(nodes, np.array([[0, 1, 2, 3], [0, 2, 1, 4]]), np.array([FLUID, FLUID], np.int8),
                      np.array([-1, -1]), np.array([[0, 0, -s], [s, s, s]]))
    comp = create_vpn_implicit({"phases": "two_phase", "initial_liquid_fraction": 0.87})
    comp.initialize(mesh, FieldStore(mesh.entity_sizes()))
    assert len(comp._i) == 1  # the pair: one face channel, no boundary flow
    V = comp.volume.copy()
    m_q, m_p = comp.liquid_mass.sum(), comp.gas_mass.sum()
    comp.volume_rate = np.array([-0.05 * V[0], 0.0])
    comp.step(1.0)
    V[0] *= 0.95
    np.testing.assert_allclose(comp.volume, V, rtol=1e-15)
    # flux form: the one channel's flux leaves one pore and enters the other (round-off of m + dt F)
    np.testing.assert_allclose([comp.liquid_mass.sum(), comp.gas_mass.sum()], [m_q, m_p], rtol=1e-15)
    P, a, _, _ = split_two_phase(comp.liquid, comp.gas, np.array([m_q]), np.array([m_p]), np.array([V.sum()]),
                                 comp.temperature[:1])
    assert P[0] > 1.2e5  # the squeeze raised the pair's pressure (13% gas, -2.5% volume)
    # volume-mean pressure and liquid volume: the pair's split to 1e-9 (Newton's 1e-10 of the mass; the
    # pores' own pressures scatter by ~1e-7 about it, the accepted residual in flux form times dt / tau)
    np.testing.assert_allclose(np.dot(comp.pressure, V) / V.sum(), P[0], rtol=1e-9)
    np.testing.assert_allclose(comp.pressure, P[0], rtol=1e-6)
    np.testing.assert_allclose(np.dot(comp.liquid_fraction, V), a[0] * V.sum(), rtol=1e-9)
