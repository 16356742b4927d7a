r"""Fully implicit two-phase virtual pore network (``hydraulics.vpn_implicit`` with two phases).

State per pore i: the liquid and gas masses :math:`m_{q,i}, m_{p,i}` [kg]; the pressure
:math:`P_i` and liquid fraction :math:`\alpha_i` follow from them at one pressure
(:func:`solvers.fluids.split_two_phase`, on the new volume :math:`V_i^{n+1} = V_i^n + \Delta t
\dot V_i` and the pore temperature T of the last exchange). Backward Euler on the paper's eq. 3
for each phase k, with the Newton unknowns :math:`y_i = (P_i, \alpha_i)` and
:math:`m_q = \alpha V \rho_q(P, T)`, :math:`m_p = (1 - \alpha) V \rho_p(P, T)`:

.. math::

    R_{k,i}(y) = m_{k,i}(y) - m_{k,i}^n + \Delta t \Big[\sum_{f \ni i} \pm F_{k,f}
                 + \sum_{b \ni i} F_{k,b} - \dot m_{k,i}^{in}\Big] = 0,\qquad
    F_{k,f} = \rho_k(P_u)\, k_k(\alpha_u, \mu_{q,u}, \mu_{p,u})\, (P_i - P_j),

all at the new state: :math:`k_k` are the two stratified layers' conductances of
:mod:`.channel_flow` (the cubic law at :math:`\alpha` = 0, 1), with the liquid fraction, densities
and viscosities of the upwind pore u (i if :math:`P_i \ge P_j`). A pressure-held face is a
half-channel (:func:`.network.boundary_half_channels`) to a reservoir of the face's pressure,
liquid fraction and temperature, upwind when fluid enters; a mass-flow face brings its phase in,
or takes out (rate < 0) the pore's mixture, :math:`-\dot m\, m_k / (m_q + m_p)`. The unknowns are
(P, alpha) rather than the masses because the masses' pressure, from the split, carries the
split's tolerance, which the fluxes multiply by :math:`\Delta t / \tau` (:math:`\tau` the pore's
relaxation time, ~3e-12 s on a packing mesh).

Newton (:mod:`.implicit_two_phase_algebra`): each update solves first the pressure system (the
Jacobian without the upwind conductances' derivatives, reduced to one volume balance per pore,
:func:`.implicit_two_phase_algebra.pressure_newton_update`; its LU is reused over iterations and
steps as the preconditioner of a GMRES on the current matrix, and refactorised only when that does
not converge in a few iterations, :func:`.implicit_two_phase_algebra.solve_pressure_system`; the
factorised matrix is part of the saved state); if an iteration does not cut the
residual tenfold, the rest of the step uses the full Jacobian (2V x 2V, exact but for
:math:`\partial\mu/\partial P`; one SuperLU factorisation reused while the residual keeps falling
tenfold). An update that would carry a liquid fraction past 0 or 1 goes halfway to the bound
instead; an update that leaves the equations of state's domain (a gas at P <= 0) is halved, up
to 30 times, and one that does not lower the residual's norm up to 6 times (a backtracking line
search; then the best step tried is taken). Newton stops when every
:math:`|R_{k,i}|` is below ``newton_tolerance`` times the pore's fluid mass or, if larger, 100 ulps
of :math:`\Delta t \sum_f G_{k,f} |P|` over its channels: a flux :math:`G (P_i - P_j)` is known only to
an ulp of the pressures, and when :math:`\Delta t \gg \tau` that round-off, not Newton, sets the
smallest residual.

Conservation: after convergence the masses are set in flux form, :math:`m^{n+1} = m^n - \Delta t\,
\mathrm{out}(y^*)` with the fluxes of the converged iterate, so every channel flux leaves one pore
and enters the other: each phase's mass is conserved in every closed part to round-off. A
negative mass no larger than the Newton tolerance (the residual of a vanishing phase) is set to
zero and counted in ``clipped_mass``; a larger one raises ``StepFailed``. The state then comes from
these masses by the split, so :math:`\alpha \in [0, 1]`. The price of pore-by-pore conservation
is a pressure noise of up to ~100 ulps of P times :math:`\Delta t / \tau` (the accepted round-off
residual over the pore's capacitance): negligible in gas-rich pores, it shows in liquid-rich ones
at large steps (measured with liquid held at 1 MPa on the heat bar, pores cooled: liquid-rich
pores scatter by ~1e-5 about the held pressure at 0.01-0.1 s steps, ~1e-4 at 1 s, 3e-7 at 1e-3 s;
BENCHMARKS.md).

Stability: for frozen conductances the step's matrix :math:`C/\Delta t + \sum_k W_k \mathcal{L}_k`
has a positive diagonal, non-positive off-diagonals and is diagonally dominant (an M-matrix), and
implicit upwind transport of the fraction is monotone, for any :math:`\Delta t`: no CFL limit, so
``max_dt()`` is ``inf`` and the step is set by accuracy and by Newton converging (``StepFailed``
otherwise, the state unchanged, so that an adaptive coupler halves the step). Measured: steps of
1e-3 to 1 s on the heat bar's packing mesh (1e9 to 1e12 explicit limits) with 1-3 iterations
when closed, up to 12 in the first step of liquid flooding in at 1 MPa (BENCHMARKS.md). Iterations: ``newton_iterations`` in all, ``last_newton_iterations`` of the last
step.

Channels come from :func:`.channels.network_channels`, as for the other backends: the face
channels, then the contact channels (apertures h0 + opening, refreshed at every receive).
Published: the pore state, channel, contact-channel and boundary-face fluxes per phase (averages
over the steps since the first step after the last ``receive``; before any step, the fluxes of
the current state).
"""

