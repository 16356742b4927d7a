"""Sparse linear solves of the implicit thermal steps, residual-checked, from the field's libraries.

``direct``: sparse LU (scipy SuperLU), reused while the matrix is the same object.
``iterative``: scipy's Krylov solvers (conjugate gradients for a symmetric matrix, BiCGSTAB
otherwise) preconditioned by one V-cycle of classical (Ruge–Stüben) algebraic multigrid (pyamg),
the hierarchy built once from a reference matrix (the two-point operator at the current step size)
and reused for every solve with that step size, also for the limited-correction matrices of the
Picard iterations, which are spectrally close to it.

Every solution is checked: finite, and :math:`|b - A x| \\le` :data:`ACCEPT_RTOL` :math:`|b|`. A
failed iterative solve is retried with a hierarchy built from the matrix itself, then by LU when
the system has at most :data:`FALLBACK_DIRECT_LIMIT` unknowns; otherwise :class:`cosim.component.StepFailed`
is raised (the caller's state is left unchanged), never a diverged field returned.
"""

from __future__ import annotations

import logging

import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as spla

from cosim.component import StepFailed

log = logging.getLogger(__name__)

#: ``linear_solver = "auto"`` factorises up to this many unknowns and iterates above
DIRECT_LIMIT = 5_000
#: relative residual the Krylov solver aims at (keeps energy conservation near round-off)
ITERATIVE_RTOL = 1e-10
#: a solution is accepted when its true residual is below this (10x the Krylov target: the
#: recursively updated residual of BiCGSTAB drifts from the true one by a few units of its target)
ACCEPT_RTOL = 1e-9
#: a failed iterative solve falls back to LU up to this many unknowns (3D LU fill: ~1 min at 2e5)
FALLBACK_DIRECT_LIMIT = 200_000
MAX_ITERATIONS = 500


def is_symmetric(a_mat) -> bool:
    """Whether a sparse matrix equals its transpose to round-off."""
    diff = abs(a_mat - a_mat.T)
    return diff.nnz == 0 or float(diff.max()) <= 1e-12 * float(abs(a_mat).max())


def relative_residual(a_mat, x, b) -> float:
    """:math:`|b - A x| / |b|` (inf for a non-finite x; the absolute residual when b = 0)."""
    if not np.all(np.isfinite(x)):
        return np.inf
    norm_b = float(np.linalg.norm(b))
    return float(np.linalg.norm(b - a_mat @ x)) / (norm_b if norm_b > 0 else 1.0)


class SparseSolver:
    """Solves ``A x = b`` for the thermal steps; see the module docstring."""

    def __init__(self, mode: str = "auto", component: str = "thermal"):
        self.mode = mode
        self.component = component
        self._reference_key = None
        self._preconditioner = None
        self._symmetric = True
        self._lu = None
        self._lu_matrix = None
        self.factorizations = 0  #: LU factorisations made (for tests and benchmarks)
        self.iterations = 0  #: Krylov iterations made
        self.hierarchies = 0  #: AMG hierarchies built

    def direct(self, n: int) -> bool:
        return n <= DIRECT_LIMIT if self.mode == "auto" else self.mode == "direct"

    def set_reference(self, key, a_ref, symmetric: bool) -> None:
        """The matrix whose AMG hierarchy preconditions the solves until ``key`` changes."""
        if key == self._reference_key:
            return
        self._reference_key = key
        self._symmetric = symmetric
        self._preconditioner = None
        self._reference = a_ref

    def _amg(self, a_mat):
        import pyamg

        self.hierarchies += 1
        return pyamg.ruge_stuben_solver(sp.csr_matrix(a_mat)).aspreconditioner(cycle="V")

    def _factorise(self, a_mat):
        if self._lu_matrix is not a_mat:
            self._lu = spla.splu(sp.csc_matrix(a_mat))
            self._lu_matrix = a_mat
            self.factorizations += 1
        return self._lu

    def _krylov(self, a_mat, b, x0, preconditioner):
        count = [0]

        def callback(_):
            count[0] += 1

        method = spla.cg if self._symmetric else spla.bicgstab
        x, _info = method(a_mat, b, x0=x0, rtol=ITERATIVE_RTOL, atol=0.0, maxiter=MAX_ITERATIONS, M=preconditioner,
                          callback=callback)
        self.iterations += count[0]
        return x

    def solve(self, a_mat, b, x0):
        """x with ``A x = b`` (residual-checked); raises :class:`StepFailed` when no solve succeeds."""
        n = len(b)
        if self.direct(n):
            x = self._factorise(a_mat).solve(b)
            residual = relative_residual(a_mat, x, b)
            if residual <= ACCEPT_RTOL:
                return x
            raise StepFailed(f"{self.component}: the sparse LU solve left a relative residual of {residual:.3g} "
                             f"(at most {ACCEPT_RTOL:g} accepted); the step matrix is singular or badly scaled")
        if self._preconditioner is None:
            self._preconditioner = self._amg(self._reference)
        x = self._krylov(a_mat, b, x0, self._preconditioner)
        residual = relative_residual(a_mat, x, b)
        if residual <= ACCEPT_RTOL:
            return x
        log.info("%s: AMG-preconditioned Krylov left residual %.3g; retrying with the matrix's own hierarchy",
                 self.component, residual)
        x = self._krylov(a_mat, b, x0, self._amg(a_mat))
        residual = relative_residual(a_mat, x, b)
        if residual <= ACCEPT_RTOL:
            return x
        if n <= FALLBACK_DIRECT_LIMIT:
            log.info("%s: Krylov residual %.3g; falling back to sparse LU", self.component, residual)
            x = self._factorise(a_mat).solve(b)
            residual = relative_residual(a_mat, x, b)
            if residual <= ACCEPT_RTOL:
                return x
        raise StepFailed(f"{self.component}: the linear solve did not converge (relative residual {residual:.3g}, "
                         f"at most {ACCEPT_RTOL:g} accepted, {n} unknowns); try a smaller step")


# --- the former solver, kept for the benchmark's comparison ----------------------------------------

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
    raise StepFailed(f"thermal: BiCGSTAB did not converge in {iteration} iterations; "
                       "try thermal.linear_solver = 'direct' or a smaller step")
