r"""Single-phase implicit VPN (``hydraulics.vpn_implicit``): backward Euler on the pore pressures.

For each pore i, with the mass conductances :math:`g_f = \rho_{up} k_f` of the channels (cubic
law, upwind density and viscosity of the state at the start of the step, so that the fluxes are
linear in the new pressures) and :math:`g_b` of the pressure-held boundary faces,

.. math::

    R_i(P) = V_i^{n+1} \rho(P_i, T_i) - m_i^n
           + \Delta t \Big[\sum_f g_f (P_i - P_j) + \sum_b g_b (P_i - P_b) - \dot m_{in,i}\Big] = 0 .

Newton on the equation of state: the Jacobian is :math:`J = \mathrm{diag}(V^{n+1}/\partial_\rho P)
+ \Delta t\, \mathcal{L}(g)` with :math:`\mathcal{L}` the weighted graph Laplacian. ``J`` is
assembled at the start of the step's iterate (on the channel set's fixed pattern, one ``bincount``)
and kept as the Newton matrix over the step's iterations (the residual is always exact, so a kept
``J`` only slows convergence; it is assembled again at the iterate when an iteration fails to halve
the residual). Its linear solves (:mod:`.newton_lu`): one sparse LU (symmetric minimum-degree
order, diagonal pivots), kept across iterations and steps with its Jacobi scaling; a later Newton matrix
(a new step's, or a moved mesh's) is solved by iterative refinement with the kept factors in their
scaling, to a relative residual of 1e-13 or the round-off floor of a backward-stable solve, and
refactorised when that does not converge or took more than 8 refinements. Newton
stops when the mass residual is below ``newton_tolerance`` of the pore's mass (or, if larger, the
round-off of its flux sum, 100 ulps of :math:`\Delta t \sum_f |M_f|`; the residual is summed from
the fluxes, differences first), or the pressure update below ``newton_tolerance`` of the largest
pressure. After convergence each pore gets the mass the EOS gives at its new pressure, and in
each connected part of the network the difference between their total and the conservative total
:math:`\sum_i m_i^n - \Delta t \sum_b M_b` (only the boundary fluxes of the part change it; the
difference is the summed Newton residual, within the tolerance) is shared out as one uniform
pressure change of the part. The mass of every part, and so the total, is conserved exactly (a
sealed part keeps its mass); a single pore's mass change differs from its flux divergence by its
Newton residual. (Updating each pore's mass by its fluxes instead would be conservative pore
by pore, but when ``dt`` exceeds a pore's relaxation time :math:`V/(g\,\partial_\rho P)` by many
orders, as in a liquid network stepped in seconds, it turns the round-off of the flux sums into
pressure errors of that many orders.)

Linear liquid. With the linear liquid's density (linear in P) the residual at the step's fixed
conductances is affine in the pressures and the Newton matrix is its exact Jacobian, so one
Newton update solves the step: its refined linear solve (:mod:`.newton_lu`) stops as soon as its
estimated error is below the Newton's pressure tolerance (``newton_tolerance`` of the largest
pressure) in every pore, and the step is converged when that update is taken whole (the next
update would be below the tolerance, the Newton's own stop) and the uniform pressure change that
the per-part mass correction below would make of the summed residual is below it as well (else
Newton goes on: with a step far beyond the pores' relaxation times, as the advection bar's 1 s,
the boundary fluxes turn a pressure error within the tolerance into a large summed residual).
At the DEM's step on the coupled benchmark's network (an update of up to 2 MPa, a refinement
contraction of 2e-4 to 6e-3 per triangular-solve pair) that is 4.45 pairs per step instead of the
5.5 to a relative residual of 1e-13; with the step's first system started from the span of the
last steps' updates (:mod:`.newton_lu`, "Start") 3 pairs.

Limited solves (``hydraulics.max_refinements = k``, linear liquid only; off by default). At steps far
below the pores' relaxation times (the DEM's step) the step's solve from the recycled start stops after
k refinement steps if its estimated error is below :data:`LIMITED_ERROR` of the pressure scale
(:mod:`.newton_lu`, "Limited solves"; else it refines on to the tolerance), and that update, taken
whole, ends the step. It is then moved by one uniform pressure per connected part so that each part's
summed residual vanishes (:meth:`ImplicitPoreNetwork._part_correction`, the Galerkin correction on
the parts' indicator vectors: their summed residual is otherwise the limited solve's error times up
to dt over the relaxation time of the pores at the held faces, measured 1e5 Pa from a 300 Pa error);
the commit below is unchanged, so the masses are conservative per part exactly as without, and the
pressures are those the EOS gives the committed masses (the uniform share of the round-off left).
A limited update that the line search halves, or whose part shift at the corrected pressures stays
above the solve's estimated error, goes on as without the limit (Newton's own stops). That part shift is
of the residual evaluated there in flux form; the correction itself is taken from the limited solve's own
residual :math:`R - J\delta` (:mod:`.implicit_limited`), so a limited step evaluates two residuals, at its start
and at the corrected pressures (not also at :math:`P - \delta` before the correction): with no
check of the corrected update, or with only the correction's size checked against the estimated error
(a part's shift is a weighted mean of its error), the advection bar's 1 s steps (far beyond its pores'
relaxation times, cond ~1e13) took limited updates whose error the estimate missed: its run failed at
t = 14 s, and its flow ran backwards. Error and cost: docs/speed-accuracy.md.

Admissible pressures (the Newton's domain). A sealed liquid pore cooled at fixed mass and volume
keeps its density, so its pressure follows :math:`(\partial P/\partial T)_\rho` and may go far
negative (PR water: 5.5 MPa/K). Negative pressure is physics, not a failure: a liquid is
mechanically stable, :math:`(\partial P/\partial \rho)_T > 0`, down to its *liquid spinodal*, where
:math:`(\partial P/\partial\rho)_T = 0` on the liquid branch; beyond it no homogeneous liquid exists
(and the Jacobian's diagonal :math:`V/\partial_\rho P` changes sign). So a pressure vector is
admissible when every pore's density :math:`\rho(P_i, T_i)` on the liquid root is finite and
positive with :math:`\partial_\rho P > 0` there (:meth:`ImplicitPoreNetwork.admissible`); a gas
needs P > 0. For Peng-Robinson + Péneloux water the liquid spinodal lies at -467, -415, -346 and
-248 MPa at 273, 293, 323 and 373 K (:math:`\partial_\rho P = 0` at 829, 810, 779, 727 kg/m^3);
the linear model has none (admissible while rho > 0); CoolProp's IAPWS-95 returns no state under
tension, so with it a pore in tension fails the step. Where a scene needs cavitation (real water
boils at its saturation pressure long before the spinodal), that is phase change, not this solver.

Each Newton update is a line search on that domain: halved until every pore is admissible and the
scaled residual falls; a stale matrix is then refactorised at the iterate; if even the exact
Jacobian's update cannot be made admissible and descending, or Newton does not converge in
``max_newton_iterations``, the step raises :class:`cosim.component.StepFailed` and no state has
changed (an adaptive coupler halves the step). The Newton matrix is symmetrically Jacobi-scaled
(unit diagonal) before its LU, so that pivots compare pores of any size and stiffness alike.

The scheme is unconditionally stable: ``max_dt()`` is ``inf`` and the accuracy is set by the step
the coupler takes.

:meth:`ImplicitPoreNetwork.solve_steady` goes straight to the steady state (the limit dt → ∞):
:math:`\mathcal{L}(g) P = \sum_b g_b P_b + \dot m_{in}` with the upwind conductances
re-evaluated at each iterate (Picard) until the pressure stops changing; this is how
:func:`.permeability.effective_permeability` measures a network's permeability, as OpenPNM's
Stokes flow does.
"""