from __future__ import annotations

import logging

import numpy as np
from scipy.sparse.linalg import splu

from cosim.component import StepFailed
from solvers.fluids import split_two_phase

from .component import WRITES as EXPLICIT_WRITES
from .component import VirtualPoreNetwork
from .channel_flow import two_layer_conductances
from .implicit_two_phase_algebra import (PressureFactor, PressurePattern, jacobian, pore_masses, pressure_newton_update,
                                         two_layer_conductance_slopes, upwind_conductances)

log = logging.getLogger(__name__)

__all__ = ["ImplicitTwoPhaseNetwork", "mass_flow_faces"]

BOUNDARY_WRITES = frozenset({"boundary.mass_flux", "boundary.liquid_mass_flux", "boundary.gas_mass_flux"})
CONTACT_WRITES = frozenset({"contact_channel.mass_flux", "contact_channel.liquid_mass_flux",
                            "contact_channel.gas_mass_flux", "contact_channel.aperture"})
WRITES = EXPLICIT_WRITES | BOUNDARY_WRITES | CONTACT_WRITES
_LINE_SEARCH_HALVINGS = 30  # theta down to 1e-9: beyond that the step is hopeless at this dt
_MERIT_HALVINGS = 6  # theta down to 1/64 for a falling residual; then the best step tried


def mass_flow_faces(mesh, options) -> np.ndarray:
    """Boundary-face indices of the mass-flow faces, in the order of ``boundary_arrays``'s ``rate_*``."""
    fluid_boundary = np.flatnonzero(mesh.cell_vp[mesh.boundary_cell] >= 0)
    faces = [np.intersect1d(mesh.boundary_faces(tag), fluid_boundary)
             for tag, bc in options.boundary.items() if bc.kind == "mass_flow"]
    return np.concatenate(faces).astype(np.int64) if faces else np.zeros(0, dtype=np.int64)


