r"""Approximate inverses of the two-phase network's pressure matrix, kept over Newton iterations and
steps as GMRES preconditioners (:func:`.implicit_two_phase_pressure.solve_pressure_system`).

Both act on the Jacobi-scaled matrix :math:`S = D A D`, :math:`D = |\mathrm{diag} A|^{-1/2}`, of
the matrix they were made from, and apply :math:`v \mapsto D\, S^{-1}_\approx (D v)`:

* :class:`OrderedLU`: a SuperLU factorisation of S in a METIS nested-dissection order of the pores
  (pymetis; SuperLU's symmetric minimum degree when pymetis is absent). Measured on the closed
  all-fluid boxes (13,182 and 55,566 pores, §4 state, 1e-3 s): fill 1.46 M and 10.5 M entries
  against 1.87 M and 19.8 M with the minimum degree, factorisation 0.9 s against 3.1 s and a solve
  18 ms against 27 ms at 55,566 pores. Single precision halves the factors' memory traffic, but
  fails where a closed part at 1 s steps is nearly singular (smallest eigenvalue of S ~4e-10,
  below float32's 6e-8: its last pivots are noise, and the lowest mode it then amplifies is not
  the part's constant vector, which alone the caller's coarse correction takes out) and costs
  GMRES iterations on the packing meshes; so ``precision`` defaults to float64, and
  :func:`single_or_double_lu` takes float32 only where a check solve shows it accurate enough.
* :class:`AmgHierarchy`: a pyamg smoothed-aggregation hierarchy of S (constant near-null space), one
  V-cycle per application. Measured on the same matrices (symmetric smoothed aggregation as CG
  preconditioner): 15-23 V-cycles (10.8 ms each at 55,566 pores) to a relative residual
  1e-8-1e-12, against 2-3 solves of the LU above; so it pays only where an LU cannot be stored
  (:func:`choose_solver`).
"""

from __future__ import annotations

import numpy as np
from scipy import sparse
from scipy.sparse.linalg import splu

__all__ = ["PRESSURE_SOLVERS", "AMG_AUTO_PORES", "SINGLE_PRECISION_RESIDUAL", "choose_solver", "jacobi_scale", "OrderedLU",
           "single_or_double_lu", "AmgHierarchy"]

#: the values of ``hydraulics.pressure_solver``
PRESSURE_SOLVERS = ("lu", "amg", "auto")

#: ``auto`` takes AMG from this many pores: the nested-dissection LU's fill grows as ~5 n^(4/3)
#: (fitted to 1.46 M and 10.5 M entries at 13,182 and 55,566 pores), 8 bytes each in single
#: precision, so ~2 GB at 6.5e5 pores; below that its solves are 4-5x cheaper than AMG's (measured
#: at 13k and 56k pores; extrapolated, not measured, beyond)
AMG_AUTO_PORES = 500_000


def choose_solver(solver: str, n: int) -> str:
    """``"lu"`` or ``"amg"`` for ``hydraulics.pressure_solver`` = ``solver`` on ``n`` pores."""
    if solver not in PRESSURE_SOLVERS:
        raise ValueError(f"hydraulics.pressure_solver: {solver!r} is not one of {', '.join(PRESSURE_SOLVERS)}")
    if solver == "auto":
        return "lu" if n < AMG_AUTO_PORES else "amg"
    return solver


def jacobi_scale(matrix, columns=None):
    """``(d, D A D)`` of a CSC ``matrix`` A, :math:`d = |\\mathrm{diag} A|^{-1/2}`; ``(None, None)`` if a
    diagonal entry is zero or not finite. ``columns``: the column of every stored entry, if known."""
    with np.errstate(divide="ignore"):
        d = 1.0 / np.sqrt(np.abs(matrix.diagonal()))
    if not np.all(np.isfinite(d)):
        return None, None
    columns = np.repeat(np.arange(matrix.shape[1]), np.diff(matrix.indptr)) if columns is None else columns
    data = matrix.data * d[matrix.indices] * d[columns]
    return d, sparse.csc_matrix((data, matrix.indices, matrix.indptr), shape=matrix.shape)


_ORDERINGS: dict = {}  # sparsity -> nested-dissection permutation, a few networks at most


def nested_dissection_order(matrix):
    """METIS nested-dissection permutation p (new-to-old: ``A[p][:, p]``) of the structurally
    symmetric CSC ``matrix``'s graph, cached per sparsity; None when pymetis is not installed."""
    try:
        import pymetis
    except ImportError:
        return None
    key = (matrix.shape[0], hash(matrix.indptr.tobytes()), hash(matrix.indices.tobytes()))
    if key not in _ORDERINGS:
        n = matrix.shape[0]
        columns = np.repeat(np.arange(n), np.diff(matrix.indptr))
        off = matrix.indices != columns
        graph = sparse.csr_matrix((np.ones(int(off.sum())), (columns[off], matrix.indices[off])), shape=(n, n))
        graph = (graph + graph.T).tocsr()  # symmetric pattern whatever the stored values
        order, _ = pymetis.nested_dissection(pymetis.CSRAdjacency(graph.indptr, graph.indices))  # (perm, iperm)
        if len(_ORDERINGS) >= 4:
            _ORDERINGS.pop(next(iter(_ORDERINGS)))
        _ORDERINGS[key] = np.asarray(order, dtype=np.int64)
    return _ORDERINGS[key]