from __future__ import annotations

import numpy as np

from cosim.component import StepFailed

from .channel_flow import cubic_law_conductance, upwind_conductance
from .component import VirtualPoreNetwork
from .implicit_limited import LimitedStep
from .implicit_passes import conservative_masses, narrow_ends
from .implicit_steady import steady_state
from .implicit_system import StepSystem, _laplacian_diagonal
from .newton_lu import NewtonLU
from .newton_pattern import NewtonPattern
from .state import _STATE, _SUMS, PoreState
from .step_bounds import check_step_change, part_scale

#: a step solve limited by ``hydraulics.max_refinements`` stops at its k-th refinement step only if its
#: estimated error is below this fraction of the pressure scale in every pore (else it refines on to the
#: Newton tolerance): without it, on the coupled benchmark's network at one refinement step, each step's
#: error (rough, outside the recycled span) fed the next step's start and grew by 10-100 per step
#: (0.13 Pa to 2.5e8 Pa in six steps, then StepFailed); 1e-6 of ~0.35 MPa is ~0.35 Pa a step
LIMITED_ERROR = 1e-6


class ImplicitPoreNetwork(LimitedStep, VirtualPoreNetwork):
    """Backward-Euler single-phase VPN; construction as :class:`.component.VirtualPoreNetwork`."""

    def __init__(self, options, liquid, gas, phases: str, read_temperature: bool = False, n_particles: int | None = None,
                 reference=None):
        if phases not in ("liquid", "gas"):
            raise ValueError(f"hydraulics.vpn_implicit is single phase; phases = {phases!r}")
        super().__init__(options, liquid, gas, phases, read_temperature, n_particles, reference)
        if self.options.max_refinements is not None and not self._affine:
            raise ValueError(f"hydraulics.max_refinements = {self.options.max_refinements}: allowed with the linear "
                             f"liquid only (its step is one linear solve), not {phases} "
                             f"{getattr(self._model, 'name', type(self._model).__name__)!r}; remove it")
        self._solver = NewtonLU()  #: the kept factors of the Newton matrix (.newton_lu)
        self._pattern = None  #: the Newton matrix's pattern (.newton_pattern.NewtonPattern) of the channel set
        self.newton_iterations = 0
        self.boundary_outflow = 0.0  #: mass that has left through the boundary faces since the start [kg]

    _narrow_ends = narrow_ends  #: the channels' ends as int32 (.implicit_passes)

    @property
    def _model(self):
        return self.liquid if self.phases == "liquid" else self.gas

    def _mass(self):
        return self.liquid_mass if self.phases == "liquid" else self.gas_mass

    def _density(self):
        return self.liquid_density if self.phases == "liquid" else self.gas_density

    def max_dt(self) -> float:
        return np.inf

    @property
    def _affine(self) -> bool:
        """Whether the density is linear in the pressure (the linear liquid), so that the step's
        residual, at its fixed conductances, is affine in the pressures."""
        return getattr(self._model, "name", None) == "linear"

    def _conductances(self, directions=None):
        """Mass conductances of channels and held faces [kg/(Pa s)], upwind from the current state
        (or with the upwind ``directions = (up, out)`` given: channel i upwind, held face's pore upwind)."""
        P, T, rho = self.pressure, self.temperature, self._density()
        mu = self._model.dynamic_viscosity(P, T)
        i, j, hb = self._i, self._j, self._held_vp
        if directions is None:
            f64 = lambda x: np.ascontiguousarray(np.broadcast_to(x, P.shape), dtype=np.float64)  # noqa: E731
            g = upwind_conductance(i, j, self._h, self._b, self._L, f64(P), f64(rho), f64(mu))
        else:
            g = np.where(directions[0], rho[i] * cubic_law_conductance(self._h, self._b, self._L, mu[i]),
                         rho[j] * cubic_law_conductance(self._h, self._b, self._L, mu[j]))
        held_rho, held_mu = self.held_density(self.phases), self.held_viscosity(self.phases)
        out = P[hb] >= self._held_pressure if directions is None else directions[1]
        gb = np.where(out, rho[hb] * cubic_law_conductance(self._held_h, self._held_b, self._held_L, mu[hb]),
                      held_rho * cubic_law_conductance(self._held_h, self._held_b, self._held_L, held_mu))
        return g, gb

    @property
    def factorisations(self) -> int:
        """Sparse LU factorisations of the Newton matrix made so far (for tests and benchmarks)."""
        return self._solver.factorizations

    def _newton_pattern(self) -> NewtonPattern:
        pattern = self._pattern
        if pattern is None or not pattern.serves(len(self.volume), self._i, self._j):
            pattern = self._pattern = NewtonPattern(len(self.volume), self._i, self._j)
        return pattern

    def _laplacian(self, g, gb):
        """The weighted graph Laplacian L(g) as ``(g (C,), diagonal (V,))``: -g at (i, j) and (j, i)
        of every channel, the sum of the pore's channel and held-face conductances on the diagonal
        (``bincount(i, g) + bincount(j, g) + bincount(held, gb)``, one compiled pass)."""
        i, j, hb = self._narrow_ends()
        return g, _laplacian_diagonal(len(self.volume), i, j, np.ascontiguousarray(g, dtype=np.float64),
                                      hb, np.ascontiguousarray(gb, dtype=np.float64))

    def _inflow(self):
        """Prescribed mass inflow per pore [kg/s] (single phase: all of a mass-flow face's rate)."""
        return np.bincount(self._rate_vp, self._rate_value, len(self.volume)) if len(self._rate_vp) else 0.0

    def admissible(self, P) -> np.ndarray:
        """Where the pressures ``P`` (V,) [Pa] lie in the equation of state's own domain (module
        docstring, "Admissible pressures"): a liquid down to its spinodal (finite density, > 0, and
        (dP/drho)_T > 0 there), a gas at P > 0."""
        return self._admissible_density(P)[0]

    def _admissible_density(self, P):
        """``(admissible(P), rho)``: :meth:`admissible` and the density ``rho(P, T)`` it evaluated (the
        residual at ``P`` takes it instead of evaluating it again)."""
        T = self.temperature
        with np.errstate(invalid="ignore", divide="ignore", over="ignore"):
            rho = self._model.density(P, T)
            ok = np.isfinite(rho) & (rho > 0.0)
            if self.phases == "gas":
                return ok & (P > 0.0), rho
            slope = self._model.dpressure_ddensity(np.where(ok, rho, 1.0), T)
        return ok & np.isfinite(slope) & (slope > 0.0), rho

    def step(self, dt: float) -> None:
        """One backward-Euler step; on failure (Newton stalls, or leaves the EOS's domain, or a
        non-finite value) :class:`cosim.component.StepFailed` with the state unchanged."""
        if not dt > 0:
            raise ValueError(f"hydraulics: step must be positive, got {dt!r}")
        kept = self._solver.snapshot()
        try:
            result = self._newton_step(dt)
            if self.options.max_pressure_change is not None:
                check_step_change(self.options, dt, self.pressure, result[0], scale=part_scale(self.pressure, *self._parts()))
        except (FloatingPointError, StepFailed) as err:
            # the kept factors are state too (the next step refines with them): a refused step keeps the old ones
            self._solver.rewind(kept)
            if isinstance(err, StepFailed):
                raise
            raise StepFailed(f"hydraulics.vpn_implicit: {err}; take a smaller step") from None
        self._commit(dt, *result)

    def _assemble(self, dt: float) -> StepSystem:
        """The step's nonlinear system at the start-of-step upwind conductances (changes no state)."""
        m_old = self._mass()
        V_new = self.volume + dt * self.volume_rate
        g, gb = self._conductances()
        return StepSystem(self, dt, m_old, V_new, g, gb, self._inflow(), self._narrow_ends())

    def _newton_step(self, dt: float):
        """Solve the step's pressures; returns what :meth:`_commit` needs, changes no state (but the
        solver's kept factors, which :meth:`step` rewinds on failure)."""
        system = self._assemble(dt)
        L = None  # the weighted Laplacian, assembled only when a Newton matrix needs it
        matrix = None  # the Newton matrix, assembled at an iterate
        P = self.pressure.copy()
        p_scale = max(float(np.max(np.abs(P))), float(np.max(self._held_pressure, initial=0.0)), 1.0)
        tol = self.options.newton_tolerance
        R, size, norm, finite = system.residual_norm(P, system.density(P))
        if not finite:
            raise FloatingPointError("the residual at the start of the step is not finite")
        fresh = False  # whether the Newton matrix in use is the Jacobian of the current iterate
        for iteration in range(self.options.max_newton_iterations):
            if norm <= tol:
                break
            if matrix is None:
                L = self._laplacian(system.g, system.gb) if L is None else L
                matrix = self._newton_matrix(system.V_new, P, dt, L)
                fresh = True
            # an affine residual (the linear liquid's density, conductances fixed over the step) with
            # its exact Jacobian: the Newton update is the exact solution, so its linear solve may stop
            # at the Newton's own pressure tolerance (module docstring, "Linear liquid")
            affine = fresh and self._affine
            # the step's first system recycles the kept solutions of the steps before as its start
            # (hydraulics.max_refinements: that solve limited to so many refinement steps, module docstring)
            delta = self._solver.solve(matrix, R, self._newton_pattern(), tol * p_scale if affine else None,
                                       recycle=iteration == 0, max_refinements=self.options.max_refinements if affine else None,
                                       limited_tolerance=LIMITED_ERROR * p_scale)
            solved_within = affine and (self._solver.within_tolerance or self._solver.limited)
            full = delta
            # a limited solve: its update with the part correction of its own (affine) residual, checked at the
            # corrected pressures (.implicit_limited); else, or if that is refused, the line search
            found = self._limited_update(system, matrix, P, delta, norm) if self._solver.limited else None
            if found is not None:
                P_new, R_new, size_new, norm_new = found
            else:
                found = self._line_search(system, P, delta, norm, tol * p_scale)
                if found is None:
                    if not fresh:  # retry with the exact Jacobian of this iterate
                        matrix = None
                        continue
                    raise StepFailed(f"hydraulics.vpn_implicit: no Newton update within the equation of state's "
                                     f"domain lowers the residual ({norm:.3g}) at iteration {iteration}; take a smaller "
                                     "step")
                P_new, R_new, size_new, norm_new, delta = found
                if self._solver.limited and delta is full:
                    P_new, R_new, size_new, norm_new = self._part_correction(system, matrix, P_new, R_new, size_new,
                                                                             norm_new)
            # (the whole update taken and its error estimated below the tolerance: the next
            # update would be below it as well)
            # (a limited solve, hydraulics.max_refinements: the part shift left by its part correction below
            # the solve's estimated error instead)
            converged_in_pressure = np.max(np.abs(delta)) <= tol * p_scale or (
                solved_within and delta is full and self._part_shift(system, P_new, R_new) <= max(
                    tol * p_scale, float(self._solver.limited_error.max()) if self._solver.limited else 0.0))
            P, size = P_new, size_new
            self.newton_iterations += 1
            if converged_in_pressure:
                norm = norm_new
                break
            if norm_new > 0.5 * norm:
                matrix = None  # slow: the Jacobian at the new iterate
            fresh = False
            R, norm = R_new, norm_new
        else:
            if norm > tol:
                raise StepFailed(f"hydraulics.vpn_implicit: Newton did not converge in "
                                 f"{self.options.max_newton_iterations} iterations (residual {norm:.3g}); "
                                 "take a smaller step")
        return P, system.g, system.gb, system.V_new, system.inflow

    def _line_search(self, system, P, delta, norm, pressure_tolerance):
        """The Newton update ``delta`` halved (at most 30 times) until every pore is admissible and
        the scaled residual falls below ``norm`` (or the update is below ``pressure_tolerance`` [Pa]):
        ``(P_new, R_new, size_new, norm_new, delta)``, or None if no halving does."""
        for _ in range(30):
            P_new = P - delta
            ok, rho = self._admissible_density(P_new)
            if np.all(ok):
                R_new, size_new, norm_new, finite = system.residual_norm(P_new, rho)
                if finite:
                    if norm_new < norm or np.max(np.abs(delta)) <= pressure_tolerance:
                        return P_new, R_new, size_new, norm_new, delta
            delta = 0.5 * delta
        return None

    def _newton_matrix(self, V_new, P, dt, L):
        """The Newton matrix J = diag(V / (dP/drho)) + dt L at the pressures ``P`` (CSR on the channel
        set's pattern; ``L`` as :meth:`_laplacian` gives it)."""
        model, T = self._model, self.temperature
        g, diagonal = L
        diagonal = V_new / model.dpressure_ddensity(model.density(P, T), T) + dt * diagonal
        if not np.all(np.isfinite(diagonal) & (diagonal > 0.0)):
            raise FloatingPointError("the Newton matrix has a non-positive or non-finite diagonal")
        return self._newton_pattern().laplacian_matrix(dt, g, diagonal)

    def _commit(self, dt, P, g, gb, V_new, inflow) -> None:
        """Masses from the Newton pressures, corrected per connected part (module docstring), and
        the published sums; checked finite before any state changes."""
        m_new, flux, held_out, boundary_out = self._conservative_masses(dt, P, g, gb, V_new, inflow)
        if not (np.all(np.isfinite(m_new)) and np.all(np.isfinite(flux)) and np.all(m_new > 0.0)):
            raise StepFailed("hydraulics.vpn_implicit: the step gives non-finite or non-positive pore masses; "
                             "take a smaller step")
        # what the commit changes: the pores' state and sums and the outflow (not the kept factors nor the
        # channel geometry, which save_state copies as well)
        old, pending = (self._commit_snapshot(), self.boundary_outflow), self._reset_pending
        try:
            self._start_average()
            if self.phases == "liquid":
                self.liquid_mass = m_new
            else:
                self.gas_mass = m_new
            self._accumulate(self.phases, dt * flux, dt * self._boundary_outflow(held_out, self.phases))
            self.volume = V_new
            self._sum_t += dt
            self.time += dt
            self.boundary_outflow += dt * float(np.sum(boundary_out))
            self._update_state()
        except FloatingPointError as err:
            PoreState.restore_state(self, old[0])
            # (a receive's pending restart of the averages stays pending: restore_state clears it)
            self.boundary_outflow, self._reset_pending = old[1], pending
            raise StepFailed(f"hydraulics.vpn_implicit: {err}; take a smaller step") from None

    def _commit_snapshot(self):
        """:meth:`.state.PoreState.save_state`'s dict for the commit's rollback, copying only what the commit
        changes in place: the running sums that ``_accumulate`` adds to, unless a receive has come (then
        ``_start_average`` replaces them); the pore arrays the commit replaces (never changes in place) are
        kept by reference (a copy of each at 30,778 pores is ~1 ms of the step)."""
        state = {k: getattr(self, k) for k in _STATE}
        fresh = self._reset_pending
        state.update({k: getattr(self, k) if fresh else np.copy(getattr(self, k)) for k in _SUMS})
        return state | {"sum_time": self._sum_t, "time": self.time, "volume_rate": self.volume_rate,
                        "temperature_read": bool(self._temperature_read)}

    def _conservative_masses(self, dt, P, g, gb, V_new, inflow):
        """The new pore masses (V,) [kg]: those of the EOS at the Newton pressures, plus a
        uniform-pressure share (per connected part) of the difference to the conservative total,
        so that the total is exactly the conservative one while each pore keeps the Newton pressure
        (the conservative update pore by pore turns the flux round-off, eps dt sum|M|, into pressure
        errors dt/tau times larger). Also the channel fluxes (C,), held-face outflows (H,) and the
        net boundary outflow per pore (V,) [kg/s]. Changes no state."""
        model, T = self._model, self.temperature
        rho = np.ascontiguousarray(model.density(P, T), dtype=np.float64)
        slope = np.ascontiguousarray(model.dpressure_ddensity(rho, T), dtype=np.float64)
        # each connected part of the network changes only by what crosses the boundary into it
        # (channel fluxes cancel pairwise); a sealed part keeps its mass exactly
        label, parts = self._parts()
        has_inflow = not np.isscalar(inflow)
        if not has_inflow and inflow != 0.0:
            inflow, has_inflow = np.full(len(V_new), float(inflow)), True
        # flux = g (P_i - P_j); m_new = V_new rho plus each part's uniform-pressure share of
        # target - sum(m_new), target = sum(m_old - dt boundary_out): one compiled pass (.implicit_passes)
        i, j, hb = self._narrow_ends()
        return conservative_masses(i, j, hb, g, gb, np.ascontiguousarray(P, dtype=np.float64),
                                   self._held_pressure, np.ascontiguousarray(inflow, dtype=np.float64) if has_inflow
                                   else np.zeros(1), has_inflow, rho, slope, V_new, self._mass(), label, parts, float(dt))

    def save_state(self) -> object:
        # the matrix of the kept factorisation: later Newton matrices are solved by refinement with it,
        # so a restored network must go on with the same factors to step bit-identically
        return super().save_state() | {"boundary_outflow": self.boundary_outflow, "lu": self._solver.state()}

    def restore_state(self, state) -> None:
        super().restore_state(state)
        self.boundary_outflow = state["boundary_outflow"]
        lu = state.get("lu")
        self._solver.restore(lu if isinstance(lu, dict) and "scale" in lu else None)  # (a former layout: none kept)

    def solve_steady(self, max_iterations: int | None = None, tolerance: float | None = None) -> int:
        """Set the pores to the steady state under the boundary conditions; returns the Picard iterations.

        Each iteration solves the linear network with the upwind mass conductances of the current
        iterate (for a liquid of constant density and viscosity the first is the answer and the
        second confirms it). Pores not connected to a pressure-held face keep their pressure (their
        level is not set by the flow); a mass-flow inflow into such a part has no steady state
        and raises ``ValueError``.
        The masses become those of the EOS at the new pressures (the steady state is not reached by
        mass exchange, so this is not a conservative update); published fluxes are the steady ones.
        Raises ``ValueError`` without a pressure-held face and ``RuntimeError`` if the iterations
        do not settle (``max_iterations``, default ``max_newton_iterations``; ``tolerance``, default
        ``newton_tolerance``, of the largest pressure).
        """
        return steady_state(self, max_iterations, tolerance)

    def _set_pressure(self, P) -> None:
        V, T = self.volume, self.temperature
        mass = V * self._model.density(P, T)
        if self.phases == "liquid":
            self.liquid_mass = mass
        else:
            self.gas_mass = mass
        self._update_state()