class ImplicitTwoPhaseNetwork(VirtualPoreNetwork):
    """Fully implicit two-phase VPN (module docstring); construction as :class:`.component.VirtualPoreNetwork`."""

    def __init__(self, options, liquid, gas, phases: str = "two_phase", read_temperature: bool = False,
                 n_particles: int | None = None, reference=None):
        if phases != "two_phase":
            raise ValueError(f"hydraulics: the implicit two-phase network needs phases = 'two_phase', got {phases!r}")
        super().__init__(options, liquid, gas, phases, read_temperature, n_particles, reference)
        self.writes = WRITES
        self.newton_iterations = 0  #: Newton iterations of all steps
        self.last_newton_iterations = 0  #: of the last step
        self.factorisations = 0  #: LU factorisations of the full Jacobian
        self.pressure_solves = 0  #: Newton updates from the pressure system
        self.steps = 0
        self.clipped_mass = 0.0  #: mass set to zero from residual-sized negative values [kg]
        self.pressure_factorisations = 0  #: LU factorisations of the pressure system
        self._reset_pending = False
        #: the pressure system's factorisation, reused (as GMRES preconditioner) over iterations and
        #: steps; state, since the next step's result depends on it in the last bits
        self._pressure_factor = None

    # --- geometry -------------------------------------------------------------------------------

    def _refresh_geometry(self) -> None:
        super()._refresh_geometry()  # the channel set (face, then contact channels) and the held half-channels
        self._i, self._j = self.channels.i, self.channels.j
        self._n_face_channels = self.channels.n_face
        self._rate_faces = mass_flow_faces(self.mesh, self.options)
        if not np.array_equal(self.mesh.cell_vp[self.mesh.boundary_cell[self._rate_faces]], self._rate_vp):
            raise RuntimeError("hydraulics: the mass-flow faces do not match boundary_arrays' rate_vp (order changed?)")

    def _pressure_pattern(self) -> PressurePattern:
        """The pressure matrix's sparsity for the current channels (rebuilt when they change)."""
        pattern = getattr(self, "_pattern", None)
        n = len(self.volume)
        if pattern is None or pattern.key != (n, self._i.tobytes(), self._j.tobytes()):
            pattern = self._pattern = PressurePattern(n, self._i, self._j)
        return pattern

    def _reset_average(self) -> None:
        c, nb = len(self._i), len(self.mesh.boundary_cell)
        self._sum_q, self._sum_p, self._sum_t = np.zeros(c), np.zeros(c), 0.0
        self._sum_bq, self._sum_bp = np.zeros(nb), np.zeros(nb)

    def max_dt(self) -> float:
        return np.inf

    # --- fluxes of a state ----------------------------------------------------------------------

    def _split(self, x, V, T, guess):
        """Pore state (P, alpha, rho_q, rho_p) of the interleaved masses ``x`` (liquid, gas)."""
        return split_two_phase(self.liquid, self.gas, x[0::2], x[1::2], V, T, pressure_guess=guess)

    def _pore_state(self, y, V, T):
        """Densities, their slopes, masses and mass derivatives of the pores at y = (P, alpha)
        interleaved; None if a phase present has no density there (a gas at P <= 0)."""
        P, a = y[0::2], y[1::2]
        with np.errstate(invalid="ignore", divide="ignore"):
            rq = self.liquid.density(P, T)
            rp = np.full(len(P), np.nan)
            positive = P > 0.0
            rp[positive] = self.gas.density(P[positive], T[positive])
            c2 = np.stack([self.liquid.dpressure_ddensity(rq, T), self.gas.dpressure_ddensity(rp, T)])
        ok = ((a == 0.0) | (np.isfinite(rq) & (rq > 0.0))) & ((a == 1.0) | (np.isfinite(rp) & (rp > 0.0)))
        if not np.all(ok):
            return None
        m, dm = pore_masses(V, a, rq, rp, c2[0], c2[1])
        return {"P": P, "a": a, "rq": rq, "rp": rp, "rho": np.stack([np.where(a > 0.0, rq, 0.0), np.where(a < 1.0, rp, 0.0)]),
                "c2": np.where(np.isfinite(c2), c2, np.inf), "m": m, "dm": np.nan_to_num(dm, nan=0.0, posinf=0.0, neginf=0.0)}

    def _fluxes(self, st, T, jacobian: bool):
        """Net outflows (2V,) of a pore state (:meth:`_pore_state`), phase fluxes of channels (2, C)
        and boundary faces (2, NB, positive out), the flux magnitudes around each row (2V,) and the
        Jacobian pieces (:func:`.implicit_two_phase_algebra.jacobian`)."""
        P, a, rho, c2, (m_q, m_p) = st["P"], st["a"], st["rho"], st["c2"], st["m"]
        n, i, j, hv = len(P), self._i, self._j, self._held_vp
        mu_q, mu_p = (np.broadcast_to(f.dynamic_viscosity(P, T), (n,)) for f in (self.liquid, self.gas))
        dp = P[i] - P[j]
        up = dp >= 0.0
        u = np.where(up, i, j)
        k_q, k_p, dk_q, dk_p = two_layer_conductance_slopes(self._h, self._b, self._L, a[u], mu_q[u], mu_p[u])
        g, dg = upwind_conductances(np.stack([k_q, k_p]), np.stack([dk_q, dk_p]), rho[:, u], c2[:, u])
        flux = g * dp
        # pressure-held faces: the pore upwind on outflow, the reservoir on inflow
        dpb = P[hv] - self._held_pressure
        out_b = dpb >= 0.0
        kq_p, kp_p, dkq_p, dkp_p = two_layer_conductance_slopes(self._held_h, self._held_b, self._held_L, a[hv],
                                                                mu_q[hv], mu_p[hv])
        g_pore, dg_pore = upwind_conductances(np.stack([kq_p, kp_p]), np.stack([dkq_p, dkp_p]), rho[:, hv], c2[:, hv])
        kq_r, kp_r, _ = two_layer_conductances(self._held_h, self._held_b, self._held_L, self._held_alpha,
                                               self.held_viscosity("liquid"), self.held_viscosity("gas"))
        gb = np.where(out_b, g_pore, np.stack([self.held_density("liquid") * kq_r, self.held_density("gas") * kp_r]))
        dgb = np.where(out_b, dg_pore, 0.0)
        flux_b = gb * dpb
        # mass-flow faces: inflow of their phase, outflow of the pore's mixture
        rv, value = self._rate_vp, self._rate_value
        total = np.maximum(m_q[rv] + m_p[rv], 1e-300)
        leaving = np.where(value < 0.0, -value, 0.0)
        entering = np.where(value > 0.0, value, 0.0)
        flux_r = np.stack([leaving * m_q[rv] / total - entering * self._rate_liquid,
                           leaving * m_p[rv] / total - entering * ~self._rate_liquid])
        # round-off scale of each row's flux sum: G |P| of its channels (a pressure difference is
        # known to an ulp of the pressures, not of itself)
        p_abs = np.maximum(np.abs(P[i]), np.abs(P[j]))
        pb_abs = np.maximum(np.abs(P[hv]), self._held_pressure)
        out, size = np.empty(2 * n), np.empty(2 * n)
        for k in (0, 1):
            out[k::2] = (np.bincount(i, flux[k], n) - np.bincount(j, flux[k], n) + np.bincount(hv, flux_b[k], n)
                         + np.bincount(rv, flux_r[k], n))
            size[k::2] = (np.bincount(i, g[k] * p_abs, n) + np.bincount(j, g[k] * p_abs, n)
                          + np.bincount(hv, gb[k] * pb_abs, n) + np.bincount(rv, np.abs(flux_r[k]), n))
        face_flux = np.zeros((2, len(self.mesh.boundary_cell)))
        face_flux[:, self._held_faces] = flux_b
        face_flux[:, self._rate_faces] += flux_r
        pieces = None
        if jacobian:
            pieces = ({"i": i, "j": j, "up": up, "dp": dp, "g": g, "dg": dg},
                      {"vp": hv, "out": out_b, "dp": dpb, "g": gb, "dg": dgb},
                      {"vp": rv, "value": value, "mass": st["m"]})
        return out, flux, face_flux, size, pieces

    # --- the step -------------------------------------------------------------------------------

    def step(self, dt: float) -> None:
        if not dt > 0:
            raise ValueError(f"hydraulics: step must be positive, got {dt!r}")
        factor = self._pressure_factor
        try:
            self._step(dt)
        except StepFailed:
            self._pressure_factor = factor  # a refused step keeps the factorisation it started with
            raise

    def _step(self, dt: float) -> None:
        V = self.volume + dt * self.volume_rate
        if not np.all(V > 0.0):
            raise StepFailed(f"hydraulics: pore {int(np.flatnonzero(~(V > 0.0))[0])} collapses within the step of {dt:.3g} s")
        T = self.temperature
        x_old = _interleave(self.liquid_mass, self.gas_mass)
        tol = self.options.newton_tolerance
        pore_mass = np.repeat(self.liquid_mass + self.gas_mass, 2)
        st, out, flux, face_flux, iterations = self._newton(dt, V, T, x_old, pore_mass)
        x_new, clipped, new_state = self._flux_form_masses(dt, V, T, x_old - dt * out, tol * pore_mass, st["P"])
        # commit (nothing above changed the state)
        if self._reset_pending:
            self._reset_average()
            self._reset_pending = False
        self.liquid_mass, self.gas_mass = x_new[0::2].copy(), x_new[1::2].copy()
        self.volume = V
        self.pressure, self.liquid_fraction, self.liquid_density, self.gas_density = new_state
        self._accumulate("liquid", dt * flux[0], dt * face_flux[0])
        self._accumulate("gas", dt * flux[1], dt * face_flux[1])
        self._sum_t += dt
        self.time += dt
        self.clipped_mass += clipped
        self.steps += 1
        self.last_newton_iterations = iterations
        self.newton_iterations += iterations

    def _starting_state(self, dt, V, T, x_old):
        """Newton's start: the old masses in the new volumes at the new temperatures (the current
        state if the volumes do not change), as ``(y, pore state)``."""
        P0, a0 = self.pressure, self.liquid_fraction
        if np.any(self.volume_rate != 0.0):
            try:
                P0, a0, _, _ = self._split(x_old, V, T, self.pressure)
            except (ValueError, RuntimeError) as err:
                raise StepFailed(f"hydraulics: the pores' state at the new volumes has no solution ({err})") from None
        y = _interleave(P0, a0)
        st = self._pore_state(y, V, T)
        if st is None:
            raise StepFailed("hydraulics: a pore's phase has no density at the start of the step")
        return y, st

    def _newton(self, dt, V, T, x_old, pore_mass):
        """Newton on the interleaved (P, alpha) until the mass residual, scaled by the pore's mass
        (or the round-off of its flux sum), is below ``newton_tolerance``: returns the converged
        pore state, its net outflows, channel and face fluxes and the iteration count."""
        n = len(V)
        tol, max_iter = self.options.newton_tolerance, self.options.max_newton_iterations
        round_off = 100.0 * np.finfo(float).eps * dt / tol
        y, st = self._starting_state(dt, V, T, x_old)
        lu, previous, iterations, full = None, np.inf, 0, False
        fluxes = self._fluxes(st, T, jacobian=True)
        while True:
            out, flux, face_flux, size, pieces = fluxes
            R = _interleave(*st["m"]) - x_old + dt * out
            norm = float(np.max(np.abs(R) / np.maximum(pore_mass + round_off * size, 1e-300)))
            if not np.isfinite(norm):
                raise StepFailed(f"hydraulics: non-finite mass residual at pore {_first_bad(R) // 2} (dt {dt:.3g} s)")
            if norm <= tol:
                return st, out, flux, face_flux, iterations
            if iterations >= max_iter:
                raise StepFailed(f"hydraulics: Newton did not converge in {max_iter} iterations "
                                 f"(residual {norm:.3g} of the pore mass, dt {dt:.3g} s)")
            if norm > 0.1 * previous:  # slow: the full Jacobian, refactorised at this iterate
                full, lu = True, None
            delta, lu = self._newton_update(dt, n, st, pieces, R, lu if full else None, full)

            def merit(trial):
                """The scaled residual norm of a trial state, and its fluxes (the next iteration's)."""
                trial_fluxes = self._fluxes(trial, T, jacobian=True)
                o, sz = trial_fluxes[0], trial_fluxes[3]
                r = _interleave(*trial["m"]) - x_old + dt * o
                return float(np.max(np.abs(r) / np.maximum(pore_mass + round_off * sz, 1e-300))), trial_fluxes

            y, st, fluxes = self._damped(y, delta, V, T, dt, merit, norm)
            previous = norm
            iterations += 1

    def _newton_update(self, dt, n, st, pieces, R, lu, full):
        """The Newton update for the residual ``R``: with the full Jacobian (``full``; its LU ``lu``
        reused if given) or the pressure-only matrix of :func:`pressure_newton_update` (its
        factorisation kept for reuse). Returns ``(delta, lu)``."""
        try:
            if full:
                if lu is None:
                    lu = splu(jacobian(dt, n, st["dm"], *pieces))
                    self.factorisations += 1
                delta = lu.solve(R)
            else:
                reuse = self._pressure_factor
                delta, self._pressure_factor = pressure_newton_update(dt, n, st["rq"], st["rp"], st["dm"], pieces[0],
                                                                      pieces[1], R, reuse=reuse,
                                                                      pattern=self._pressure_pattern())
                self.pressure_solves += 1
                self.pressure_factorisations += self._pressure_factor is not reuse
        except RuntimeError as err:  # an exactly singular matrix
            raise StepFailed(f"hydraulics: singular Newton matrix ({err}), dt {dt:.3g} s") from None
        if not np.all(np.isfinite(delta)):
            raise StepFailed(f"hydraulics: non-finite Newton update at pore {_first_bad(delta) // 2} (dt {dt:.3g} s)")
        return delta, lu

    def _flux_form_masses(self, dt, V, T, x_new, allowed_negative, guess):
        """The flux-form masses ``x_new`` = x_old - dt * outflow (every channel flux leaves one pore
        and enters the other), with round-off negatives down to ``-allowed_negative`` [kg] set to 0,
        and their pore state: ``(x_new, clipped mass [kg], (P, alpha, rho_q, rho_p))``."""
        negative = x_new < 0.0
        if np.any(x_new[negative] < -allowed_negative[negative]):
            k = int(np.flatnonzero(negative & (x_new < -allowed_negative))[0])
            raise StepFailed(f"hydraulics: the {'liquid' if k % 2 == 0 else 'gas'} mass of pore {k // 2} turns negative "
                             f"({x_new[k]:.3g} kg) in the step of {dt:.3g} s")
        clipped = float(-x_new[negative].sum())
        x_new[negative] = 0.0
        try:
            P, a, rq, rp = self._split(x_new, V, T, guess)
        except (ValueError, RuntimeError) as err:
            raise StepFailed(f"hydraulics: no pore state for the new masses ({err})") from None
        if not np.all(np.isfinite(P) & np.isfinite(a)):
            raise StepFailed(f"hydraulics: non-finite pressure at pore {_first_bad(P + a)} after the step of {dt:.3g} s")
        return x_new, clipped, (P, a, rq, rp)

    def _damped(self, y, delta, V, T, dt, merit, current):
        """``y - theta delta`` with the liquid fraction kept in [0, 1], and its pore state: theta
        halved until every phase present has a density and the residual ``merit`` falls below
        ``current`` (after ``_MERIT_HALVINGS`` halvings without a fall, the best step tried).

        An update that would carry an interior fraction past 0 or 1 goes halfway to that bound
        instead (a vanishing phase approaches its bound geometrically; projecting it onto the
        bound would delete its whole mass in one iteration, and Newton then cycles between pores);
        a fraction already on a bound stays there unless the update points inside. ``merit(state)``
        gives ``(norm, fluxes)``; returns ``(y, state, fluxes)`` of the step taken."""
        theta, tries, best = 1.0, 0, None
        a = y[1::2]
        for _ in range(_LINE_SEARCH_HALVINGS):
            y_new = y - theta * delta
            b = y_new[1::2]
            y_new[1::2] = np.where(b > 1.0, np.where(a < 1.0, 0.5 * (a + 1.0), 1.0),
                                   np.where(b < 0.0, np.where(a > 0.0, 0.5 * a, 0.0), b))
            st = self._pore_state(y_new, V, T)
            if st is not None:
                value, fluxes = merit(st)
                if value < current:
                    return y_new, st, fluxes
                if best is None or value < best[0]:
                    best = (value, y_new, st, fluxes)
                tries += 1
                if tries > _MERIT_HALVINGS:
                    return best[1:]
            theta *= 0.5
        if best is not None:
            return best[1:]
        raise StepFailed(f"hydraulics: the Newton update leaves the equations of state's domain even damped "
                         f"{_LINE_SEARCH_HALVINGS} times (dt {dt:.3g} s)")

    # --- exchange and state ---------------------------------------------------------------------

    def receive(self, fields) -> None:
        mesh = self.mesh
        rate = fields.get("cell.volume_rate")
        self.volume_rate = np.zeros(mesh.n_vp) if rate is None else np.asarray(rate, float)[mesh.fluid_cells].copy()
        if self.read_temperature and "cell.temperature" in fields:
            T = np.asarray(fields["cell.temperature"], float)[mesh.fluid_cells]
            if not np.array_equal(T, self.temperature):
                self.temperature = T.copy()
                self._update_state()
        self._refresh_geometry()
        self._reset_pending = True

    def phase_fluxes(self):
        """Channel (2, C) and boundary-face (2, NB) phase mass flow rates [kg/s]: averages since the
        first step after the last exchange, or those of the current state before any step."""
        if self._sum_t > 0.0:
            return (np.stack([self._sum_q, self._sum_p]) / self._sum_t,
                    np.stack([self._sum_bq, self._sum_bp]) / self._sum_t)
        st = self._pore_state(_interleave(self.pressure, self.liquid_fraction), self.volume, self.temperature)
        st["m"] = np.stack([self.liquid_mass, self.gas_mass])  # the state's own masses (mixture outflow)
        _, flux, face_flux, _, _ = self._fluxes(st, self.temperature, jacobian=False)
        return flux, face_flux

    def channel_fluxes(self):
        flux, _ = self.phase_fluxes()
        c = self._n_face_channels
        return flux[0][:c], flux[1][:c]

    def publish(self, fields) -> None:
        flux, face_flux = self.phase_fluxes()
        c = self._n_face_channels
        fields["vp.pressure"] = self.pressure
        fields["vp.liquid_fraction"] = self.liquid_fraction
        fields["vp.liquid_density"] = self.liquid_density
        fields["vp.gas_density"] = self.gas_density
        fields["channel.liquid_mass_flux"] = flux[0][:c]
        fields["channel.gas_mass_flux"] = flux[1][:c]
        fields["channel.mass_flux"] = flux[0][:c] + flux[1][:c]
        k = fields.size("contact_channel") or 0
        if len(flux[0]) - c != k:
            raise ValueError(f"hydraulics: the network has {len(flux[0]) - c} contact channels, the fields {k}")
        fields["contact_channel.liquid_mass_flux"] = flux[0][c:]
        fields["contact_channel.gas_mass_flux"] = flux[1][c:]
        fields["contact_channel.mass_flux"] = flux[0][c:] + flux[1][c:]
        fields["contact_channel.aperture"] = self._h[c:]
        fields["boundary.liquid_mass_flux"] = face_flux[0]
        fields["boundary.gas_mass_flux"] = face_flux[1]
        fields["boundary.mass_flux"] = face_flux[0] + face_flux[1]
        fields["particle.fluid_force"] = self.fluid_forces(fields.size("particle"))

    _AVERAGES = ("_sum_q", "_sum_p", "_sum_bq", "_sum_bp")

    def save_state(self) -> object:
        state = super().save_state()
        state.update({k: np.copy(getattr(self, k)) for k in self._AVERAGES})
        state.update(sum_t=self._sum_t, reset_pending=self._reset_pending)
        factor = self._pressure_factor
        state["pressure_factor"] = None if factor is None else factor.as_data()
        return state

    def restore_state(self, state) -> None:
        super().restore_state(state)
        for k in self._AVERAGES:
            setattr(self, k, np.copy(state[k]))
        self._sum_t, self._reset_pending = state["sum_t"], bool(state["reset_pending"])
        data = state.get("pressure_factor")
        current = self._pressure_factor
        if data is None or current is None or not _same_matrix(current.matrix, data):
            self._pressure_factor = PressureFactor.from_data(data)

    def on_remesh(self, remap) -> None:
        super().on_remesh(remap)
        self._reset_pending = False
        self._pressure_factor = None  # another network


def _same_matrix(matrix, data) -> bool:
    """Whether the CSC ``matrix`` is the one saved as ``data`` (:meth:`PressureFactor.as_data`)."""
    return (matrix.shape[0] == int(data["n"]) and np.array_equal(matrix.indptr, data["indptr"])
            and np.array_equal(matrix.indices, data["indices"]) and np.array_equal(matrix.data, data["data"]))


def _interleave(a, b):
    out = np.empty(2 * len(a))
    out[0::2], out[1::2] = a, b
    return out


def _first_bad(values) -> int:
    bad = np.flatnonzero(~np.isfinite(values))
    return int(bad[0]) if len(bad) else -1