class OrderedLU:
    """``solve(v)`` ~ :math:`A^{-1} v` by a SuperLU factorisation of the Jacobi-scaled A (module
    docstring) in ``precision`` (float32 or float64), nested-dissection ordered when pymetis is there."""

    def __init__(self, matrix, precision=np.float64):
        self.d, scaled = jacobi_scale(matrix)
        if self.d is None:  # a zero diagonal: unscaled, in double precision
            self.d, scaled, precision = np.ones(matrix.shape[0]), matrix.tocsc(), np.float64
        self.precision = precision
        self.order = nested_dissection_order(scaled)
        if self.order is None:
            self.lu = splu(scaled.astype(precision), permc_spec="MMD_AT_PLUS_A", diag_pivot_thresh=0.1,
                           options={"SymmetricMode": True})
        else:
            p = self.order
            self.lu = splu(scaled[p][:, p].tocsc().astype(precision), permc_spec="NATURAL", diag_pivot_thresh=0.1,
                           options={"SymmetricMode": True})

    @property
    def fill(self) -> int:
        return int(self.lu.L.nnz + self.lu.U.nnz)

    #: solves by any OrderedLU of this process (a benchmark statistic: LU solves per step)
    solves = 0

    def solve(self, v):
        OrderedLU.solves += 1
        w = (self.d * v).astype(self.precision)
        if self.order is None:
            return self.d * self.lu.solve(w)
        x = np.empty(len(v))
        x[self.order] = self.lu.solve(w[self.order])
        return self.d * x


#: a single-precision LU is kept when its solve of a fixed pseudo-random vector leaves at most this
#: relative residual (2-norm) on its own matrix; else the LU is made in double precision
SINGLE_PRECISION_RESIDUAL = 3e-3


def single_or_double_lu(matrix):
    r"""An :class:`OrderedLU` of ``matrix`` in single precision if that is accurate enough to
    precondition, else in double precision (module docstring).

    The test: one solve of a fixed pseudo-random vector v (all the matrix's modes), kept if
    :math:`\|v - A x\| \le` ``SINGLE_PRECISION_RESIDUAL`` :math:`\|v\|`. Measured (the two-phase
    pressure matrices, the caller's coarse correction applied): 7.5e-4 and 9.3e-5 on the closed
    13,182- and 55,566-pore boxes at 1e-3 s steps (GMRES then takes the same 2 solves per update
    as in double precision, each ~1/4 cheaper), 1.3e-2 on the heat bar's packing mesh at 1e-3 s
    (2.55 solves per update instead of 2: slower) and 7e-2 to 2e5 at 1 s steps (a closed part nearly
    singular: GMRES fails). Deterministic, so a saved state rebuilds the same factor.

    A single-precision factorisation that SuperLU finds exactly singular goes to double precision
    too: a closed part of two pores joined by one channel, at a step 1e10 times its relaxation time
    (the §4 bar at 0.15 s steps; a two-cell pocket a remesh leaves sealed), has the scaled block
    [[1, -(1 - e)], [-(1 + e'), 1]] whose determinant, ~C / (dt G) ~ 5e-11, is below float32's
    resolution: its second pivot rounds to exactly 0, while the double factor solves it."""
    try:
        single = OrderedLU(matrix, np.float32)
    except RuntimeError:  # exactly singular in float32 ("Factor is exactly singular")
        return OrderedLU(matrix)
    if single.precision == np.float32:
        v = np.random.default_rng(0).standard_normal(matrix.shape[0])
        residual = np.sqrt(np.sum((v - matrix @ single.solve(v)) ** 2)) / np.sqrt(np.sum(v * v))
        OrderedLU.solves -= 1  # a check, not a solve of the system
        if residual <= SINGLE_PRECISION_RESIDUAL:
            return single
    return OrderedLU(matrix)


class AmgHierarchy:
    """``solve(v)`` ~ :math:`A^{-1} v` by one V-cycle of a pyamg smoothed-aggregation hierarchy of the
    Jacobi-scaled A (module docstring), pyamg's nonsymmetric defaults, the constant vector as near
    null space (a closed part's pressure level)."""

    def __init__(self, matrix):
        import pyamg

        self.d, scaled = jacobi_scale(matrix)
        if self.d is None:
            raise ValueError("hydraulics.pressure_solver = 'amg' needs a pressure matrix with a nonzero diagonal")
        # the row weights 1/rho make A slightly unsymmetric; its symmetric part would not do: in a
        # closed part at long steps that asymmetry is of the order of the smallest eigenvalue
        self.hierarchy = pyamg.smoothed_aggregation_solver(scaled.tocsr(), symmetry="nonsymmetric", max_coarse=500)
        self._cycle = self.hierarchy.aspreconditioner(cycle="V")

    def solve(self, v):
        return self.d * self._cycle.matvec(self.d * v)
