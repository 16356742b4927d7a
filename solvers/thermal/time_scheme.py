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

**The conservative form** when the heat capacities change over the step (the pore water's, with the
masses the pore network moved): with :math:`C^n` the capacities the temperatures :math:`u^n` are
at and :math:`C^{n+1}` the system's, every scheme above is taken for the energy :math:`E = C u`,

.. math:: (C^{n+1} u^{n+1} - C^n u^n)/\\Delta t = s - K' \\big((1-\\theta) u^n + \\theta u^{n+1}\\big),
          \\qquad K' = K - \\mathrm{diag}(d)

(TR-BDF2: the stage's energy :math:`C^* u^*` with :math:`C^* = C^n + \\gamma (C^{n+1} - C^n)`, then
:math:`C^{n+1} u^{n+1} - a C^* u^* + b C^n u^n = \\tfrac{\\gamma}{2}\\Delta t\\,(s - K' u^{n+1})`). Here
d (:meth:`set_inflow`, :func:`solvers.thermal.properties.capacity_inflow`) is the net inflow of heat
capacity by the upwind mass fluxes, which turns the temperature form of upwind advection,
:math:`\\sum_{in} |\\dot m| c_{p,u}(T_u - T_i)`, into the flux form
:math:`\\sum_{in} |\\dot m| c_{p,u} T_u - \\sum_{out} |\\dot m| c_{p,i} T_i`, whose interior terms cancel
in pairs. Hence :math:`\\mathbf 1^T K' v` holds only the boundary terms (conduction through the faces,
the enthalpy entering and leaving), and summed over the cells

.. math:: \\sum_i C^{n+1}_i u^{n+1}_i - \\sum_i C^n_i u^n_i = \\Delta t \\sum_k w_k\\, \\mathbf 1^T (s - K' v_k)

exactly (to the solve's round-off) for every scheme (the states :math:`(w_k, v_k)`: backward Euler
:math:`(1, u^{n+1})`, Crank-Nicolson :math:`(\\tfrac12, u^n), (\\tfrac12, u^{n+1})`, TR-BDF2
:math:`(\\tfrac{a\\gamma}{2}, u^n), (\\tfrac{a\\gamma}{2}, u^*), (\\tfrac{\\gamma}{2}, u^{n+1})`, using
a - b = 1): the energy is conserved whatever the masses do. When the capacities change by the
fluxes' net inflow, :math:`C^{n+1} - C^n = \\Delta t\\, d` (the network's mass balance per pore), a
uniform temperature also stays uniform: backward Euler gives
:math:`(C^{n+1} - \\Delta t\\, d)\\, T = C^n T`; the trapezoidal stage
:math:`C^* - C^n = \\gamma\\Delta t\\, d` and the BDF2 stage
:math:`C^{n+1} - a C^* + b C^n = (1 - a\\gamma)(C^{n+1} - C^n) = \\tfrac{\\gamma}{2}\\Delta t\\, d` alike.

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
from solvers.thermal.explicit_limit import ExplicitLimitMixin, gershgorin_explicit_limit  # noqa: F401 (re-exported)
from solvers.thermal.kept_pattern import KeptPattern, sum_in_places
from solvers.thermal.linear_solvers import SparseSolver

log = logging.getLogger(__name__)

GAMMA = 2.0 - np.sqrt(2.0)
TR_BDF2_A = 1.0 / (GAMMA * (2.0 - GAMMA))
TR_BDF2_B = (1.0 - GAMMA) ** 2 / (GAMMA * (2.0 - GAMMA))
#: implicitness of each theta scheme
SCHEME_THETA = {"explicit": 0.0, "implicit": 1.0, "crank_nicolson": 0.5}


