r"""The linear solves of the single-phase implicit VPN's Newton iterations (:mod:`.implicit`): one
sparse LU of the Newton matrix, kept across iterations and steps together with its Jacobi scaling.

The Newton matrix :math:`J = \mathrm{diag}(V/\partial_\rho P) + \Delta t\,\mathcal{L}(g)` (symmetric
positive definite, fixed pattern per channel set, :class:`NewtonPattern`) is factorised as
:math:`D J D`, :math:`D = \mathrm{diag}(J)^{-1/2}` (unit diagonal: the pivots compare pores of any
size and stiffness alike), by scipy's SuperLU with diagonal pivots in the METIS nested-dissection
order of the pore graph (:func:`.pressure_factors.nested_dissection_order`, as the two-phase
network's; SuperLU's symmetric minimum-degree order of :math:`B + B^T` without pymetis). Measured on
the coupled benchmark's cubes (``benchmarks/bench_coupled.py``, resolution 4, no pore points; best
of 5, CPU, load ~4): 6,450 pores, fill 8.2e5 against 1.01e6 with the minimum degree, 1.53 against
1.84 ms per triangular-solve pair; 30,778 pores, fill 7.5e6 against 1.22e7, 11.8 against 18.7 ms
per pair and a factorisation of 0.52 against 1.88 s; on the advection bar's long 7,234-pore network
the two orders are alike (fill 2.76e5 / 2.79e5, 0.46 / 0.38 ms per pair). (The geometric nested
dissection of the thermal steps, :mod:`solvers.thermal.ordering`, gave more fill than the minimum
degree on these pore graphs: 7.1e5 against 2.8e5 on the bar.) The factors' triangular solves run as
:math:`L D L^T` from SuperLU's L and U's diagonal (:mod:`.ldlt_solve`: one factor streamed twice, 0.44-0.47
against 0.66-0.70 ms per pair at 6,450 pores; SuperLU's own solve where it exchanged rows). A refinement step
(the solve, the update and the residual on the kept pattern) is one compiled pass,
:func:`.ldlt_solve._ldlt_refine_step`.
A later Newton matrix :math:`J'` of the same pattern is solved with the kept factors by iterative refinement
**in the kept scaling** :math:`D`: with :math:`B = D J' D` and :math:`c = D R`,
:math:`y \leftarrow y + (LU)^{-1}(c - B y)`, the update :math:`D y`. The refinement converges at the
rate :math:`\|I - (DJD)^{-1} D J' D\|`.

**Why the scaling is kept with the factors.** Scaling every Newton matrix by its own diagonal,
:math:`D' J' D'`, makes the kept factors solve a matrix that differs from theirs by the similarity
:math:`S = D' D^{-1}` as well as by the change of :math:`J`: on the advection bar (7,234 pores, contact
channels up to 1e12 times weaker than face channels, :math:`\mathrm{cond}(DJD) \approx 10^{13}`) the
diagonal moves by up to 0.3% per 1 s step (the pore water's compressibility with its temperature)
while the Frobenius change of the scaled matrix is 7e-5, and :math:`\|(DJD)^{-1}(D'J'D') - I\| \approx
3.2`: the refinement diverged at every step and every step was factorised afresh (measured: 100
LUs in 100 steps, one refined solve). In the kept scaling the same matrices refine at a rate of
~5e-3 per step (5-6 steps to 1e-13).

**Stopping.** The refinement stops at a relative residual :math:`|c - By| \le` :data:`REFINE_RTOL`
:math:`|c|`, or at the round-off floor of any backward-stable solve, 64 ulps of
:math:`\|B\|_1 \|y\| + \|c\|` (the normwise backward error; the floor of the two-phase pressure
system's GMRES too): an ill-conditioned network (weak contact channels, closed parts at long steps)
stops there, ~1e-8 relative on the advection bar, where a fresh LU's solve reaches no further
either. A refinement step that does not halve the residual before either, or
:data:`MAX_REFINEMENTS` steps, refactorise at once (the matrix has changed too much for the kept
factors). Given a tolerance per entry of the solution (the Newton's pressure tolerance, for the
linear liquid's affine system, :mod:`.implicit`), the refinement stops as well once its
estimated error, :math:`q/(1-q)` times the last correction at the contraction :math:`q` of the
last two corrections (below 1/2), is below it in every entry. A refined solve that took more than :data:`REFACTOR_AFTER` steps factorises for the next
solve: a factorisation costs ~50 refined steps (measured, CPU: 24 ms against 0.5 ms per
triangular-solve pair at 7,234 pores, 66 ms against 1.2 ms at 6,511), and eight steps are a rate
of ~0.02 per step, an aged factorisation. A fresh factorisation's solve is
accepted to a relative residual of :data:`FRESH_RTOL` (it is a Newton direction: the Newton
residual is exact and the line search checks it; measured up to 2.5e-6 on the advection bar with
degenerate contact apertures); above that :class:`cosim.component.StepFailed`.

**Start.** A step's first Newton system (``recycle``) starts its refinement from the Galerkin
solution :math:`y_0 = Q (Q^T B Q)^{-1} Q^T c` in the span Q (orthonormalised) of the last
:data:`RECYCLED` such systems' solutions, the best start in that span in B's energy norm (never
worse than zero there). On a mesh that follows the DEM, the steps' updates are driven by the
particles' smooth motion, so the next one lies nearly in the span of the last few: on the coupled
benchmark's network (2,273 spheres, 6,511 pores, updates of up to 2.8 MPa to be solved to 1e-10
of the largest pressure) the start leaves 1e-4 to 1e-5 of the residual, and the refinement needs
3 triangular-solve pairs instead of 4.6 on average (5 as the factors age), for one product of B
with the span and a QR of it (~0.8 ms against ~1.3 ms per pair). The contraction q of the stop
is then at least the one seen at the last stop: from a good start the first two corrections
understate the contraction of the slower components left in its error (measured: errors up to 29
times the tolerance from 12 kept solutions with the two-correction estimate, at most 0.75 with
this). A solve that reaches the relative residual or the floor is within its tolerance too when
the estimate says so.

**Limited solves** (``hydraulics.max_refinements = k``, :mod:`.implicit`'s linear liquid). A recycled
solve from a full span (:data:`RECYCLED` kept solutions) stops after k refinement steps, instead of at
the tolerance, when every step halved the residual and the estimated error, :math:`q/(1-q)` times
the last correction at that step's contraction :math:`q = |r_k|/|r_{k-1}|` (at least the last stop's),
is below the bound the caller gives in every entry; otherwise it refines on as without the limit
(and gives the factors up, or refactorises, as above). The error of k steps from the start
:math:`y_0` is :math:`e_k = (I - M^{-1}B)^k e_0` (M the kept factors' matrix), and since
:math:`I - M^{-1}B` is self-adjoint in B's energy inner product, :math:`\|e_k\|_B \le \rho^k
\|e_0\|_B` with :math:`\rho` the largest :math:`|1 - \lambda|` over :math:`B v = \lambda M v`
(tests/solvers/hydraulics/test_vpn_limited_refinements.py). A limited solve whose last step
contracted by less than :data:`LIMITED_REFACTOR_CONTRACTION` factorises for the next solve (a
limited solve never takes the :data:`REFACTOR_AFTER` steps that age the factors otherwise).

The kept factors and solutions are state: :meth:`NewtonLU.state` gives the factorised matrix, its
scaling and the kept solutions as arrays, and :meth:`NewtonLU.restore` rebuilds the identical
factorisation, so that a restored network steps bit-identically.
"""

