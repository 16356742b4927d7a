r"""Residual and Newton iteration of the fully implicit two-phase network (formulas and method:
:mod:`.implicit_two_phase`): the pores' state and mass derivatives at an iterate y = (P, alpha),
the channel and boundary fluxes with the Jacobian's pieces, the Newton loop with its pressure-system
and full-Jacobian updates, the damped update (fractions kept in [0, 1], the equations of state's
domain, a backtracking line search on the residual) and the flux-form masses of the converged step.
A mixin of :class:`.implicit_two_phase.ImplicitTwoPhaseNetwork`, which holds the geometry and state.
"""

from __future__ import annotations

import numpy as np
from scipy import sparse
from scipy.sparse.linalg import splu

from cosim.component import StepFailed
from solvers.fluids import split_two_phase

from .channel_flow import two_layer_conductances
from .implicit_two_phase_algebra import jacobian, pressure_newton_update, pressure_preconditioner, two_layer_conductance_slopes, upwind_conductances
from .implicit_two_phase_kernels import channel_pass, pore_layer_factors, pore_state_pass
from .implicit_two_phase_pressure import REUSE_RTOL, _norm, _preconditioned_gmres
from .implicit_two_phase_state import finish_split

__all__ = ["TwoPhaseNewton"]

_LINE_SEARCH_HALVINGS = 30  # theta down to 1e-9: beyond that the step is hopeless at this dt
_MERIT_HALVINGS = 6  # theta down to 1/64 for a falling residual; then the best step tried
#: full-Jacobian Krylov update: GMRES iterations before falling back to the Jacobian's LU (each
#: costs a pressure solve and a Jacobian product, ~1/100 of that LU on the heat bar)
_KRYLOV_ITERATIONS = 30
#: its stopping residual: _KRYLOV_FORCING of the current Newton norm (an inexact Newton step that
#: keeps the tenfold fall per iteration by a margin of 100), never below _KRYLOV_FLOOR of the
#: Newton tolerance (what the next convergence test needs)
_KRYLOV_FORCING = 1e-3
_KRYLOV_FLOOR = 0.1
#: the pressure-system update's GMRES stop on a reused LU (relative 2-norm of the scaled pressure
#: system): _PRESSURE_FORCING of the tolerance over the current Newton norm (the update must take
#: the residual from that norm to below the tolerance; a margin of 100 for the two norms' scales),
#: at most _PRESSURE_RTOL_MAX (measured on the heat bar at 1e-3 s steps: 1e-8 keeps one iteration
#: per step and the same answer to 0.003 Pa, one LU solve fewer per update than 1e-12), never below
#: the solver's own REUSE_RTOL
_PRESSURE_FORCING = 1e-2
_PRESSURE_RTOL_MAX = 1e-8
#: the share of the tolerance the channels an update flips may leave unlinearised (the rest for
#: the smooth second-order remainder and the linear solve's error)
_FLIP_SHARE = 0.3
#: the slopes' output of a channel pass that does not compute them
_NO_SLOPES = np.zeros((2, 2, 0))


