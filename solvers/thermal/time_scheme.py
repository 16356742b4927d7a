"""Time schemes of :math:`C \\, du/dt = s - K u` (C the heat capacities [J/K], K [W/K], s [W]; a
deferred correction such as TVD advection adds to s its value at the step's start).

**Theta schemes** (``explicit`` theta = 0, ``implicit`` backward Euler theta = 1, ``crank_nicolson``
theta = 1/2):

.. math:: (C/\\Delta t + \\theta K)\\, u^{n+1} = (C/\\Delta t - (1-\\theta) K)\\, u^n + s

**TR-BDF2** (Bank et al. 1985; Hosea & Shampine 1996), :math:`\\gamma = 2 - \\sqrt 2`: a trapezoidal
stage to :math:`t_n + \\gamma \\Delta t`, then BDF2 through :math:`u^n, u^*, u^{n+1}`:

.. math:: (2C/(\\gamma\\Delta t) + K)\\, u^* = (2C/(\\gamma\\Delta t) - K)\\, u^n + 2 s

.. math:: (2C/(\\gamma\\Delta t) + K)\\, u^{n+1} = 2C/(\\gamma\\Delta t)\\,(a u^* - b u^n) + s, \\quad
          a = \\frac{1}{\\gamma(2-\\gamma)},\\; b = \\frac{(1-\\gamma)^2}{\\gamma(2-\\gamma)}

Second order, L-stable (its amplification factor tends to 0 for stiff modes, where Crank–Nicolson's
tends to -1 and rings after a temperature step), both stages with the same matrix (one
factorisation or multigrid hierarchy per step size).

**Monotone correction** (:mod:`solvers.thermal.limited_correction`): given a limiter, the step
of the scheme with the corrected operator is combined by flux-corrected transport with a
backward-Euler step of the two-point operator (one more solve per step). When the corrected solve
fails its residual check, the two-point solution is taken (logged and counted in
``high_order_failures``).
"""

from __future__ import annotations

import logging

import numpy as np
import scipy.sparse as sp

from cosim.component import StepFailed
from solvers.thermal.linear_solvers import SparseSolver

log = logging.getLogger(__name__)

GAMMA = 2.0 - np.sqrt(2.0)
TR_BDF2_A = 1.0 / (GAMMA * (2.0 - GAMMA))
TR_BDF2_B = (1.0 - GAMMA) ** 2 / (GAMMA * (2.0 - GAMMA))
#: implicitness of each theta scheme
SCHEME_THETA = {"explicit": 0.0, "implicit": 1.0, "crank_nicolson": 0.5}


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