class TimeScheme(ExplicitLimitMixin):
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
        self.capacity = self.source = self.limiter = None
        self._k_mat = self._base_k_value = self._base_low_value = self._low_value = self._k_sum = None
        self._limits = {}  #: Gershgorin's limit with the inflow (True) and without (False), made when first needed
        self._rows = {}  #: the absolute row sums of each operator (Gershgorin's limit), made when first needed
        self._products = {}  #: each operator's matrix for products (its exact zeros kept), made when first needed
        self.high_order_failures = 0  #: stages where the corrected solve failed and the two-point one was taken
        #: the last step: ``start`` u^n, ``start_capacity`` C^n, ``states`` [(w_k, v_k)] of the ``operator``
        #: ("high": the scheme's, "low": the two-point one; :meth:`step_operator`) whose face fluxes (``corrected``:
        #: with the non-orthogonal correction, else two-point) are the step's boundary heat, and ``limited_out``
        #: (conduction, advection) [W]: the heat flux-corrected transport took out through the boundary beyond
        #: the low-order step's (None: no such term), so that
        #: :math:`\sum C^{n+1} x - \sum C^n u^n = \Delta t\,(\sum_k w_k \mathbf 1^T (s - K' v_k) - \mathrm{limited})`
        self.last_step = None
        self._history = None  #: (u^n, x_low, x_high, dt) of the last limited step (first guesses of the next)

    def set_system(self, capacity, k_mat, source, limiter=None, explicit=None, points=None) -> None:
        """``explicit(u) -> (source (M,), face_flux (F,))``: a deferred correction evaluated at the
        step's start (TVD advection), added to the source of the high-order step. ``points`` (N, 3):
        the unknowns' coordinates, for the ordering of sparse LU factors (or a callable giving them, called
        when a factorisation first needs them). The solvers keep their
        factors, and reuse them for the new matrices while these stay close (see
        :mod:`solvers.thermal.linear_solvers`). A new system has no capacity inflow (:meth:`set_inflow`).
        ``k_mat`` may be given as a pair of matrices whose sum it is (the conduction operator kept through
        moves and the step's advection matrix): summed into the kept pattern of their union (the values
        and pattern of scipy's sum, :class:`KeptPattern`), whose pattern, unlike that of scipy's sum, does
        not change with the directions of the fluxes (scipy drops the explicit zeros of the advection
        matrix's fixed pattern, where a channel's other direction would be)."""
        self.solver.set_points(points)
        self.low_solver.set_points(points)
        self.capacity = np.asarray(capacity, dtype=np.float64)
        if isinstance(k_mat, tuple):
            self._k_sum, self._base_k_value = (sp.csr_matrix(k_mat[0]), sp.csr_matrix(k_mat[1])), None
        else:
            self._k_sum, self._base_k_value = None, sp.csr_matrix(k_mat)
        self._k_mat = None
        self.base_source = np.asarray(source, dtype=np.float64)
        self.source = self.base_source
        self.explicit = explicit
        self._explicit_flux = None
        self.limiter = self._base_limiter = limiter
        self._base_low_value = self._low_value = None  # the low-order operator, made when first needed
        self._inflow = None
        self._limits, self._rows, self._products = {}, {}, {}
        self._lhs_cache = {}
        # the kept patterns of this system's matrices (:meth:`_pattern`), made when first used; those of
        # the last systems are taken again while their matrices keep their patterns (a kept operator)
        self._old_patterns = {**getattr(self, "_old_patterns", {}), **getattr(self, "_patterns", {})}
        self._patterns = {}
        self._current = {"high": "k", "low": "low"}  # the pattern of each operator (and its values, below)
        self._values = {"high": None, "low": None}  # None: the pattern's base values

    @property
    def _base_k(self):
        """The system's K (a sum given as a pair: in the kept pattern of the pair's union)."""
        if self._base_k_value is None:
            k = self._pattern("k")
            self._base_k_value = k.matrix(k.values)
        return self._base_k_value

    @property
    def k_mat(self):
        """The step's operator: K, or :math:`K - \\mathrm{diag}(d)` with a capacity inflow (made when first read)."""
        if self._k_mat is None:
            values = self._values["high"]
            self._k_mat = self._base_k if values is None else self._pattern(self._current["high"]).matrix(values)
        return self._k_mat

    @property
    def _base_low(self):
        """K, s of the limiter's low-order operator (:meth:`CorrectionLimiter.low_order_matrix`) or None."""
        if self._base_low_value is None and self._base_limiter is not None:
            self._base_low_value = self._base_limiter.low_order_matrix()
        return self._base_low_value

    @property
    def _low(self):
        """K, s of the low-order step: the limiter's, or with a capacity inflow its sum in a kept pattern."""
        low = self._low_value
        if low is None:
            return self._base_low
        if isinstance(low[0], KeptPattern):
            self._low_value = low = (low[0].matrix(low[1]), low[2])
        return low

    def _pattern(self, key: str) -> KeptPattern:
        """The kept pattern of K ("k"), of the upwind advection matrix ("advection"), of the two-point
        operator with advection ("low"), and of that operator as a sum of the two-point one and the
        advection ("low_sum", with the places of each part: ``plain_places``, ``advection_places``); K
        given as a pair ("k" then a sum as "low_sum", of the pair's parts, the second one "k_second"), and
        its values those of the sum."""
        if key not in self._patterns:
            old = self._old_patterns.get(key)
            if key == "k" and self._k_sum is not None:
                limiter = self._base_limiter  # the pair's second part, the limiter's advection matrix as a rule
                same = limiter is not None and limiter.advection is not None and limiter.advection[0] is self._k_sum[1]
                pattern = self._sum_pattern(old, self._k_sum[0], "advection" if same else "k_second")
                pattern.values = sum_in_places(len(pattern.indices), pattern.plain_places, pattern.plain_values,
                                               pattern.advection_places, pattern.advection.values)
            elif key in ("k", "low", "advection", "k_second"):
                source = {"k": lambda: self._base_k, "low": lambda: self._base_low[0],
                          "advection": lambda: self._base_limiter.advection[0], "k_second": lambda: self._k_sum[1]}[key]()
                pattern = old if old is not None and old.refill(source) else KeptPattern(source)
            else:
                pattern = self._sum_pattern(old, self._base_limiter.parts.plain[0], "advection")
            self._patterns[key] = pattern
        return self._patterns[key]

    def _sum_pattern(self, old, plain_source, second_key: str) -> KeptPattern:
        """The kept pattern of ``plain_source`` plus the matrix of the kept pattern ``second_key`` (their
        union, with the places of each: ``plain_places``, ``advection_places``, and ``plain_values``);
        ``old``, a last system's, taken again while both parts keep their patterns."""
        advection = self._pattern(second_key)
        if old is not None and getattr(old, "advection", None) is advection and old.plain.refill(plain_source):
            pattern = old
        else:
            plain = KeptPattern(plain_source)
            pattern = plain.union(advection)
            pattern.plain, pattern.advection = plain, advection
            pattern.plain_places, pattern.advection_places = plain.places_in(pattern), advection.places_in(pattern)
        pattern.plain_values = pattern.plain.values
        return pattern

    def set_inflow(self, inflow) -> None:
        """The conservative form of the fluid's energy equation (module docstring): ``inflow`` (M,)
        [W/K] the net heat-capacity inflow d of the upwind mass fluxes
        (:func:`solvers.thermal.properties.capacity_inflow`), so that the step's operator is
        :math:`K - \\mathrm{diag}(d)` (high and low order alike; None: the operator as given).
        Kept until the next :meth:`set_system`; setting the same array again costs nothing."""
        if inflow is self._inflow:
            return
        self._inflow = inflow
        self._k_mat = self._low_value = None
        self.limiter = self._base_limiter
        self._current, self._values = {"high": "k", "low": "low"}, {"high": None, "low": None}
        if inflow is not None:
            # K - diag(d), A - diag(d) and the two-point operator plus A - diag(d), filled into kept
            # patterns (:class:`KeptPattern`: the values of scipy's sums, bit for bit)
            d = np.asarray(inflow, dtype=np.float64)
            k = self._pattern("k")
            self._values["high"] = k.add_diagonal(d, sign=-1.0)  # its matrix made when read (:attr:`k_mat`)
            if self._base_limiter is not None:  # the low-order step and the limiter's advection share it
                n = len(self.capacity)
                if self._base_limiter.advection is not None:
                    a = self._pattern("advection")
                    a_values, s_adv = a.add_diagonal(d, sign=-1.0), self._base_limiter.advection[1]
                else:  # no advection matrix: -diag(d)
                    if "advection" not in self._patterns:
                        zero, old = sp.csr_matrix((n, n)), self._old_patterns.get("advection")
                        self._patterns["advection"] = old if old is not None and old.refill(zero) else KeptPattern(zero)
                    a = self._patterns["advection"]
                    a_values, s_adv = a.add_diagonal(d, sign=-1.0), np.zeros(n)
                self.limiter = self._base_limiter.with_advection((a.matrix(a_values, zeros=True), s_adv))  # multiplied only
                low = self._pattern("low_sum")
                values = sum_in_places(len(low.indices), low.plain_places, low.plain_values, low.advection_places, a_values)
                self._current["low"], self._values["low"] = "low_sum", values
                self._low_value = (low, values, self._base_limiter.parts.plain[1] + s_adv)  # the matrix when read
        self._limits = {k: v for k, v in self._limits.items() if k is False}
        self._rows = {k: v for k, v in self._rows.items() if not k[1]}  # those without the inflow hold
        self._products = {}
        self._lhs_cache = {}

    def _lhs(self, which: str, diag_coefficient: float, k_coefficient: float, capacity=None):
        """``diag(C) * diag_coefficient + k_coefficient * K``, cached per step size (``capacity``: another
        C than the system's, not cached)."""
        key = (which, diag_coefficient, k_coefficient)
        if capacity is not None:
            return self._diagonal_sum(which, capacity * diag_coefficient, k_coefficient)
        if key not in self._lhs_cache:
            self._lhs_cache = {k: v for k, v in self._lhs_cache.items() if k[0] != which}
            self._lhs_cache[key] = self._diagonal_sum(which, self.capacity * diag_coefficient, k_coefficient)
        return self._lhs_cache[key]

    def _diagonal_sum(self, which: str, diagonal, k_coefficient: float):
        """``diag(diagonal) + k_coefficient * K`` (K the ``which`` operator) in K's kept pattern (the
        values of scipy's sum, :class:`KeptPattern`; its exact zeros kept as stored entries: the matrix is
        only solved with)."""
        pattern = self._pattern(self._current[which])
        values = self._values[which]
        return pattern.matrix(pattern.add_diagonal(diagonal, values, scale=k_coefficient), zeros=True)

    def _solve(self, which, diag_coefficient, k_coefficient, rhs, guess, capacity=None):
        """Solve ``(diag_coefficient C + k_coefficient K) x = rhs`` with the ``which`` ("high"/"low") operator."""
        solver = self.solver if which == "high" else self.low_solver
        return solver.solve(self._lhs(which, diag_coefficient, k_coefficient, capacity), rhs, guess)

    # --- the step --------------------------------------------------------------------------

    def step(self, u, dt: float, start_capacity=None):
        """u^{n+1} from u^n; raises :class:`StepFailed` (u untouched) when a solve fails.

        ``start_capacity`` (M,) [J/K]: the heat capacities :math:`C^n` that ``u`` is at when they differ
        from the system's :math:`C^{n+1}` (the conservative form, module docstring); None: the same.
        After the step, :attr:`last_step` says how its heat through the boundary can be booked."""
        c0 = self.capacity if start_capacity is None else np.asarray(start_capacity, dtype=np.float64)
        if self.explicit is not None:  # the deferred correction at u^n, constant over the step
            extra, self._explicit_flux = self.explicit(u)
            self.source = self.base_source + extra
        if self.limiter is None:
            x, states = self._high_order_step(u, dt, c0)
            self.last_step = {"start": u, "start_capacity": c0, "states": states, "corrected": True, "operator": "high",
                              "limited_out": None}
        else:
            x = self._limited_step(u, dt, c0)
        if not np.all(np.isfinite(x)):
            bad = int(np.flatnonzero(~np.isfinite(x))[0])
            raise StepFailed(f"{self.component}: a non-finite temperature at unknown {bad} after a step of {dt:.6g} s")
        return x

    def _high_order_step(self, u, dt, c0, guess=None):
        """(x, states): the scheme's step with the (corrected) operator and its ``[(w_k, v_k)]``,
        :math:`(C^{n+1} x - C^n u)/\\Delta t = \\sum_k w_k f(v_k)` (``c0`` = :math:`C^n`)."""
        cap = self.capacity
        if self.scheme == "tr_bdf2":
            c2 = 2.0 / (GAMMA * dt)
            same = c0 is cap or np.array_equal(c0, cap)
            c_star = cap if same else c0 + GAMMA * (cap - c0)  # the capacity at t_n + gamma dt
            rhs_tr = c0 * c2 * u - self._product("high") @ u + 2.0 * self.source
            u_star = self._solve("high", c2, 1.0, rhs_tr, u if guess is None else 0.5 * (u + guess),
                                 None if same else c_star)
            rhs_bdf2 = c2 * (TR_BDF2_A * c_star * u_star - TR_BDF2_B * c0 * u) + self.source
            x = self._solve("high", c2, 1.0, rhs_bdf2, u_star)
            w = 0.5 * GAMMA * TR_BDF2_A
            return x, [(w, u), (w, u_star), (0.5 * GAMMA, x)]
        if self.theta == 0.0:
            return (c0 * u + dt * (self.source - self._product("high") @ u)) / cap, [(1.0, u)]
        theta = self.theta
        rhs = c0 / dt * u + self.source
        if theta < 1.0:
            rhs = rhs - (1.0 - theta) * (self._product("high") @ u)
        x = self._solve("high", 1.0 / dt, theta, rhs, u if guess is None else guess)
        return x, ([(1.0, x)] if theta == 1.0 else [(1.0 - theta, u), (theta, x)])

    def _limited_step(self, u, dt, c0):
        """The high-order step limited against the two-point backward-Euler (explicit: forward-Euler) step."""
        low = self._low_value  # its source (the matrix only for the explicit step: made when read)
        s_low = low[2] if low is not None and isinstance(low[0], KeptPattern) else self._low[1]
        guess_low, guess_high = self._guesses(u, dt)
        if self.theta == 0.0 and self.scheme != "tr_bdf2":
            x_low = (c0 * u + dt * (s_low - self._product("low") @ u)) / self.capacity
            low_states = [(1.0, u)]
        else:
            x_low = self._solve("low", 1.0 / dt, 1.0, c0 / dt * u + s_low, guess_low)
            low_states = [(1.0, x_low)]
        try:
            x_high, high_states = self._high_order_step(u, dt, c0, guess=x_low + guess_high)
            self._history = (u.copy(), x_low, x_high, float(dt))
        except StepFailed as err:
            self.high_order_failures += 1
            log.warning("%s; the two-point solution is taken for this step", err)
            self.last_step = {"start": u, "start_capacity": c0, "states": low_states, "corrected": False,
                              "operator": "low", "limited_out": None}
            return x_low
        limiter = self.limiter
        failures = limiter.repair_failures
        x = limiter.combine(x_high, x_low, dt / self.capacity, high_states, low_states, u, self._explicit_flux)
        # the repair moves heat through interior faces only: the boundary faces carry the high-order step's
        # flux; flux-corrected transport's x is the low-order step plus its limited face fluxes, so its boundary
        # heat is the low-order step's plus what those take out through the one-sided faces
        if limiter.method == "repair" and limiter.repair_failures == failures:
            self.last_step = {"start": u, "start_capacity": c0, "states": high_states, "corrected": True,
                              "operator": "high", "limited_out": None}
        else:
            self.last_step = {"start": u, "start_capacity": c0, "states": low_states, "corrected": False,
                              "operator": "low", "limited_out": limiter.boundary_out}
        return x

    def step_operator(self, which: str):
        """(K', s) of the last step's ``operator`` (:attr:`last_step`): "high" the scheme's (with a deferred
        correction's source), "low" the limiter's two-point one (both with the capacity inflow)."""
        return (self.k_mat, self.source) if which == "high" else self._low

    def _guesses(self, u, dt):
        """First guesses of the limited step's two solves: the low-order solution as u plus the last
        step's low-order increment (scaled to dt), the high-order one as the low-order solution plus the
        last step's difference between the two. The solves refine them to their tolerance, so the guess
        changes the result at round-off only, and the number of refinement steps with kept factors
        (each a pair of triangular solves): measured 3.9 and 3.1 per solve from x_low and u on the §3 bar."""
        h = self._history
        if h is None or h[0].shape != u.shape:
            return u, 0.0
        u_prev, low_prev, high_prev, dt_prev = h
        return u + (dt / dt_prev) * (low_prev - u_prev), high_prev - low_prev

    def solver_state(self) -> dict:
        """The kept factors of both solvers as data (see :meth:`SparseSolver.reference_state`) and the
        last step's solutions (the first guesses of the next, :meth:`_guesses`)."""
        h = self._history
        return {"high": self.solver.reference_state(), "low": self.low_solver.reference_state(),
                "history": None if h is None else {"u": h[0].copy(), "low": h[1].copy(), "high": h[2].copy(), "dt": h[3]}}

    def restore_solver_state(self, state) -> None:
        if state is not None:
            self.solver.restore_reference(state["high"])
            self.low_solver.restore_reference(state["low"])
            h = state.get("history")
            self._history = None if h is None else (np.array(h["u"]), np.array(h["low"]), np.array(h["high"]), float(h["dt"]))

    @property
    def factorizations(self) -> int:
        return self.solver.factorizations + self.low_solver.factorizations

    @property
    def iterations(self) -> int:
        return self.solver.iterations + self.low_solver.iterations