from __future__ import annotations

import numpy as np
from scipy import sparse
from scipy.linalg import lapack
from scipy.sparse.linalg import splu

from cosim.component import StepFailed
from solvers.hydraulics.vpn.ldlt_solve import _csr_residual, _ldlt_refine_step, from_superlu
from solvers.hydraulics.vpn.newton_pattern import NewtonPattern, csr_with_data
from solvers.hydraulics.vpn.pressure_factors import nested_dissection_order

#: refinement with the kept factors goes on to this relative residual (that of a fresh factorisation
#: on a well-conditioned network: the Newton matrix is then solved exactly and linear water converges
#: in one Newton iteration)
REFINE_RTOL = 1e-13
#: refinement steps at most before the kept factors are given up for the solve
MAX_REFINEMENTS = 12
#: a refined solve that took more steps than this factorises for the next one (module docstring)
REFACTOR_AFTER = 8
#: a fresh factorisation's solve is accepted up to this relative residual (module docstring)
FRESH_RTOL = 1e-3
#: the backward-stable floor, in ulps of ||B||_1 ||y|| + ||c||
FLOOR_ULPS = 64.0
#: a limited solve (module docstring, "Limited solves") whose last step contracted the residual by
#: less than this factorises for the next solve: the rate of an aged factorisation, as
#: :data:`REFACTOR_AFTER` steps to :data:`REFINE_RTOL` from the recycled start's ~1e-4
LIMITED_REFACTOR_CONTRACTION = 0.02
#: solutions of the recycled solves (a step's first Newton system) kept as the start's subspace
#: (module docstring, "Start"; measured on the coupled benchmark: 3 refinement steps from 6 or more
#: of them, 4-5 from 3, 4.6 on average from a zero start)
RECYCLED = 6
#: SuperLU pivots on the diagonal unless it is below this fraction of its column's largest entry: the
#: scaled Newton matrix is symmetric positive definite with a unit diagonal, which needs no pivoting,
#: and a row exchange would undo the symmetric order (SuperLU's default, 1, on the coupled
#: benchmark's network: fill 3.6e6 and 0.97 s to factorise, against 9.4e5 and 0.066 s)
PIVOT_THRESHOLD = 0.01


