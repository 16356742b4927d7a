"""Sparse linear solves of the implicit thermal steps, residual-checked, from the field's libraries.

``direct``: sparse LU (scipy SuperLU), in a nested-dissection order when the unknowns' coordinates
are given (:mod:`solvers.thermal.ordering`; SuperLU's COLAMD otherwise).
``iterative``: scipy's Krylov solvers (conjugate gradients for a symmetric matrix, BiCGSTAB
otherwise) preconditioned by one V-cycle of classical (Ruge–Stüben) algebraic multigrid (pyamg).

**Reuse across steps.** A factorisation or hierarchy is kept with the matrix it was built from (the
reference). The same matrix is solved with it directly (LU) or as the preconditioner (AMG). A changed
matrix of the same size, within :data:`REUSE_MAX_CHANGE` of the reference in the Frobenius norm (the
advection matrix changes with the pore network's fluxes, the heat capacity with the pore water's
density, by ~1e-4 per step in the coupled scenes), is solved with the reference's factors: by
iterative refinement with the old LU (each step one pair of triangular solves, converging at the
rate :math:`\\|I - LU_{old}^{-1}A\\| \\approx` the relative change, so two or three steps), or by the
Krylov method preconditioned with the old hierarchy. When that takes more than
:data:`REUSE_REFACTOR_AFTER` refinement steps (LU) or twice the iterations of the hierarchy's first
solve plus :data:`REUSE_SLACK` (AMG), the factors are rebuilt for the next solve; when the matrix
changed more than that (a new step size), or refinement does not converge, at once.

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
from solvers.thermal.ordering import OrderedLU, nested_dissection
from solvers.thermal.split_solve import StiffBlock, row_contraction, split_solve  # noqa: F401 (row_contraction: re-exported)

log = logging.getLogger(__name__)

#: ``linear_solver = "auto"`` factorises up to this many unknowns and iterates above. Measured on the
#: §3 bar (28,484 cells, corrected step matrix, nested dissection): 1.2 s to factorise once, 25 ms
#: per solve, against ~200 ms per AMG-BiCGSTAB solve; the factors hold ~35x the matrix's entries
#: (about 200 MB at 28k cells, growing as N^(4/3)) and take O(N^2) to build, hence a limit
DIRECT_LIMIT = 40_000
#: relative residual the Krylov solver aims at (keeps energy conservation near round-off)
ITERATIVE_RTOL = 1e-10
#: a solution is accepted when its true residual is below this (10x the Krylov target: the
#: recursively updated residual of BiCGSTAB drifts from the true one by a few units of its target)
ACCEPT_RTOL = 1e-9
#: a failed iterative solve falls back to LU up to this many unknowns (3D LU fill: ~1 min at 2e5)
FALLBACK_DIRECT_LIMIT = 200_000
MAX_ITERATIONS = 500
#: refinement with reused LU factors goes on to this relative residual: that of a fresh factorisation
#: (measured 1.4e-14 to 3.1e-14 on the §3 bar's step matrices), so that a reused factorisation keeps
#: the energy of a step to round-off as a fresh one does (a residual r changes the energy by dt sum(r))
REFINE_RTOL = 1e-13
#: a matrix within this relative Frobenius distance of the reference reuses its factors as a preconditioner
REUSE_MAX_CHANGE = 0.05
#: refinement steps with an old LU before the matrix is factorised (at the largest change, 0.05, ~6 are needed)
REUSE_MAX_ITERATIONS = 10
#: a solve that needed more refinement steps than this refactorises for the next one (an LU solve
#: costs ~1/50 of a factorisation at 28k cells, so a few extra steps are cheaper than new factors)
REUSE_REFACTOR_AFTER = 4
#: AMG: a reused hierarchy is rebuilt once a solve takes more than 2x its first count plus this
REUSE_SLACK = 4
#: the thermal steps (:class:`~solvers.thermal.component_base.ThermalComponentBase`) solve by the split
#: iteration (:func:`~solvers.thermal.split_solve.split_solve`) first: the rows whose
#: :func:`~solvers.thermal.split_solve.row_contraction` is at most this are Jacobi rows, each iteration
#: shrinking their error at least 50-fold; the rest (the cells whose Fourier number at the step is
#: large: ~3% at a DEM step on a packing mesh) are solved exactly as one block
JACOBI_CONTRACTION = 0.02


class SingleLU:
    """The sparse LU of :class:`~solvers.thermal.ordering.OrderedLU` (the same nested-dissection order and
    diagonal pivots) in single precision, for mixed-precision iterative refinement (Wilkinson 1963;
    Langou et al. 2006; Carson & Higham 2018): the factors are made and applied in float32, the
    residuals :math:`b - A x` and the updates in float64, so the refined x reaches the same float64
    residual (:data:`REFINE_RTOL`) at the rate :math:`\\|I - (LU)^{-1}A\\|`, now the relative change of
    A plus ~:math:`\\kappa\\,\\epsilon_{32}`. On the §3 bar's step matrices (28,484 cells) the rates
    per step are the same as with float64 factors (5e-4), the solve 23 -> 17 ms, the factorisation
    1.27 -> 0.79 s (half the bytes of factors to read). ``solve`` scales its right-hand side to unit
    norm before rounding it to float32 (no underflow of a small residual)."""

    single = True

    def __init__(self, a_mat, points):
        self.perm = nested_dissection(a_mat, points)
        a_csr = sp.csr_matrix(a_mat)
        a32 = sp.csc_matrix(a_csr[self.perm][:, self.perm]).astype(np.float32)
        self.lu = spla.splu(a32, permc_spec="NATURAL", options={"DiagPivotThresh": OrderedLU.PIVOT_THRESHOLD})
        self.shape = a_csr.shape

    @property
    def fill(self) -> int:
        return int(self.lu.L.nnz + self.lu.U.nnz)

    def solve(self, b):
        b = np.asarray(b, dtype=np.float64)
        scale = float(np.max(np.abs(b), initial=0.0))
        x = np.zeros_like(b)
        if scale > 0 and np.isfinite(scale):
            x[self.perm] = self.lu.solve((b[self.perm] / scale).astype(np.float32)).astype(np.float64) * scale
        elif not np.isfinite(scale):
            x[:] = np.nan
        return x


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


def same_matrix(a_mat, reference) -> bool:
    """Whether two sparse matrices hold the same entries (same CSR pattern and values): the choice
    between the kept factors and refinement must depend on the values only, not on object identity,
    so that a restored run (whose matrices are new objects) solves as the uninterrupted run did."""
    if a_mat is None or reference is None or a_mat.shape != reference.shape:
        return False
    a, r = sp.csr_matrix(a_mat), sp.csr_matrix(reference)
    return a.nnz == r.nnz and np.array_equal(a.indptr, r.indptr) and np.array_equal(a.indices, r.indices) \
        and np.array_equal(a.data, r.data)


def relative_change(a_mat, reference) -> float:
    """:math:`\\|A - A_{ref}\\|_F / \\|A_{ref}\\|_F` (inf for another shape)."""
    if a_mat.shape != reference.shape:
        return np.inf
    norm = spla.norm(reference)
    return float(spla.norm(a_mat - reference) / norm) if norm > 0 else np.inf


class SparseSolver:
    """Solves ``A x = b`` for the thermal steps; see the module docstring. ``points`` (N, 3): the
    unknowns' coordinates, for the nested-dissection order of the LU (None: COLAMD)."""

    def __init__(self, mode: str = "auto", component: str = "thermal"):
        self.mode = mode
        self.component = component
        self.points = None
        self._lu = None
        self._lu_matrix = None  #: the matrix the LU was built from
        self._amg_matrix = None  #: the matrix the hierarchy was built from
        self._preconditioner = None
        self._amg_iterations = None  #: iterations of the hierarchy's first solve
        self._symmetric = None  #: (matrix, whether it is symmetric) of the last iterative solve
        self.factorizations = 0  #: LU factorisations made (for tests and benchmarks)
        self.iterations = 0  #: Krylov iterations made
        self.hierarchies = 0  #: AMG hierarchies built
        self._pending_lu = self._pending_amg = None  #: restored reference matrices, factorised at the next solve
        self.reuses = 0  #: solves of a changed matrix with older factors as the preconditioner
        #: a refined solve that took more steps than this refactorises for the next one (a caller whose
        #: factorisation costs many more solves than the thermal one's may allow more)
        self.refactor_after = REUSE_REFACTOR_AFTER
        #: a fresh LU's solution is accepted with a relative residual up to this (a Newton caller, whose
        #: residual is exact, may take a rougher direction from an ill-conditioned matrix)
        self.accept_rtol = ACCEPT_RTOL
        #: the split iteration (:meth:`_split`) is tried first, with the rows whose :func:`row_contraction` is
        #: at most this relaxed by Jacobi (0: never; the LU or AMG path alone, as the callers had it)
        self.jacobi_below = 0.0
        self.split_solves = 0  #: solves done by the split iteration
        self._split_block = None  #: the last split solve's stiff rows and block LU (kept for the next one)
        self.block_factorizations = 0  #: LUs of stiff blocks made by the split solves
        #: LU factors in single precision (:class:`SingleLU`, with the unknowns' points), every solve refined
        #: to :data:`REFINE_RTOL` in float64; a matrix whose single factors do not refine is factorised in
        #: float64, and the solver stays there (False: float64 factors, as before)
        self.single_precision = False
        self.single_failures = 0  #: factorisations in single precision that did not refine (then float64)

    # --- the kept factors as data (a restored run must go on with the same ones to step bit-identically)

    def reference_state(self) -> dict:
        """The matrices the kept LU and hierarchy were built from, as arrays (None where none is kept)."""

        def data(m):
            if m is None:
                return None
            m = sp.csr_matrix(m)
            return {"data": m.data.copy(), "indices": m.indices.copy(), "indptr": m.indptr.copy(), "n": m.shape[0]}

        block = self._split_block
        return {"lu": data(self._lu_matrix), "amg": data(self._amg_matrix),
                "amg_iterations": -1 if self._amg_iterations is None else int(self._amg_iterations),
                "split": None if block is None else {"n": block.n, "rows": block.rows.copy(), "block": data(block.matrix)}}

    def snapshot(self):
        """The kept factors and their reference matrices (objects, not copies: they are never changed
        in place), for :meth:`rewind` after a refused step."""
        return (self._lu, self._lu_matrix, self._pending_lu, self._amg_matrix, self._preconditioner,
                self._amg_iterations, self._pending_amg, self._split_block)

    def rewind(self, kept) -> None:
        """Back to the factors of :meth:`snapshot` (the counters keep counting)."""
        (self._lu, self._lu_matrix, self._pending_lu, self._amg_matrix, self._preconditioner,
         self._amg_iterations, self._pending_amg, self._split_block) = kept

    def restore_reference(self, state) -> None:
        """Rebuild the factors of :meth:`reference_state`'s matrices (kept if they are already these)."""
        if state is None:
            return

        def matrix(d):
            return None if d is None else sp.csr_matrix((d["data"], d["indices"], d["indptr"]), shape=(d["n"], d["n"]))

        def same(a, d):
            if a is None or d is None:
                return a is None and d is None
            a = sp.csr_matrix(a)
            return (a.shape[0] == d["n"] and np.array_equal(a.indptr, d["indptr"]) and np.array_equal(a.indices, d["indices"])
                    and np.array_equal(a.data, d["data"]))

        if not same(self._lu_matrix, state["lu"]):  # factorised at the next solve (with the points set by then)
            self._lu_matrix, self._pending_lu = None, matrix(state["lu"])
        if not same(self._amg_matrix, state["amg"]):
            self._amg_matrix = self._preconditioner = None
            self._pending_amg = matrix(state["amg"])
        self._amg_iterations = None if int(state["amg_iterations"]) < 0 else int(state["amg_iterations"])
        split, block = state.get("split"), self._split_block
        if split is None:
            self._split_block = None
        elif block is None or block.n != split["n"] or not np.array_equal(block.rows, split["rows"]) \
                or not same(block.matrix, split["block"]):
            self._split_block = StiffBlock(split["n"], np.array(split["rows"]), sp.csc_matrix(matrix(split["block"])))

    def direct(self, n: int) -> bool:
        return n <= DIRECT_LIMIT if self.mode == "auto" else self.mode == "direct"

    def set_points(self, points) -> None:
        """The unknowns' coordinates (N, 3) [m] for the LU's ordering (factors are kept: same unknowns), or
        a callable returning them (or None), called when a factorisation first needs them: a step solved
        without one (the split solve, a refinement with kept factors) never computes them."""
        self.points = points if callable(points) else None if points is None else np.asarray(points, dtype=np.float64)

    def _ordering_points(self):
        """The points of :meth:`set_points` (evaluated and kept if given as a callable)."""
        if callable(self.points):
            points = self.points()
            self.points = None if points is None else np.asarray(points, dtype=np.float64)
        return self.points

    def _amg(self, a_mat):
        import pyamg

        self.hierarchies += 1
        return pyamg.ruge_stuben_solver(sp.csr_matrix(a_mat)).aspreconditioner(cycle="V")

    def _factorise(self, a_mat, single=None):
        single = self.single_precision if single is None else single
        if self._lu_matrix is not a_mat:
            points = self._ordering_points()
            if points is not None and len(points) == a_mat.shape[0]:
                try:
                    self._lu = (SingleLU if single else OrderedLU)(a_mat, points)
                except RuntimeError:  # singular in float32 (a pivot lost to its rounding): float64 from here on
                    if not single:
                        raise
                    self._double_from_now()
                    self._lu = OrderedLU(a_mat, points)
            else:
                self._lu = spla.splu(sp.csc_matrix(a_mat))
            self._lu_matrix = a_mat
            self.factorizations += 1
        return self._lu

    def _is_symmetric(self, a_mat) -> bool:
        if self._symmetric is None or self._symmetric[0] is not a_mat:
            self._symmetric = (a_mat, is_symmetric(a_mat))
        return self._symmetric[1]

    def _krylov(self, a_mat, b, x0, preconditioner):
        count = [0]

        def callback(_):
            count[0] += 1

        method = spla.cg if self._is_symmetric(a_mat) else spla.bicgstab
        x, _info = method(a_mat, b, x0=x0, rtol=ITERATIVE_RTOL, atol=0.0, maxiter=MAX_ITERATIONS, M=preconditioner,
                          callback=callback)
        self.iterations += count[0]
        return x, count[0]

    def _refine(self, a_mat, b, x0, to_floor=False):
        """``(x, iterations)``: iterative refinement of ``x0`` with the reference's LU,
        :math:`x \\leftarrow x + (LU)^{-1}(b - A x)` (converging at the rate of
        :math:`\\|I - (LU)^{-1} A\\|`, about the relative change of A), until
        :math:`|b - A x| \\le` :data:`REFINE_RTOL` :math:`|b|`; x is None after
        :data:`REUSE_MAX_ITERATIONS`, or when a step does not halve the residual. ``to_floor``: on
        until a step no longer halves the residual (the float64 round-off of a direct solve), x then
        the last one if it is within REFINE_RTOL."""
        if to_floor:
            return self._refine_to_floor(a_mat, b, x0)
        x = np.array(x0, dtype=np.float64)
        norm_b = float(np.linalg.norm(b)) or 1.0
        r = b - a_mat @ x
        last = float(np.linalg.norm(r))
        for count in range(1, REUSE_MAX_ITERATIONS + 1):
            x += self._lu.solve(r)
            r = b - a_mat @ x
            self.iterations += 1
            norm_r = float(np.linalg.norm(r))
            if not np.isfinite(norm_r) or norm_r > 0.5 * last:  # diverging or stagnating
                break
            if norm_r <= REFINE_RTOL * norm_b:
                return x, count
            last = norm_r
        return None, count

    def _refine_to_floor(self, a_mat, b, x0):
        x = np.array(x0, dtype=np.float64)
        norm_b = float(np.linalg.norm(b)) or 1.0
        r = b - a_mat @ x
        last = float(np.linalg.norm(r))
        for count in range(1, REUSE_MAX_ITERATIONS + 1):
            step = self._lu.solve(r)
            trial = x + step
            r_trial = b - a_mat @ trial
            self.iterations += 1
            norm_r = float(np.linalg.norm(r_trial))
            if not np.isfinite(norm_r) or norm_r > 0.5 * last:  # at the floor (or diverging): the last x
                return (x, count) if last <= REFINE_RTOL * norm_b else (None, count)
            x, r, last = trial, r_trial, norm_r
        return (x, count) if last <= REFINE_RTOL * norm_b else (None, count)

    def _reusable(self, a_mat, reference) -> bool:
        return reference is not None and relative_change(a_mat, reference) <= REUSE_MAX_CHANGE

    def _split(self, a_mat, b, x0):
        """x by :func:`~solvers.thermal.split_solve.split_solve` with :attr:`jacobi_below`, or None (then
        the LU or AMG path solves)."""
        if not self.jacobi_below > 0:
            return None
        kept = self._split_block
        x, iterations, self._split_block = split_solve(a_mat, b, x0, self.jacobi_below, REFINE_RTOL, kept)
        if self._split_block is not None and self._split_block is not kept:
            self.block_factorizations += 1
        self.iterations += iterations
        if x is not None:
            self.split_solves += 1
        return x

    def solve(self, a_mat, b, x0):
        """x with ``A x = b`` (residual-checked); raises :class:`StepFailed` when no solve succeeds."""
        x = self._split(a_mat, b, x0)
        if x is not None:
            return x
        if self.direct(len(b)):
            return self._solve_direct(a_mat, b, x0)
        return self._solve_iterative(a_mat, b, x0)

    def _solve_direct(self, a_mat, b, x0):
        if self._pending_lu is not None:  # restored: the factors the run had
            self._factorise(self._pending_lu)
            self._pending_lu = None
        if self._lu_matrix is not a_mat and same_matrix(self._lu_matrix, a_mat):
            self._lu_matrix = a_mat  # the factors are this matrix's (a restored or rebuilt copy): solve directly
        if self._lu_matrix is not a_mat and self._reusable(a_mat, self._lu_matrix):
            x, count = self._refine(a_mat, b, x0)
            if x is not None:
                self.reuses += 1
                if count > self.refactor_after:  # the factors have aged: new ones for the next solve
                    self._lu_matrix = None
                return x
            log.debug("%s: refinement with the previous LU did not converge in %d iterations; refactorising",
                      self.component, count)
        x = self._fresh_direct(a_mat, b)
        residual = relative_residual(a_mat, x, b)
        if residual <= self.accept_rtol:
            return x
        raise StepFailed(f"{self.component}: the sparse LU solve left a relative residual of {residual:.3g} "
                         f"(at most {self.accept_rtol:g} accepted); the step matrix is singular or badly scaled")

    def _fresh_direct(self, a_mat, b):
        """x from the LU of ``a_mat`` itself: solved directly (float64 factors), or refined from the single
        factors' solution to the float64 round-off (as accurate as a direct float64 solve: a run with a
        constant matrix conserves energy to round-off); where that does not converge, from float64
        factors (kept from then on)."""
        lu = self._factorise(a_mat)
        x = lu.solve(b)
        if not getattr(lu, "single", False):
            return x
        refined, _ = self._refine(a_mat, b, x, to_floor=True)
        if refined is not None:
            return refined
        self._double_from_now()
        self._lu_matrix = None
        return self._factorise(a_mat, single=False).solve(b)

    def _double_from_now(self) -> None:
        self.single_failures += 1
        self.single_precision = False
        log.info("%s: single-precision LU factors failed (singular or not refining); float64 factors from now on",
                 self.component)

    def _solve_iterative(self, a_mat, b, x0):
        n = len(b)
        if self._pending_amg is not None:  # restored: the hierarchy the run had
            self._amg_matrix, self._preconditioner = self._pending_amg, self._amg(self._pending_amg)
            self._pending_amg = None
        fresh = self._amg_matrix is a_mat
        if not fresh and not self._reusable(a_mat, self._amg_matrix):
            self._preconditioner, self._amg_matrix, self._amg_iterations = self._amg(a_mat), a_mat, None
            fresh = True
        x, count = self._krylov(a_mat, b, x0, self._preconditioner)
        residual = relative_residual(a_mat, x, b)
        if residual <= ACCEPT_RTOL:
            if self._amg_iterations is None:
                self._amg_iterations = count
            elif not fresh:
                self.reuses += 1
                if count > 2 * self._amg_iterations + REUSE_SLACK:  # drifted: a new hierarchy for the next solve
                    self._amg_matrix = None
            return x
        log.info("%s: AMG-preconditioned Krylov left residual %.3g; retrying with the matrix's own hierarchy",
                 self.component, residual)
        self._preconditioner, self._amg_matrix, self._amg_iterations = self._amg(a_mat), a_mat, None
        x, count = self._krylov(a_mat, b, x0, self._preconditioner)
        residual = relative_residual(a_mat, x, b)
        if residual <= ACCEPT_RTOL:
            self._amg_iterations = count
            return x
        if n <= FALLBACK_DIRECT_LIMIT:
            log.info("%s: Krylov residual %.3g; falling back to sparse LU", self.component, residual)
            x = self._fresh_direct(a_mat, b)
            residual = relative_residual(a_mat, x, b)
            if residual <= ACCEPT_RTOL:
                return x
        raise StepFailed(f"{self.component}: the linear solve did not converge (relative residual {residual:.3g}, "
                         f"at most {ACCEPT_RTOL:g} accepted, {n} unknowns); try a smaller step")
