"""The theta time scheme of :math:`C \\, du/dt = s - K u` with a reused sparse factorisation.

.. math:: (C/\\Delta t + \\theta K)\\, u^{n+1} = (C/\\Delta t - (1-\\theta) K)\\, u^n + s

theta = 0 explicit (forward Euler), 1 backward Euler, 1/2 Crank–Nicolson. The left-hand side is
solved by a sparse LU factorisation (scipy SuperLU), kept until the step or the system changes,
or, for large systems (3D LU fill grows like N^2: 100k cells take minutes), by Jacobi-preconditioned
BiCGSTAB warm-started from the previous step.
"""

from __future__ import annotations

import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as spla

#: ``linear_solver = "auto"`` factorises up to this many unknowns and iterates above
DIRECT_LIMIT = 5_000
#: relative residual of the iterative solve (keeps energy conservation near round-off)
ITERATIVE_RTOL = 1e-10


def gershgorin_explicit_limit(capacity, k_mat) -> float:
    """Largest forward-Euler step [s] by Gershgorin's theorem:
    :math:`\\Delta t \\le \\min_i 2 C_i / \\sum_j |K_{ij}|`. For a two-point (M-matrix) operator this
    is the classical Fourier limit :math:`\\min_i C_i / \\sum_f G_f` up to boundary terms; with
    advection it includes the Courant limit :math:`C_i / (\\dot m c_p)`."""
    if k_mat.shape[0] == 0:
        return np.inf
    row = np.asarray(abs(k_mat).sum(axis=1)).ravel()
    with np.errstate(divide="ignore"):
        limits = np.where(row > 0, 2.0 * capacity / np.where(row > 0, row, 1.0), np.inf)
    return float(limits.min())


class ThetaScheme:
    """Steps ``u`` of ``C du/dt = s - K u``; ``set_system`` whenever C, K or s change."""

    def __init__(self, theta: float, linear_solver: str = "auto"):
        self.theta = float(theta)
        self.linear_solver = linear_solver
        self.capacity = None
        self.k_mat = None
        self.source = None
        self._lhs = None
        self._lu = None
        self._lhs_dt = None
        self._limit = None
        self._last_increment = None
        self.factorizations = 0  #: LU factorisations made (for tests and benchmarks)
        self.iterations = 0  #: Krylov iterations made

    def set_system(self, capacity, k_mat, source) -> None:
        self.capacity = np.asarray(capacity, dtype=np.float64)
        self.k_mat = sp.csr_matrix(k_mat)
        self.source = np.asarray(source, dtype=np.float64)
        self._lhs = self._lu = self._lhs_dt = self._limit = None
        self._last_increment = None

    def explicit_limit(self) -> float:
        """Stability limit [s] of the scheme: Gershgorin's for theta < 1/2, inf for theta >= 1/2."""
        if self.theta >= 0.5:
            return np.inf
        if self._limit is None:
            self._limit = gershgorin_explicit_limit(self.capacity, self.k_mat) / (1.0 - 2.0 * self.theta)
        return self._limit

    def uses_direct_solver(self) -> bool:
        if self.linear_solver == "auto":
            return len(self.capacity) <= DIRECT_LIMIT
        return self.linear_solver == "direct"

    def step(self, u, dt: float):
        if self.theta == 0.0:
            return u + dt * (self.source - self.k_mat @ u) / self.capacity
        rhs = self.capacity / dt * u + self.source
        if self.theta < 1.0:
            rhs -= (1.0 - self.theta) * (self.k_mat @ u)
        if self._lhs is None or self._lhs_dt != dt:
            self._lhs = (sp.diags(self.capacity / dt) + self.theta * self.k_mat).tocsr()
            self._lhs_dt = dt
            self._lu = None
            if self.uses_direct_solver():
                self._lu = spla.splu(sp.csc_matrix(self._lhs))
                self.factorizations += 1
            else:
                self._inv_diag = 1.0 / self._lhs.diagonal()
                self._last_increment = None
        if self._lu is not None:
            return self._lu.solve(rhs)
        return self._iterate(rhs, u)

    def _iterate(self, rhs, u):
        # guess by linear extrapolation u^n + (u^n - u^{n-1}) when the last step had the same system
        last = self._last_increment
        guess = u + last if last is not None and last.shape == u.shape else u
        x, iterations = jacobi_bicgstab(self._lhs, rhs, guess, self._inv_diag, ITERATIVE_RTOL)
        self.iterations += iterations
        self._last_increment = x - u
        return x


def _dot(a, b) -> float:
    # einsum's own loop, not BLAS: threaded BLAS dots on a loaded machine were measured 60x slower
    return float(np.einsum("i,i->", a, b))


def jacobi_bicgstab(a_mat, b, x0, inv_diag, rtol: float, maxiter: int = 10_000):
    """Solve ``a_mat x = b`` by BiCGSTAB (van der Vorst 1992) right-preconditioned with the diagonal
    ``inv_diag``; stops when |b - A x| <= rtol |b|. Returns ``(x, iterations)``."""
    x = np.array(x0, dtype=np.float64)
    r = b - a_mat @ x
    tol2 = (rtol * np.sqrt(_dot(b, b))) ** 2
    if _dot(r, r) <= tol2:
        return x, 0
    r_hat = r.copy()
    rho = alpha = omega = 1.0
    v = np.zeros_like(b)
    p = np.zeros_like(b)
    for iteration in range(1, maxiter + 1):
        rho_new = _dot(r_hat, r)
        if rho_new == 0.0:
            break
        beta = (rho_new / rho) * (alpha / omega)
        p = r + beta * (p - omega * v)
        p_hat = inv_diag * p
        v = a_mat @ p_hat
        alpha = rho_new / _dot(r_hat, v)
        s = r - alpha * v
        x += alpha * p_hat
        if _dot(s, s) <= tol2:
            return x, iteration
        s_hat = inv_diag * s
        t = a_mat @ s_hat
        tt = _dot(t, t)
        omega = _dot(t, s) / tt if tt > 0 else 0.0
        x += omega * s_hat
        r = s - omega * t
        rho = rho_new
        if _dot(r, r) <= tol2:
            return x, iteration
        if omega == 0.0:
            break
    raise RuntimeError(f"thermal: BiCGSTAB did not converge in {iteration} iterations; "
                       "try thermal.linear_solver = 'direct' or a smaller step")