class TimeScheme:
    """Steps ``u``; ``set_system`` whenever C, K or s change (``limiter``: a
    :class:`~solvers.thermal.limited_correction.CorrectionLimiter`, or None for the linear scheme)."""

    def __init__(self, scheme: str, linear_solver: str = "auto", component: str = "thermal"):
        if scheme not in SCHEME_THETA and scheme != "tr_bdf2":
            raise ValueError(f"thermal.scheme = {scheme!r}: allowed: {', '.join([*SCHEME_THETA, 'tr_bdf2'])}")
        self.scheme = scheme
        self.theta = SCHEME_THETA.get(scheme, 1.0)
        self.solver = SparseSolver(linear_solver, component)
        self.low_solver = SparseSolver(linear_solver, component)
        self.component = component
        self.capacity = self.k_mat = self.source = self.limiter = None
        self._limit = None
        self.high_order_failures = 0  #: stages where the corrected solve failed and the two-point one was taken

    def set_system(self, capacity, k_mat, source, limiter=None, explicit=None, points=None) -> None:
        """``explicit(u) -> (source (M,), face_flux (F,))``: a deferred correction evaluated at the
        step's start (TVD advection), added to the source of the high-order step. ``points`` (N, 3):
        the unknowns' coordinates, for the ordering of sparse LU factors. The solvers keep their
        factors, and reuse them for the new matrices while these stay close (see
        :mod:`solvers.thermal.linear_solvers`)."""
        self.solver.set_points(points)
        self.low_solver.set_points(points)
        self.capacity = np.asarray(capacity, dtype=np.float64)
        self.k_mat = sp.csr_matrix(k_mat)
        self.base_source = np.asarray(source, dtype=np.float64)
        self.source = self.base_source
        self.explicit = explicit
        self._explicit_flux = None
        self.limiter = limiter
        self._low = None if limiter is None else limiter.low_order_matrix()
        self._limit = None
        self._lhs_cache = {}

    def explicit_limit(self) -> float:
        """Stability limit [s]: Gershgorin's for theta < 1/2 (of both operators with a limiter), inf otherwise."""
        if self.scheme == "tr_bdf2" or self.theta >= 0.5:
            return np.inf
        if self._limit is None:
            limit = gershgorin_explicit_limit(self.capacity, self.k_mat)
            if self._low is not None:
                limit = min(limit, gershgorin_explicit_limit(self.capacity, self._low[0]))
            self._limit = limit / (1.0 - 2.0 * self.theta)
        return self._limit

    def _lhs(self, which: str, diag_coefficient: float, k_coefficient: float):
        """``diag(C) * diag_coefficient + k_coefficient * K``, cached per step size."""
        key = (which, diag_coefficient, k_coefficient)
        if key not in self._lhs_cache:
            self._lhs_cache = {k: v for k, v in self._lhs_cache.items() if k[0] != which}
            k_mat = self.k_mat if which == "high" else self._low[0]
            lhs = (sp.diags(self.capacity * diag_coefficient) + k_coefficient * k_mat).tocsr()
            self._lhs_cache[key] = lhs
        return self._lhs_cache[key]

    def _solve(self, which, diag_coefficient, k_coefficient, rhs, guess):
        """Solve ``(diag_coefficient C + k_coefficient K) x = rhs`` with the ``which`` ("high"/"low") operator."""
        solver = self.solver if which == "high" else self.low_solver
        return solver.solve(self._lhs(which, diag_coefficient, k_coefficient), rhs, guess)

    # --- the step --------------------------------------------------------------------------

    def step(self, u, dt: float):
        """u^{n+1} from u^n; raises :class:`StepFailed` (u untouched) when a solve fails."""
        if self.explicit is not None:  # the deferred correction at u^n, constant over the step
            extra, self._explicit_flux = self.explicit(u)
            self.source = self.base_source + extra
        if self.limiter is None:
            x = self._high_order_step(u, dt)[0]
        else:
            x = self._limited_step(u, dt)
        if not np.all(np.isfinite(x)):
            bad = int(np.flatnonzero(~np.isfinite(x))[0])
            raise StepFailed(f"{self.component}: a non-finite temperature at unknown {bad} after a step of {dt:.6g} s")
        return x

    def _high_order_step(self, u, dt, guess=None):
        """(x, states): the scheme's step with the (corrected) operator and its ``[(w_k, v_k)]``,
        :math:`C (x - u)/\\Delta t = \\sum_k w_k f(v_k)`."""
        if self.scheme == "tr_bdf2":
            c2 = 2.0 / (GAMMA * dt)
            rhs_tr = self.capacity * c2 * u - self.k_mat @ u + 2.0 * self.source
            u_star = self._solve("high", c2, 1.0, rhs_tr, u if guess is None else 0.5 * (u + guess))
            rhs_bdf2 = self.capacity * c2 * (TR_BDF2_A * u_star - TR_BDF2_B * u) + self.source
            x = self._solve("high", c2, 1.0, rhs_bdf2, u_star)
            w = 0.5 * GAMMA * TR_BDF2_A
            return x, [(w, u), (w, u_star), (0.5 * GAMMA, x)]
        if self.theta == 0.0:
            return u + dt * (self.source - self.k_mat @ u) / self.capacity, [(1.0, u)]
        theta = self.theta
        rhs = self.capacity / dt * u + self.source
        if theta < 1.0:
            rhs = rhs - (1.0 - theta) * (self.k_mat @ u)
        x = self._solve("high", 1.0 / dt, theta, rhs, u if guess is None else guess)
        return x, ([(1.0, x)] if theta == 1.0 else [(1.0 - theta, u), (theta, x)])

    def _limited_step(self, u, dt):
        """The high-order step limited against the two-point backward-Euler (explicit: forward-Euler) step."""
        k_low, s_low = self._low
        if self.theta == 0.0 and self.scheme != "tr_bdf2":
            x_low = u + dt * (s_low - k_low @ u) / self.capacity
            low_states = [(1.0, u)]
        else:
            x_low = self._solve("low", 1.0 / dt, 1.0, self.capacity / dt * u + s_low, u)
            low_states = [(1.0, x_low)]
        try:
            x_high, high_states = self._high_order_step(u, dt, guess=x_low)  # x_low: a close first guess
        except StepFailed as err:
            self.high_order_failures += 1
            log.warning("%s; the two-point solution is taken for this step", err)
            return x_low
        return self.limiter.combine(x_high, x_low, dt / self.capacity, high_states, low_states, u, self._explicit_flux)

    def solver_state(self) -> dict:
        """The kept factors of both solvers as data (see :meth:`SparseSolver.reference_state`)."""
        return {"high": self.solver.reference_state(), "low": self.low_solver.reference_state()}

    def restore_solver_state(self, state) -> None:
        if state is not None:
            self.solver.restore_reference(state["high"])
            self.low_solver.restore_reference(state["low"])

    @property
    def factorizations(self) -> int:
        return self.solver.factorizations + self.low_solver.factorizations

    @property
    def iterations(self) -> int:
        return self.solver.iterations + self.low_solver.iterations
