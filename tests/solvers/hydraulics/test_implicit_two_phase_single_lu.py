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
