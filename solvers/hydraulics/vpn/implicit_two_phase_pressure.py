r"""The pressure system of the fully implicit two-phase network: its fixed CSC pattern, the kept
preconditioner (a nested-dissection LU, single precision where accurate enough, or an AMG hierarchy,
:mod:`.pressure_factors`, chosen by ``hydraulics.pressure_solver``), and the solve that reuses it
(GMRES preconditioned by an earlier matrix's factor, with a coarse correction on the network's
connected parts). The matrix and the Newton updates built on it:
:mod:`.implicit_two_phase_algebra`; formulas: :mod:`.implicit_two_phase`.
"""

from __future__ import annotations

import numpy as np
from scipy import sparse
from scipy.sparse import csgraph
from numba import njit
from scipy.sparse.linalg import splu

from .pressure_factors import AmgHierarchy, OrderedLU, choose_solver, single_or_double_lu

__all__ = ["PressurePattern", "PressureFactor", "solve_pressure_system", "REUSE_RTOL", "REUSE_MAX_ITERATIONS",
           "AMG_MAX_ITERATIONS"]


class PressurePattern:
    """The CSC sparsity of the pressure matrix of a channel set (pores ``n``, channels ``i -> j``):
    where each entry of the assembly order (liquid i->j, j->i, gas i->j, j->i, then the diagonal)
    lands in the CSC data (duplicates, from both phases and parallel channels, are summed), so that
    a matrix is assembled by one ``bincount`` with no sort. ``solver``: ``hydraulics.pressure_solver``,
    the kind of :class:`PressureFactor` made for matrices of this pattern."""

    def __init__(self, n, i, j, solver="auto"):
        self.solver = solver
        i, j = np.asarray(i, np.int64), np.asarray(j, np.int64)
        diag = np.arange(n, dtype=np.int64)
        rows = np.concatenate([i, j, i, j, diag])
        cols = np.concatenate([j, i, j, i, diag])
        unique, self.position = np.unique(cols * n + rows, return_inverse=True)
        self.n, self.nnz = n, len(unique)
        self.indices = (unique % n).astype(np.int32)
        self.indptr = np.searchsorted(unique // n, np.arange(n + 1)).astype(np.int32)
        self.columns = (unique // n).astype(np.int64)
        self.key = (n, i.tobytes(), j.tobytes())
        graph = sparse.coo_matrix((np.ones(len(i)), (i, j)), shape=(n, n))
        #: the connected part of every pore (the coarse space of :func:`solve_pressure_system`)
        self.n_parts, self.parts = csgraph.connected_components(graph, directed=False)

    def matrix(self, values):
        """The CSC matrix of ``values`` in assembly order."""
        data = np.bincount(self.position, values, self.nnz)
        return sparse.csc_matrix((data, self.indices, self.indptr), shape=(self.n, self.n))


class PressureFactor:
    """An approximate inverse of a pressure matrix, ``lu.solve(v)``, kept as the preconditioner of
    later solves, with the matrix it was made from (kept so that a saved state can rebuild the
    identical factor: the ordering, SuperLU and pyamg are deterministic). ``solver``: the value of
    ``hydraulics.pressure_solver`` (:func:`.pressure_factors.choose_solver`): a
    nested-dissection LU (:class:`.pressure_factors.OrderedLU`) or an AMG hierarchy
    (:class:`.pressure_factors.AmgHierarchy`); ``exact``: a double-precision LU in SuperLU's
    symmetric minimum-degree order, whose solve is a direct one (the last resort of
    :func:`solve_pressure_system`). The nested-dissection LU is made in single precision where that
    is accurate enough (:func:`.pressure_factors.single_or_double_lu`), unless ``precision`` is given
    (``np.float64``: after a fresh single-precision factor failed)."""

    def __init__(self, matrix, solver="auto", exact=False, precision=None):
        self.matrix = matrix.tocsc()
        self.double = precision is not None  # the LU's precision given, not chosen (saved with the state)
        self.solver = choose_solver(solver, self.matrix.shape[0])
        self.exact = bool(exact)
        if self.exact:
            # nearly symmetric (row weights 1/rho of each pore): a symmetric minimum-degree ordering
            # keeps the fill low, as for the single-phase network
            self.lu = splu(self.matrix, permc_spec="MMD_AT_PLUS_A", diag_pivot_thresh=0.1,
                           options={"SymmetricMode": True})
        elif self.solver == "amg":
            self.lu = AmgHierarchy(self.matrix)
        else:
            self.lu = single_or_double_lu(self.matrix) if precision is None else OrderedLU(self.matrix, precision)
        #: GMRES iterations on this preconditioner before a fresh one is made
        self.max_iterations = AMG_MAX_ITERATIONS if self.solver == "amg" and not self.exact else REUSE_MAX_ITERATIONS

    def as_data(self) -> dict:
        m = self.matrix
        return {"data": m.data.copy(), "indices": m.indices.copy(), "indptr": m.indptr.copy(), "n": m.shape[0],
                "solver": self.solver, "exact": self.exact, "double": self.double}

    @classmethod
    def from_data(cls, data):
        if data is None:
            return None
        n = int(data["n"])
        return cls(sparse.csc_matrix((np.array(data["data"]), np.array(data["indices"]), np.array(data["indptr"])),
                                     shape=(n, n)), str(data.get("solver", "auto")), bool(data.get("exact", False)),
                   np.float64 if data.get("double", False) else None)


#: GMRES stop on a kept preconditioner: relative 2-norm residual of the Jacobi-scaled pressure
#: system. The Newton residual is always exact, so this sets only how much of the Newton update is
#: lost (a fraction 1e-12 of it: far below the Newton tolerance 1e-10 of the pores' masses)
REUSE_RTOL = 1e-12
#: GMRES iterations on a kept LU before a fresh one is cheaper (a solve costs ~1/10
#: of a factorisation on the packing meshes)
REUSE_MAX_ITERATIONS = 6
#: GMRES iterations on a kept AMG hierarchy (one V-cycle each; 15-23 reach 1e-12 on the closed
#: boxes at 1e-3 s, :mod:`.pressure_factors`) before a new hierarchy is built
AMG_MAX_ITERATIONS = 40


def solve_pressure_system(A, b, reuse=None, diagonal=None, columns=None, parts=None, solver="auto", rtol=None):
    r"""Solve :math:`A x = b` by GMRES on the Jacobi-scaled system :math:`(D A D)(D^{-1} x) = D b`,
    :math:`D = |\mathrm{diag} A|^{-1/2}` (every pore's row alike, whatever its size and stiffness),
    right-preconditioned by ``reuse`` (a :class:`PressureFactor` of the same shape, of an earlier
    matrix), accepted at a relative residual below :data:`REUSE_RTOL` or ``rtol`` if given (or the round-off floor)
    within the factor's ``max_iterations``; else (or without ``reuse``) by GMRES on a fresh
    :class:`PressureFactor` of A (``solver``: ``hydraulics.pressure_solver``); if that too fails,
    by a fresh double-precision LU's direct solve. Every accepted GMRES solution's residual is
    recomputed from A. Returns ``(x, factor)``, the factor used. The pressure matrix changes
    slowly between Newton iterates and between steps (the upwind conductances and capacitances of a
    slowly varying state), so one factor serves many solves. ``diagonal`` (A's diagonal)
    and ``columns`` (the column of every stored entry) save recomputing them if known.

    ``parts`` = ``(count, part of every pore)``, the network's connected parts: the preconditioner
    is then followed by a coarse correction on them, :math:`z \leftarrow z + P A_c^{-1} P^T (v - A z)`
    with P the parts' indicator vectors and :math:`A_c = P^T A P` (diagonal, since parts do not
    couple: each part's sum of entries, its capacitance plus its held faces' conductances). A closed
    part at long steps is a Laplacian regularised only by its pores' capacitances, so its mean
    pressure responds to the smallest change of the matrix (measured on a closed 13,182-pore box at
    1 s steps: the last step's LU alone misses the solution by 2.7e4 times its size, and GMRES on
    it does not converge in 30 iterations; with the correction it converges in 4)."""
    with np.errstate(divide="ignore"):
        d = 1.0 / np.sqrt(np.abs(A.diagonal() if diagonal is None else diagonal))
    if np.all(np.isfinite(d)):
        columns = np.repeat(np.arange(A.shape[1]), np.diff(A.indptr)) if columns is None else columns
        data = A.data * d[A.indices] * d[columns]
        scaled = sparse.csc_matrix((data, A.indices, A.indptr), shape=A.shape)
        norm_a = float(np.bincount(columns, np.abs(data), A.shape[1]).max())  # ||D A D||_1
        coarse = _coarse_entries(A, parts)

        def attempt(factor):
            for apply_inverse in _preconditioners(A, factor, parts, coarse):
                y = _preconditioned_gmres(scaled, d * b, lambda v: apply_inverse(v / d) / d, rtol or REUSE_RTOL,
                                          factor.max_iterations, norm_a)
                if y is not None:
                    return d * y
            return None

        candidates = [reuse] if reuse is not None and reuse.matrix.shape == A.shape else []
        for factor in candidates + [None, "double"]:
            if factor == "double":  # a fresh single-precision LU failed: in double precision
                if not (isinstance(fresh.lu, OrderedLU) and fresh.lu.precision == np.float32):
                    break
                factor = PressureFactor(A, solver, precision=np.float64)
            factor = fresh = PressureFactor(A, solver) if factor is None else factor
            x = attempt(factor)
            if x is not None:
                return x, factor
    factor = PressureFactor(A, solver, exact=True)
    return factor.lu.solve(b), factor


def _preconditioners(A, factor, parts, coarse):
    """The preconditioners GMRES tries with ``factor``, in order. An LU: its solve followed by the
    parts' coarse correction (:func:`_coarse_corrected`). An AMG V-cycle: alone, then between two
    coarse corrections (:func:`_coarse_wrapped`). Measured on a closed 1,296-pore box (§4 state): at
    1 s steps a coarse correction after the V-cycle stalls GMRES (40 iterations, against 22 for the
    V-cycle alone: the cycle's own coarsest level already holds the constant vectors, and the row
    sums, the parts' capacitances, vary by 25% between pores), while a Newton residual at the
    round-off level, whose solution is mostly a part's pressure level, needs the correction first
    (6-10 iterations; the V-cycle alone gives up at the first)."""
    if parts is None or isinstance(factor.lu, OrderedLU) or factor.exact:
        return [_coarse_corrected(A, factor.lu.solve, parts, coarse)]
    return [factor.lu.solve, _coarse_wrapped(A, factor.lu.solve, parts, coarse)]


def _coarse_wrapped(A, solve, parts, coarse):
    """The parts' coarse correction, then ``solve`` on the remaining residual, then the correction
    again (a symmetric two-level preconditioner); ``solve`` itself when a coarse entry is not
    positive and finite."""
    count, part = parts
    if not np.all(np.isfinite(coarse) & (coarse > 0.0)):
        return solve

    def wrapped(v):
        z = (np.bincount(part, v, count) / coarse)[part]
        z = z + solve(v - A @ z)
        return z + (np.bincount(part, v - A @ z, count) / coarse)[part]

    return wrapped


def _coarse_entries(A, parts):
    """Each part's sum of A's entries (:func:`solve_pressure_system`), or None without ``parts``."""
    if parts is None:
        return None
    count, part = parts
    return np.bincount(part, A @ np.ones(A.shape[0]), count)


def _coarse_corrected(A, solve, parts, coarse=None):
    """``solve`` followed by the parts' coarse correction (:func:`solve_pressure_system`; ``coarse``:
    the parts' entries, computed if None); ``solve`` itself when ``parts`` is None or a part's coarse
    entry is not positive and finite."""
    if parts is None:
        return solve
    count, part = parts
    coarse = _coarse_entries(A, parts) if coarse is None else coarse
    if not np.all(np.isfinite(coarse) & (coarse > 0.0)):
        return solve

    def corrected(v):
        z = solve(v)
        return z + (np.bincount(part, v - A @ z, count) / coarse)[part]

    return corrected


@njit(cache=True)
def _norm(v):
    """The 2-norm of a vector, summed in order (not by BLAS: :func:`_preconditioned_gmres`)."""
    total = 0.0
    for t in range(v.size):
        total += v[t] * v[t]
    return np.sqrt(total)


@njit(cache=True)
def _arnoldi_step(basis, k, v, H):
    """Modified Gram-Schmidt of ``v`` against ``basis[0..k]`` in place, the coefficients into
    ``H[0..k, k]`` and the remainder's norm into ``H[k + 1, k]``."""
    n = v.size
    for m in range(k + 1):
        s = 0.0
        for t in range(n):
            s += basis[m, t] * v[t]
        H[m, k] = s
        for t in range(n):
            v[t] -= s * basis[m, t]
    H[k + 1, k] = _norm(v)


@njit(cache=True)
def _combination(y, vectors, x):
    """``x = y @ vectors[:len(y)]``, in order."""
    x[:] = 0.0
    for m in range(y.size):
        c = y[m]
        for t in range(x.size):
            x[t] += c * vectors[m, t]


def _preconditioned_gmres(A, b, apply_inverse, rtol, max_iterations, norm_a=None):
    r"""Right-preconditioned GMRES from x = 0 (modified Gram-Schmidt, no restart): the x of the
    Krylov space of :math:`A M^{-1}` minimising :math:`\|b - A x\|`, or None if the relative
    residual (checked on the true residual once the estimate is below it) is not below ``rtol``,
    nor at the round-off floor of a backward-stable solve, within ``max_iterations``, or the mean
    rate of the iterations so far would not get it there.

    The vector operations (Gram-Schmidt, the combination, norms) are compiled loops rather than
    numpy's BLAS calls: on the 2-core machine shared with other jobs, a multithreaded OpenBLAS
    (its default) spends more CPU time waking and spinning its threads than the work itself
    (measured on the closed 13,182-pore box at 1e-3 s steps: 3.4 ms per ``norm`` of a 13k vector,
    the GMRES half of a 100 ms step, against 21 ms per step with ``OPENBLAS_NUM_THREADS=1``)."""
    b = np.ascontiguousarray(b, dtype=np.float64)
    beta = float(_norm(b))
    if beta == 0.0:
        return np.zeros_like(b)
    n = len(b)
    if norm_a is None:
        norm_a = float(abs(A).sum(axis=0).max())  # ||A||_1, the scale of |A| |x|
    basis = np.empty((max_iterations + 1, n))
    pre = np.empty((max_iterations, n))
    H = np.zeros((max_iterations + 1, max_iterations))
    basis[0] = b / beta
    for k in range(max_iterations):
        pre[k] = apply_inverse(basis[k])
        v = np.ascontiguousarray(A @ pre[k], dtype=np.float64)
        _arnoldi_step(basis, k, v, H)
        e = np.zeros(k + 2)
        e[0] = beta
        y = np.linalg.lstsq(H[: k + 2, : k + 1], e, rcond=None)[0]
        estimate = np.linalg.norm(H[: k + 2, : k + 1] @ y - e)
        x = np.empty(n)
        _combination(y, pre, x)
        # the round-off floor of any backward-stable solve (normwise backward error: 64 ulps of
        # |A| |x| + |b|): an ill-conditioned system (a closed network at long steps, where the
        # capacitances barely regularise the Laplacians) cannot get below it, and the direct LU
        # reaches no further; its residual is accepted there, as at the relative tolerance
        floor = 64.0 * np.finfo(float).eps * (norm_a * float(_norm(x)) + beta)
        target = max(rtol * beta, floor)
        if estimate <= target or H[k + 1, k] == 0.0:
            r = float(_norm(np.ascontiguousarray(b - A @ x, dtype=np.float64)))
            if np.all(np.isfinite(x)) and (r <= rtol * beta or r <= floor):
                return x
            if H[k + 1, k] == 0.0:
                return None
        # give up early when the mean reduction per iteration so far cannot reach the target in
        # time (a preconditioner from a matrix that has changed much: a fresh factorisation is cheaper)
        rate = (estimate / beta) ** (1.0 / (k + 1))
        if not (rate < 1.0 and rate ** (max_iterations - k - 1) * estimate <= target):
            return None
        basis[k + 1] = v / H[k + 1, k]
    return None