class TwoPhaseNewton:
    """The residual and Newton methods of the implicit two-phase network (module docstring)."""

    # --- fluxes of a state ----------------------------------------------------------------------

    def _split(self, x, V, T, guess):
        """Pore state (P, alpha, rho_q, rho_p) of the interleaved masses ``x`` (liquid, gas)."""
        return split_two_phase(self.liquid, self.gas, x[0::2], x[1::2], V, T, pressure_guess=guess)

    def _pore_state(self, y, V, T, densities=None, guess=None):
        """Densities, their slopes, masses and mass derivatives of the pores at y = (P, alpha)
        interleaved; None if a phase present has no density there (a gas at P <= 0).
        ``densities``: (rho_q, rho_p) at those pressures if known (the split's), else evaluated,
        from the densities ``guess`` = (rho_q, rho_p) of a nearby state if given (:func:`_density`)."""
        P, a = y[0::2], y[1::2]
        with np.errstate(invalid="ignore", divide="ignore"):
            if densities is None:
                gq, gp = (None, None) if guess is None else guess
                rq = _density(self.liquid, P, T, gq)
                rp = np.full(len(P), np.nan)
                positive = P > 0.0
                rp[positive] = _density(self.gas, P[positive], T[positive], None if gp is None else gp[positive])
            else:
                rq, rp = (np.asarray(d, dtype=np.float64) for d in densities)
            c2q, c2p = (np.ascontiguousarray(np.broadcast_to(s, P.shape), dtype=np.float64)
                        for s in (self.liquid.dpressure_ddensity(rq, T), self.gas.dpressure_ddensity(rp, T)))
        n = len(P)
        rho, c2, m, dm = np.empty((2, n)), np.empty((2, n)), np.empty((2, n)), np.empty((2, 2, n))
        # masses and their slopes (:func:`.implicit_two_phase_algebra.pore_masses`) in one compiled pass
        Vc, ac, rqc, rpc = (np.ascontiguousarray(np.broadcast_to(v, P.shape), dtype=np.float64) for v in (V, a, rq, rp))
        if pore_state_pass(Vc, ac, rqc, rpc, c2q, c2p, rho, c2, m, dm):
            return None
        return {"P": P, "a": a, "rq": rq, "rp": rp, "rho": rho, "c2": c2, "m": m, "dm": dm}

    def _fluxes(self, st, T, jacobian: bool, direction=None, slopes: bool = True):
        """Net outflows (2V,) of a pore state (:meth:`_pore_state`), phase fluxes of channels (2, C)
        and boundary faces (2, NB, positive out), the flux magnitudes around each row (2V,) and the
        Jacobian pieces (:func:`.implicit_two_phase_algebra.jacobian`); ``slopes`` False leaves the
        channel conductances' slopes to :meth:`_channel_slopes` (Newton's pressure-system updates
        do not use them)."""
        P, a, rho, c2, (m_q, m_p) = st["P"], st["a"], st["rho"], st["c2"], st["m"]
        n, i, j, hv = len(P), self._i, self._j, self._held_vp
        mu_q, mu_p = (np.ascontiguousarray(np.broadcast_to(f.dynamic_viscosity(P, T), (n,)), dtype=np.float64)
                      for f in (self.liquid, self.gas))
        c = len(i)
        g, flux = np.empty((2, c)), np.empty((2, c))
        dp, up = np.empty(c), np.empty(c, dtype=np.bool_)
        out2, size2 = np.zeros((2, n)), np.zeros((2, n))
        direction = np.zeros(c, dtype=np.int8) if direction is None else direction
        factors = np.empty((4, n))
        pore_layer_factors(a, mu_q, mu_p, factors)
        rho, c2 = np.ascontiguousarray(rho), np.ascontiguousarray(c2)
        with_slopes = jacobian and slopes
        dg = np.zeros((2, 2, c)) if with_slopes else _NO_SLOPES
        channel_pass(i, j, self._channel_scale(), P, mu_q, mu_p, rho, c2, factors, with_slopes, direction, g, dg,
                     flux, dp, up, out2, size2)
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
        # known to an ulp of the pressures, not of itself); the channels' part is the kernel's
        pb_abs = np.maximum(np.abs(P[hv]), self._held_pressure)
        for k in (0, 1):
            if len(hv):
                out2[k] += np.bincount(hv, flux_b[k], n)
                size2[k] += np.bincount(hv, gb[k] * pb_abs, n)
            if len(rv):
                out2[k] += np.bincount(rv, flux_r[k], n)
                size2[k] += np.bincount(rv, np.abs(flux_r[k]), n)
        out, size = out2.T.ravel(), size2.T.ravel()
        face_flux = np.zeros((2, len(self.mesh.boundary_cell)))
        face_flux[:, self._held_faces] = flux_b
        face_flux[:, self._rate_faces] += flux_r
        pieces = None
        if jacobian:
            pieces = ({"i": i, "j": j, "up": up, "dp": dp, "g": g, "dg": dg if with_slopes else None, "mu": (mu_q, mu_p),
                       "state": (P, rho, c2, factors)},
                      {"vp": hv, "out": out_b, "dp": dpb, "g": gb, "dg": dgb},
                      {"vp": rv, "value": value, "mass": st["m"]})
        return out, flux, face_flux, size, pieces

    def _channel_scale(self):
        """:math:`h^3 b / L` of every channel [m^3] (as :func:`.implicit_two_phase_kernels.layer_conductances`
        computes it), kept while the channels' arrays are the same objects."""
        kept = getattr(self, "_scale_kept", None)
        if kept is None or kept[0] is not self._h or kept[1] is not self._b or kept[2] is not self._L:
            h, b, L = (np.asarray(x, dtype=np.float64) for x in (self._h, self._b, self._L))
            kept = self._scale_kept = (self._h, self._b, self._L, np.ascontiguousarray(h * h * h * b / L))
        return kept[3]

    def _channel_slopes(self, channels):
        """The channel conductances' slopes ``dg`` (2, 2, C) of a flux piece (:meth:`_fluxes`'s
        ``pieces[0]``), filled in on first use: only the full Jacobian needs them."""
        if channels["dg"] is None:
            P, rho, c2, factors = channels["state"]
            mu_q, mu_p = channels["mu"]
            c, n = len(channels["i"]), len(P)
            dg = np.zeros((2, 2, c))
            direction = np.where(channels["up"], 1, -1).astype(np.int8)  # the sides the piece used
            channel_pass(channels["i"], channels["j"], self._channel_scale(), P, mu_q, mu_p, rho, c2, factors, True,
                         direction, np.empty((2, c)), dg, np.empty((2, c)), np.empty(c), np.empty(c, dtype=np.bool_),
                         np.zeros((2, n)), np.zeros((2, n)))
            channels["dg"] = dg
        return channels["dg"]

    # --- the step -------------------------------------------------------------------------------
    def _starting_state(self, dt, V, T, x_old, state=True):
        """The step's unpredicted start: the old masses in the new volumes at the new temperatures
        (the current state if the volumes do not change), as ``(y, pore state)``; ``state`` False:
        ``(y, None)``, the pore state left to :meth:`_start_state` (a predicted start does not need it)."""
        P0, a0, rq0, rp0 = self.pressure, self.liquid_fraction, self.liquid_density, self.gas_density
        if np.any(self.volume_rate != 0.0):
            try:
                P0, a0, rq0, rp0 = self._split(x_old, V, T, self.pressure)
            except (ValueError, RuntimeError) as err:
                raise StepFailed(f"hydraulics: the pores' state at the new volumes has no solution ({err})") from None
        y = _interleave(P0, a0)
        ok = ((a0 == 0.0) | (np.isfinite(rq0) & (rq0 > 0.0))) & ((a0 == 1.0) | (np.isfinite(rp0) & (rp0 > 0.0)))
        if not np.all(ok):  # as :meth:`_pore_state` would find
            raise StepFailed("hydraulics: a pore's phase has no density at the start of the step")
        self._start_densities = (rq0, rp0)
        return (y, self._start_state(y, V, T)) if state else (y, None)

    def _start_state(self, y, V, T):
        """The pore state of the unpredicted start ``y`` (:meth:`_starting_state`), from the split's
        densities (no EOS call)."""
        return self._pore_state(y, V, T, densities=self._start_densities)

    def _predicted_state(self, y, shift, V, T):
        """Newton's predicted start ``y + shift`` (:mod:`.implicit_two_phase_predictor`) kept in the
        equations of state's domain: an interior liquid fraction pushed past 0 or 1 goes halfway to
        that bound, one on a bound stays there, and a pore holding gas keeps at least half its
        pressure. ``(y, pore state)``, or None if a phase present has no density there."""
        y_new = y + shift
        a, b = y[1::2], y_new[1::2]
        y_new[1::2] = np.where((a == 0.0) | (a == 1.0), a,
                               np.where(b > 1.0, 0.5 * (a + 1.0), np.where(b < 0.0, 0.5 * a, b)))
        P, Pn = y[0::2], y_new[0::2]
        y_new[0::2] = np.where((y_new[1::2] < 1.0) & (P > 0.0), np.maximum(Pn, 0.5 * P), Pn)
        st = self._pore_state(y_new, V, T, guess=self._start_densities)
        return None if st is None else (y_new, st)

    def _newton(self, dt, V, T, x_old, pore_mass, start, direction=None):
        """Newton on the interleaved (P, alpha) from ``start`` = (y, pore state) until the mass
        residual, scaled by the pore's mass (or the round-off of its flux sum), is below
        ``newton_tolerance``: returns the converged pore state, its net outflows, channel and face
        fluxes, the iteration count and the channels' upwind sides at the converged state (bool,
        i upwind). ``direction``: the upwind sides the first update linearises (bool per channel,
        the last step's; None: the start's own), :meth:`_piece_update`."""
        n = len(V)
        tol, max_iter = self.options.newton_tolerance, self.options.max_newton_iterations
        round_off = 100.0 * np.finfo(float).eps * dt / tol
        y, st = start
        lu, previous, iterations, full = None, np.inf, 0, False
        fluxes = self._fluxes(st, T, jacobian=True, slopes=False)
        while True:
            out, flux, face_flux, size, pieces = fluxes
            R = _interleave(*st["m"]) - x_old + dt * out
            norm = float(np.max(np.abs(R) / np.maximum(pore_mass + round_off * size, 1e-300)))
            if not np.isfinite(norm):
                raise StepFailed(f"hydraulics: non-finite mass residual at pore {_first_bad(R) // 2} (dt {dt:.3g} s)")
            if norm <= tol:
                return st, out, flux, face_flux, iterations, pieces[0]["up"]
            if iterations >= max_iter:
                raise StepFailed(f"hydraulics: Newton did not converge in {max_iter} iterations "
                                 f"(residual {norm:.3g} of the pore mass, dt {dt:.3g} s)")
            if norm > 0.1 * previous:  # slow: the full Jacobian, refactorised at this iterate
                full, lu = True, None
            row_scale = 1.0 / np.maximum(pore_mass + round_off * size, 1e-300)  # the norm's, per row
            target = max(_KRYLOV_FLOOR * tol, _KRYLOV_FORCING * norm)
            if full:
                delta, lu = self._newton_update(dt, n, st, pieces, R, lu, True, (row_scale, target))
            else:
                # the pressure solve's stop tied to the tolerance: the linear error it leaves, a
                # fraction rtol of the update, may be 1/100 of the residual the step must reach
                rtol = max(REUSE_RTOL, min(_PRESSURE_RTOL_MAX, _PRESSURE_FORCING * tol / norm))
                delta, direction = self._piece_update(dt, n, st, T, x_old, R, pieces, direction, rtol,
                                                      _FLIP_SHARE * tol / row_scale)

            def merit(trial):
                """The scaled residual norm of a trial state, and its fluxes (the next iteration's)."""
                trial_fluxes = self._fluxes(trial, T, jacobian=True, slopes=False)
                o, sz = trial_fluxes[0], trial_fluxes[3]
                r = _interleave(*trial["m"]) - x_old + dt * o
                return float(np.max(np.abs(r) / np.maximum(pore_mass + round_off * sz, 1e-300))), trial_fluxes

            y, st, fluxes = self._damped(y, delta, V, T, dt, merit, norm, (st["rq"], st["rp"]))
            previous = norm
            iterations += 1

    #: re-linearisations per Newton update on the upwind sides that update predicts
    #: (:meth:`_piece_update`; 0: off, every update on the iterate's own sides)
    piece_passes = 2

    def _piece_update(self, dt, n, st, T, x_old, R, pieces, direction, rtol=None, allowed=None):
        r"""The pressure-system Newton update (:meth:`_newton_update`) of the flux piece whose upwind
        sides are those of the new iterate, and those sides: ``(delta, direction)``.

        A channel's flux :math:`F_k = G_k(y_u)\,(P_i - P_j)` is continuous but only piecewise smooth
        in y: the upwind pore u switches where :math:`P_i = P_j`. Newton linearises the piece of the
        sides ``direction`` (bool per channel, i upwind; the iterate's own if None): the residual and
        Jacobian of that piece at the iterate, :math:`R_d(y) = R(y) + \Delta t \sum_{c\,\text{switched}}
        \pm (G_k(y_{u'}) - G_k(y_u))(P_i - P_j)` (no density evaluation: both pores' states are
        known). If the update changes the sign of :math:`P_i - P_j` on a channel, the update is
        recomputed on the piece of the new signs (up to :attr:`piece_passes` times; until the signs
        no longer change). The convergence test always uses the true residual R, so the answer is
        the same to the tolerance; only the path changes.

        Why this gives one iteration per millisecond step (measured on the heat bar, the §4
        cooling at 3.5 s, 1e-3 s steps): the network is near equilibrium, neighbouring pores differ
        by ~1e-5 Pa, while the start's pressure error (the last step's converged iterate carried
        over, amplified by :math:`\Delta t/\tau`) is ~0.1 Pa, so a Newton update flips the sign of
        :math:`P_i - P_j` on ~7,000 of 26,605 channels. Linearised on the old sides, each flipped
        channel leaves the error :math:`\Delta t\,(G(y_{u'}) - G(y_u))(P_i - P_j)^{new}`, first order
        in the neighbours' state difference: it was the whole of the first iterate's residual
        (1-3e-10 of the pore mass from 3e-5-1e-4, against the tolerance 1e-10; the linear solve to
        1e-11 and the exact full Jacobian left it unchanged, so the upwind-slope terms the pressure
        system drops are not what limits it, and it fell as :math:`\theta^2` along the update's
        direction, from the flips). On the new sides the remainder is the smooth second-order term,
        and the first iterate converges. The last step's converged sides are where the flow goes now
        (flow directions persist from step to step), so the first linearisation is usually already
        on the right piece and no second solve is needed.

        ``allowed`` (2V,) [kg]: the residual the flipped channels may leave per row; if their
        error :math:`\Delta t\,(G(y_{u'}) - G(y_u))(P_i - P_j)^{new}`, evaluated at the iterate
        (:meth:`_flip_error`, no re-linearisation), is within it everywhere, the update is kept
        (early in a cooling most steps flip a few channels whose error is far below the
        tolerance)."""
        up = pieces[0]["up"]
        if self.piece_passes == 0:  # off: the iterate's own sides, as a plain pressure-system update
            return self._newton_update(dt, n, st, pieces, R, None, False, rtol=rtol)[0], up
        used = up if direction is None else direction
        if direction is not None and not np.array_equal(direction, up):
            R, pieces = self._piece_residual(dt, st, T, x_old, direction)
        delta, _ = self._newton_update(dt, n, st, pieces, R, None, False, rtol=rtol)
        for _ in range(self.piece_passes):
            P_new = st["P"] - delta[0::2]
            natural = P_new[self._i] >= P_new[self._j]
            if np.array_equal(natural, used):
                break
            if allowed is not None and np.all(self._flip_error(dt, n, st, pieces, used, natural, P_new) <= allowed):
                used = natural
                break
            self.piece_relinearisations += 1
            used = natural
            R, pieces = self._piece_residual(dt, st, T, x_old, used)
            delta, _ = self._newton_update(dt, n, st, pieces, R, None, False, rtol=rtol)
        return delta, used

    def _flip_error(self, dt, n, st, pieces, used, natural, P_new):
        r"""Per row (2V,) [kg], :math:`|\Delta t \sum_c \pm (G_k(y_{u'}) - G_k(y_u))(P_i - P_j)^{new}|`
        over the channels whose upwind side ``natural`` at the updated pressures ``P_new`` is not the
        side ``used`` by the linearisation: the residual those channels leave at the new iterate,
        to first order (:meth:`_piece_update`); conductances at the iterate ``st``."""
        f = np.flatnonzero(natural != used)
        i, j = self._i[f], self._j[f]
        new, old = np.where(natural[f], i, j), np.where(natural[f], j, i)
        mu_q, mu_p = pieces[0]["mu"]
        a, rho = st["a"], st["rho"]
        h, b, L = self._h[f], self._b[f], self._L[f]
        k_new = two_layer_conductances(h, b, L, a[new], mu_q[new], mu_p[new])
        k_old = two_layer_conductances(h, b, L, a[old], mu_q[old], mu_p[old])
        dp = P_new[i] - P_new[j]
        error = np.empty(2 * n)
        for k in (0, 1):
            e = dt * (rho[k, new] * k_new[k] - rho[k, old] * k_old[k]) * dp
            error[k::2] = np.bincount(i, e, n) - np.bincount(j, e, n)
        return np.abs(error)

    def _piece_residual(self, dt, st, T, x_old, direction):
        """The residual and Jacobian pieces at the pore state ``st`` of the flux piece with upwind
        sides ``direction`` (bool per channel, i upwind; :meth:`_piece_update`)."""
        out, _, _, _, pieces = self._fluxes(st, T, jacobian=True, direction=np.where(direction, 1, -1).astype(np.int8),
                                            slopes=False)
        return _interleave(*st["m"]) - x_old + dt * out, pieces

    def _newton_update(self, dt, n, st, pieces, R, lu, full, krylov=None, rtol=None):
        """The Newton update for the residual ``R``: with the full Jacobian (``full``: its LU ``lu``
        if given, else GMRES preconditioned by the pressure system (:meth:`_krylov_update`, with
        ``krylov`` = (row scale, target)), else its fresh LU, then reused) or the pressure-only
        matrix of :func:`pressure_newton_update` (its factorisation kept for reuse; ``rtol`` its
        GMRES stop on a reused factorisation, the solver's default if None). Returns
        ``(delta, lu)``."""
        try:
            if full:
                delta = None
                if lu is None:
                    self._channel_slopes(pieces[0])
                    J = jacobian(dt, n, st["dm"], *pieces, pattern=self._jacobian_pattern())
                    if krylov is not None:
                        delta = self._krylov_update(dt, n, st, pieces, R, J, *krylov)
                    if delta is None:
                        lu = splu(J)
                        self.factorisations += 1
                if delta is None:
                    delta = lu.solve(R)
            else:
                reuse = self._pressure_factor
                delta, self._pressure_factor = pressure_newton_update(dt, n, st["rq"], st["rp"], st["dm"], pieces[0],
                                                                      pieces[1], R, reuse=reuse,
                                                                      pattern=self._pressure_pattern(), rtol=rtol)
                self.pressure_solves += 1
                self.pressure_factorisations += self._pressure_factor is not reuse
        except RuntimeError as err:  # an exactly singular matrix
            raise StepFailed(f"hydraulics: singular Newton matrix ({err}), dt {dt:.3g} s") from None
        if not np.all(np.isfinite(delta)):
            raise StepFailed(f"hydraulics: non-finite Newton update at pore {_first_bad(delta) // 2} (dt {dt:.3g} s)")
        return delta, lu

    def _krylov_update(self, dt, n, st, pieces, R, J, row_scale, target):
        r"""The full-Jacobian Newton update by GMRES (``_KRYLOV_ITERATIONS`` at most) on the row-scaled
        system :math:`(D J) \delta = D R` (D = ``row_scale``, the Newton norm's per-row scale),
        right-preconditioned by the pressure-system update
        (:func:`.implicit_two_phase_algebra.pressure_preconditioner`: the kept pressure LU and the
        parts' coarse correction): the pressure system carries the stiff, elliptic part and GMRES the
        upwind terms it omits, at a few pressure solves instead of a factorisation of the 2V x 2V
        Jacobian. Stops at a scaled residual ``target`` (2-norm, which bounds the Newton norm's max);
        None if it does not get there."""
        pattern = self._pressure_pattern()
        operator, factor = pressure_preconditioner(dt, n, st["rq"], st["rp"], st["dm"], pieces[0], pieces[1],
                                                   self._pressure_factor, pattern)
        if factor is not self._pressure_factor:
            self._pressure_factor = factor
            self.pressure_factorisations += 1
        b = row_scale * R
        beta = float(_norm(np.ascontiguousarray(b, dtype=np.float64)))
        if beta == 0.0:
            return np.zeros(2 * n)
        columns = self._jacobian_pattern().columns
        scaled = sparse.csc_matrix((J.data * row_scale[J.indices], J.indices, J.indptr), shape=J.shape)
        norm_a = float(np.bincount(columns, np.abs(scaled.data), J.shape[1]).max())
        delta = _preconditioned_gmres(scaled, b, lambda v: operator(v / row_scale), min(target / beta, 0.1),
                                      _KRYLOV_ITERATIONS, norm_a)  # right-preconditioned: delta itself
        if delta is not None:
            self.krylov_solves += 1
        return delta

    def _flux_form_masses(self, dt, V, T, x_new, allowed_negative, st):
        """The flux-form masses ``x_new`` = x_old - dt * outflow (every channel flux leaves one pore
        and enters the other), with round-off negatives down to ``-allowed_negative`` [kg] set to 0,
        and their pore state, split from the converged iterate's state ``st`` (:meth:`_pore_state`;
        :func:`.implicit_two_phase_state.finish_split`): ``(x_new, clipped mass [kg], (P, alpha,
        rho_q, rho_p))``."""
        negative = x_new < 0.0
        if np.any(x_new[negative] < -allowed_negative[negative]):
            k = int(np.flatnonzero(negative & (x_new < -allowed_negative))[0])
            raise StepFailed(f"hydraulics: the {'liquid' if k % 2 == 0 else 'gas'} mass of pore {k // 2} turns negative "
                             f"({x_new[k]:.3g} kg) in the step of {dt:.3g} s")
        clipped = float(-x_new[negative].sum())
        x_new[negative] = 0.0
        try:
            P, a, rq, rp = finish_split(self.liquid, self.gas, x_new[0::2], x_new[1::2], V, T, st["P"], st["rq"],
                                        st["rp"], st["c2"][0], st["c2"][1])
        except (ValueError, RuntimeError) as err:
            raise StepFailed(f"hydraulics: no pore state for the new masses ({err})") from None
        if not np.all(np.isfinite(P) & np.isfinite(a)):
            raise StepFailed(f"hydraulics: non-finite pressure at pore {_first_bad(P + a)} after the step of {dt:.3g} s")
        return x_new, clipped, (P, a, rq, rp)

    def _damped(self, y, delta, V, T, dt, merit, current, guess=None):
        """``y - theta delta`` with the liquid fraction kept in [0, 1], and its pore state: theta
        halved until every phase present has a density and the residual ``merit`` falls below
        ``current`` (after ``_MERIT_HALVINGS`` halvings without a fall, the best step tried).

        An update that would carry an interior fraction past 0 or 1 goes halfway to that bound
        instead (a vanishing phase approaches its bound geometrically; projecting it onto the
        bound would delete its whole mass in one iteration, and Newton then cycles between pores);
        a fraction already on a bound stays there unless the update points inside. ``merit(state)``
        gives ``(norm, fluxes)``; ``guess``: the iterate's densities (rho_q, rho_p), from which the
        trial states' are found (:meth:`_pore_state`); returns ``(y, state, fluxes)`` of the step taken."""
        theta, tries, best = 1.0, 0, None
        a = y[1::2]
        for _ in range(_LINE_SEARCH_HALVINGS):
            y_new = y - theta * delta
            b = y_new[1::2]
            y_new[1::2] = np.where(b > 1.0, np.where(a < 1.0, 0.5 * (a + 1.0), 1.0),
                                   np.where(b < 0.0, np.where(a > 0.0, 0.5 * a, 0.0), b))
            st = self._pore_state(y_new, V, T, guess=guess)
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


def _density(model, P, T, guess=None):
    """``model.density(P, T)`` [kg/m^3], by ``model.density_near(P, T, guess)`` where the model has it
    and a guess is given (a Peng–Robinson fluid: the cubic solved from the nearby densities
    ``guess``, the same values to a few ulps at ~1/3 of the cost, :func:`solvers.fluids.peng_robinson.peng_robinson_density_near`)."""
    near = getattr(model, "density_near", None)
    if guess is None or near is None:
        return model.density(P, T)
    return near(P, T, guess)


def _interleave(a, b):
    out = np.empty(2 * len(a))
    out[0::2], out[1::2] = a, b
    return out


def _first_bad(values) -> int:
    bad = np.flatnonzero(~np.isfinite(values))
    return int(bad[0]) if len(bad) else -1