def _orthonormal_basis(vectors, scale):
    """``np.linalg.qr(np.stack(vectors, axis=1) / scale[:, None])[0]`` (C order) by LAPACK's dgeqrf and
    dorgqr, the routines numpy's reduced QR calls, on a matrix built in their (Fortran) order: 0.10
    against 0.20 ms for 6 vectors of 6,450 (the same Q to the last bit with this numpy and scipy).
    None when LAPACK reports an error."""
    H = np.empty((len(scale), len(vectors)), order="F")
    for k, v in enumerate(vectors):
        np.divide(v, scale, out=H[:, k])
    qr, tau, _, info = lapack.dgeqrf(H, overwrite_a=True)
    if info != 0:
        return None
    Q, _, info = lapack.dorgqr(qr, tau, overwrite_a=True)
    return np.ascontiguousarray(Q) if info == 0 else None


def _same(a, b) -> bool:
    """Whether two index arrays are equal (the same object, as a kept pattern's, at once)."""
    return a is b or np.array_equal(a, b)


class _Factors:
    """SuperLU of the scaled matrix ``B = D J D`` (``d`` the diagonal of D); ``solve(c)`` for B."""

    def __init__(self, scaled, d):
        self.matrix, self.scale = scaled, d
        csc = sparse.csc_matrix(scaled)
        options = {"SymmetricMode": True, "DiagPivotThresh": PIVOT_THRESHOLD}
        self.order = nested_dissection_order(csc)  # new-to-old; None without pymetis
        if self.order is None:
            self.lu = splu(csc, permc_spec="MMD_AT_PLUS_A", options=options)
        else:
            p = self.order
            self.lu = splu(csc[p][:, p].tocsc(), permc_spec="NATURAL", options=options)
        self.norm1 = float(abs(scaled).sum(axis=0).max())  # ||B||_1 (symmetric: also ||B||_inf)
        #: the factors' solve as L D L^T (:mod:`.ldlt_solve`), or None: SuperLU's own
        self._ldlt = from_superlu(self.lu)
        #: where :meth:`solve`'s right-hand side entries go before the factors' own permutation (new-to-old)
        self._order_map = np.arange(len(d), dtype=np.int64) if self.order is None else np.asarray(self.order, np.int64)

    def with_data(self, data):
        """The CSR matrix of the factorised one's pattern with ``data`` (of its length): a shallow copy of
        the factorised matrix with its data replaced (:func:`.newton_pattern.csr_with_data`)."""
        return csr_with_data(self.matrix, data)

    def refine_step(self, data, c, y, r):
        """``(correction, y_new, r_new)`` of one refinement step of ``B' y = c`` (B' the matrix of the
        factorised one's pattern with ``data``) from ``y`` with its residual ``r``: ``correction =
        solve(r)``, ``y_new = y + correction``, ``r_new = c - B' y_new``."""
        m = self.matrix
        correction, y_new, r_new = np.empty(len(c)), np.empty(len(c)), np.empty(len(c))
        if self._ldlt is None:
            correction[:] = self.solve(r)
            np.add(y, correction, out=y_new)
            _csr_residual(m.indptr, m.indices, data, c, y_new, r_new)
        else:
            l = self._ldlt
            _ldlt_refine_step(l._indptr, l._indices, l._data, l._diagonal, l._perm, self._order_map,
                              m.indptr, m.indices, data, c, y, r, correction, y_new, r_new)
        return correction, y_new, r_new

    def solve(self, c):
        solve = self.lu.solve if self._ldlt is None else self._ldlt.solve
        if self.order is None:
            return solve(c)
        x = np.empty(len(c))
        x[self.order] = solve(np.ascontiguousarray(c[self.order]))
        return x

    @property
    def fill(self) -> int:
        """Entries of the factors L + U."""
        return int(self.lu.L.nnz + self.lu.U.nnz)


class NewtonLU:
    """Solves the Newton systems ``J delta = R`` with one LU kept across iterations and steps (module
    docstring)."""

    def __init__(self):
        self._factors = None
        self._refactor = False  #: whether the next solve factorises (the kept factors have aged)
        self.factorizations = 0  #: LU factorisations made
        self.reuses = 0  #: solves by refinement with kept factors
        self.refinements = 0  #: refinement steps (triangular-solve pairs) made in those
        self.solves = 0  #: Newton systems solved
        #: the last RECYCLED solutions of the recycled solves (physical units, never changed in place)
        self._history = ()
        #: the contraction per refinement step seen at the last stop within a tolerance (0: none yet)
        self._contraction = 0.0
        #: whether the last solve stopped at its ``tolerance`` (its estimated error below it), not at
        #: the relative residual or the round-off floor
        self.within_tolerance = False
        #: whether the last solve stopped at its ``max_refinements`` (module docstring, "Limited solves")
        self.limited = False
        #: the last limited solve's estimated error per entry, ``q/(1-q)`` times its last correction at the
        #: contraction ``q`` of its last step (the units of delta; None when the last solve was not limited)
        self.limited_error = None
        #: the last limited solve's residual ``R - J delta`` [the units of R] (from its last refinement step, the
        #: residual of the scaled system over the kept scaling; None when the last solve was not limited)
        self.limited_residual = None

    def solve(self, J, R, pattern: NewtonPattern, tolerance=None, recycle: bool = False, max_refinements=None,
              limited_tolerance=np.inf):
        """``delta`` with ``J delta = R`` (J of ``pattern``, symmetric with a positive diagonal).
        With ``tolerance`` (the units of delta) the refinement also stops once the estimated error
        of delta, ``q/(1-q)`` times the last correction at the observed contraction ``q``, is below
        it (module docstring, "Stopping"); :attr:`within_tolerance` says whether it did.
        ``recycle``: the refinement starts from the Galerkin solution in the span of the last
        :data:`RECYCLED` recycled solves' solutions, and this one's joins them (module docstring,
        "Start": a step's first Newton system, whose solutions follow the mesh's smooth motion).
        ``max_refinements`` (with ``recycle``): a refinement from the recycled start stops after that many
        steps when each of them at least halved the residual and the estimated error is below
        ``limited_tolerance`` (the units of delta; else it goes on as without; module docstring, "Limited
        solves"); :attr:`limited` says whether it did.
        Raises :class:`StepFailed` when a fresh factorisation's solve leaves more than
        :data:`FRESH_RTOL`."""
        self.solves += 1
        self.within_tolerance = self.limited = False
        self.limited_error = self.limited_residual = None
        if self._history and len(self._history[0]) != len(R):
            self._history = ()  # a new network (remesh)
        delta = self._solve(J, R, pattern, tolerance, recycle, max_refinements, limited_tolerance)
        if recycle:
            self._history = (self._history + (delta,))[-RECYCLED:]
        return delta

    def _solve(self, J, R, pattern, tolerance, recycle, max_refinements=None, limited_tolerance=np.inf):
        f = self._factors
        same_pattern = f is not None and f.matrix.shape == J.shape and _same(f.matrix.indptr, J.indptr) \
            and _same(f.matrix.indices, J.indices)
        if same_pattern and not self._refactor:
            c = f.scale * R
            # the data of D J D on the factorised matrix's pattern, and whether it is that matrix itself
            B, factorised = pattern.scaled_data_equal(J, f.scale, f.matrix.data)
            if factorised:
                return f.scale * f.solve(c)
            start = self._start(f, B, c) if recycle else None
            # (limited only from the recycled start of a full span: from zero, or from the span of the first
            # few steps, a step leaves q of much more)
            limit = None
            if max_refinements is not None and start is not None and len(self._history) == RECYCLED:
                limit = (max_refinements, limited_tolerance / f.scale)
            y = self._refine(f, B, c, None if tolerance is None else tolerance / f.scale, start, limit)
            if y is not None:
                return f.scale * y
        return self._fresh(J, R, pattern)

    def _start(self, f, B, c):
        """``(y0, c - B y0)``: the Galerkin solution of ``B y = c`` (B the data on the pattern of the
        factors ``f``) in the span of the kept solutions (in the factors' scaling), the best start there
        in B's energy norm; None without any."""
        if not self._history:
            return None
        Q = _orthonormal_basis(self._history, f.scale)
        if Q is None:
            return None
        BQ = f.with_data(B) @ Q  # (scipy's csr_matvecs: faster than a compiled loop)
        w, V = np.linalg.eigh(Q.T @ BQ)  # B is symmetric positive definite: so is Q^T B Q
        keep = w > 1e-12 * w.max(initial=0.0)
        if not np.all(np.isfinite(w)) or not keep.any():
            return None
        a = V[:, keep] @ ((V[:, keep].T @ (Q.T @ c)) / w[keep])
        y0, r0 = Q @ a, c - BQ @ a
        if not (np.all(np.isfinite(y0)) and np.all(np.isfinite(r0))):
            return None
        return y0, r0

    def _refine(self, f, B, c, tolerance=None, start=None, limit=None):
        """Iterative refinement of ``B y = c`` with the kept factors (module docstring, "Stopping");
        None when it is given up. ``B``: the data of the matrix on the factors' pattern. ``tolerance``
        (per entry of y, the scaled units): stop as well once the estimated error of y is below it in
        every entry. ``start``: ``(y0, c - B y0)``. ``limit``: ``(steps, bound)``, stop after that many
        steps if each halved the residual and the estimated error is below the bound (per entry, the
        scaled units; module docstring, "Limited solves")."""
        norm_c = float(np.linalg.norm(c))
        if norm_c == 0.0:
            return np.zeros_like(c)
        y, r = (np.zeros_like(c), c) if start is None else start
        last, step_last = float(np.linalg.norm(r)), np.inf
        for count in range(1, MAX_REFINEMENTS + 1):
            correction, y_new, r_new = f.refine_step(B, c, y, r)
            self.refinements += 1
            norm_r = float(np.linalg.norm(r_new))
            floor = FLOOR_ULPS * np.finfo(float).eps * (f.norm1 * float(np.linalg.norm(y_new)) + norm_c)
            within = False
            if tolerance is not None and np.isfinite(norm_r):
                # the error of y_new is the sum of the corrections still to come, ~ q/(1-q) of this one
                # at the contraction q of the last two steps (in the tolerance's weighted max norm)
                # (q at least the last stop's: the first two corrections of a good start can
                # understate the contraction of the slower components left in its error)
                step = float(np.max(np.abs(correction) / tolerance))
                seen = step / step_last
                q = max(seen, self._contraction)
                within = count > 1 and q < 0.5 and step * q / (1.0 - q) <= 1.0
                step_last = step
            # (a solve at the relative residual or the floor is within the tolerance too when its
            # estimate says so: the Newton step may then end on it)
            if within or (np.isfinite(norm_r) and (norm_r <= REFINE_RTOL * norm_c or norm_r <= floor)):
                self.reuses += 1
                self._refactor = count > REFACTOR_AFTER
                self.within_tolerance = within
                if within:
                    self._contraction = seen
                return y_new
            if not (np.isfinite(norm_r) and norm_r <= 0.5 * last):
                return None  # diverging or stagnating above the floor
            if limit is not None and count >= limit[0]:
                # every step so far halved the residual: stop here if the error, estimated from this
                # step's contraction, is within the limited solve's bound; else go on to the tolerance
                # (the factors refreshed for the next solve when this step's contraction is an aged one's)
                q = max(norm_r / last, self._contraction)
                error = np.abs(correction) * (q / (1.0 - q))
                if np.all(error <= limit[1]):
                    self.reuses += 1
                    self._refactor = norm_r > LIMITED_REFACTOR_CONTRACTION * last
                    self.limited = True
                    self.limited_error = f.scale * error
                    self.limited_residual = r_new / f.scale  # c - B y = D (R - J D y)
                    return y_new
            y, r, last = y_new, r_new, norm_r
        return None

    def _fresh(self, J, R, pattern):
        with np.errstate(divide="ignore", invalid="ignore"):
            d = 1.0 / np.sqrt(J.diagonal())
        if not np.all(np.isfinite(d)):
            raise FloatingPointError("the Newton matrix has a non-positive or non-finite diagonal")
        B = pattern.scaled(J, d)
        self._factors = _Factors(B, d)
        self._refactor, self._contraction = False, 0.0
        self.factorizations += 1
        c = d * R
        y = self._factors.solve(c)
        norm_c = float(np.linalg.norm(c)) or 1.0
        residual = float(np.linalg.norm(c - B @ y)) / norm_c if np.all(np.isfinite(y)) else np.inf
        if residual <= FRESH_RTOL:
            return d * y
        raise StepFailed(f"hydraulics.vpn_implicit: the sparse LU solve left a relative residual of {residual:.3g} "
                         f"(at most {FRESH_RTOL:g} accepted); the Newton matrix is singular or badly scaled")

    # --- the kept factors as state

    def snapshot(self):
        """The kept factors and solutions (objects, never changed in place), for :meth:`rewind` after a
        refused step."""
        return self._factors, self._refactor, self._history, self._contraction

    def rewind(self, kept) -> None:
        """Back to the factors of :meth:`snapshot` (the counters keep counting)."""
        self._factors, self._refactor, self._history, self._contraction = kept

    def state(self):
        """The factorised matrix and its scaling as arrays (None when no factors are kept)."""
        f = self._factors
        if f is None:
            return None
        return {"data": f.matrix.data.copy(), "indices": f.matrix.indices.copy(), "indptr": f.matrix.indptr.copy(),
                "scale": f.scale.copy(), "refactor": bool(self._refactor),
                "history": np.array(self._history).reshape(len(self._history), len(f.scale)),
                "contraction": float(self._contraction)}

    def restore(self, state) -> None:
        """The factors of :meth:`state` (rebuilt: SuperLU is deterministic), or none for None."""
        if state is None:
            self._factors, self._refactor, self._history, self._contraction = None, False, (), 0.0
            return
        f = self._factors
        same = f is not None and all(np.array_equal(a, np.asarray(state[k])) for k, a in
                                     (("data", f.matrix.data), ("indices", f.matrix.indices), ("indptr", f.matrix.indptr),
                                      ("scale", f.scale)))
        if not same:
            n = len(state["scale"])
            matrix = sparse.csr_matrix((np.array(state["data"]), np.array(state["indices"]), np.array(state["indptr"])),
                                       shape=(n, n))
            self._factors = _Factors(matrix, np.array(state["scale"]))
        self._refactor = bool(state["refactor"])
        # (a former layout without them: no kept solutions, the start from zero)
        self._history = tuple(np.array(h, dtype=np.float64) for h in state.get("history", ()))
        self._contraction = float(state.get("contraction", 0.0))
