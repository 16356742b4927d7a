r"""Newton's predicted start for the implicit two-phase network: the last step's flow change of the
pore state, extrapolated in time.

A step from :math:`t^n` to :math:`t^{n+1}` starts (without a predictor) at
:math:`y_0^{n+1} = (P, \alpha)` of the old masses in the new volumes at the new temperatures
(the split of :mod:`.implicit_two_phase_state`, itself started from the temperature-predicted
pressure); the step's solution is :math:`y^{n+1} = y_0^{n+1} + d^{n+1}`, where :math:`d^{n+1}`
is what the channels' flow does to the pore state over the step: :math:`d^{n+1} = \Delta t_{n+1}
\,\dot y_{flow}(t^{n+1}) + O(\Delta t^2)`. With :math:`y_*^n` the last step's converged Newton
iterate and :math:`y^n` the state it left (the split of the flux-form masses), the predictor is

.. math:: y_{guess}^{n+1} = y_0^{n+1} + (y_*^n - y^n) + \frac{\Delta t_{n+1}}{\Delta t_n}\, d^n,
          \qquad d^n = y_*^n - y_0^n,

the temperature-predicted start, moved from the state to the converged iterate, plus the last
step's flow change scaled to this step: the brief form :math:`x^n + (x^n - x^{n-1})\,\Delta
t_{n+1}/\Delta t_n`, with the thermal part, which the start already carries at the new
temperatures, taken out so that it is not counted twice.

Why it helps. (1) Smoothness: for a smooth evolution :math:`\dot y_{flow}(t^{n+1}) - \dot
y_{flow}(t^n) = O(\Delta t)`, so :math:`y^{n+1} - y_{guess}^{n+1} = \Delta t_{n+1}\,[\dot
y_{flow}(t^{n+1}) - \dot y_{flow}(t^n)] + O(\Delta t^2) = O(\Delta t^2)`, while the unpredicted
start is off by all of :math:`d^{n+1} = O(\Delta t)`. Newton's update is not exact: it solves the
pressure system, whose matrix :math:`\tilde J` drops the upwind conductances' derivatives, so one
iteration maps an error :math:`e` to :math:`(I - \tilde J^{-1} J)\,e + O(e^2)`, a contraction by
a factor :math:`\kappa` (the dropped terms' weight, :math:`\propto (P_i - P_j)`, growing as the
cooling builds pressure differences). From the old state the first iterate's error is
:math:`\kappa\, O(\Delta t)`; from the predictor :math:`\kappa\, O(\Delta t^2)`. (2) The offset
:math:`y_*^n - y^n`: the flux-form masses differ from :math:`m(y_*^n)` by Newton's residual (up
to ``newton_tolerance`` of the pore's mass), so the state's pressures carry a noise of that
residual over the pore's capacitance, which the next step's fluxes multiply by :math:`\Delta
t/\tau` (:math:`\tau` ~ 3e-12 s): a start at the state has a residual of ~1e-4 of the pore mass
whatever the predictor; started at the converged iterate instead, that noise is gone. Measured
on the heat bar at 1e-3 s steps (``benchmarks/bench_vpn_two_phase.py``): the first iterate's
residual falls tenfold with both (2e-11 instead of 2e-10 of the pore mass after 0.3 s), and the
steps take one iteration instead of 1.52 over the first 0.3 s. The limit: the prediction error
that remains is not the :math:`O(\Delta t^2)` term (~1e-5 of :math:`d`) but the last iterate's own
Newton error (~1e-2 of :math:`d`), which the inexact update leaves :math:`\propto \kappa`; so the
first iterate's residual still grows with the pressure differences and reaches the tolerance
after ~1 s of the 17 s cooling, where steps begin to take two iterations again. (Measured since:
that residual is not the dropped upwind slopes' but the upwind sides that the first update flips
on ~1/4 of the channels of the near-equilibrium network; linearised on the new sides,
:meth:`.implicit_two_phase_newton.TwoPhaseNewton._piece_update`, with the last step's sides
recorded here as the first guess, the steps take one iteration again.) The converged
answer is the same to the tolerance (the convergence test does not depend on the start).

When it is not used (the unpredicted start instead): before the first step, after a remesh, an
``impose`` or a change of the boundary data (:meth:`reset`), when the step grows more than
``MAX_RATIO`` times over the last one (the extrapolation then multiplies the last step's error by
the ratio), when the predicted state leaves the equations of state's domain, and when Newton from
it fails (the step is then retried from the unpredicted start before it is refused). The last
change :math:`d^n`, :math:`\Delta t_n` and the last step's upwind sides are saved state (a restart
continues bit-identically).
"""

from __future__ import annotations

import numpy as np

__all__ = ["MAX_RATIO", "StepPredictor"]

#: the largest step ratio dt_{n+1} / dt_n extrapolated over (a coupler's step may double; a step
#: after a short one to hit a stop time must not amplify that short step's change)
MAX_RATIO = 4.0


class StepPredictor:
    """The last step's flow change ``change`` (interleaved (P, alpha), 2V) over ``dt`` [s] (module
    docstring); ``shift(dt)`` is the predicted change over a step of ``dt``, or None."""

    def __init__(self):
        self.reset()

    def reset(self) -> None:
        self.change, self.offset, self.dt, self.upwind = None, None, 0.0, None

    def record(self, y_start, y_iterate, y_state, dt: float, upwind=None) -> None:
        """The step of ``dt`` [s] started at ``y_start``, converged at ``y_iterate`` and left the
        state ``y_state`` (the split of its flux-form masses); ``upwind``: its channels' upwind
        sides at ``y_iterate`` (bool, i upwind)."""
        y_iterate = np.asarray(y_iterate, float)
        self.change = y_iterate - np.asarray(y_start, float)
        self.offset = y_iterate - np.asarray(y_state, float)
        self.dt = float(dt)
        self.upwind = None if upwind is None else np.array(upwind, dtype=bool)

    def direction(self, n_channels: int):
        """The last step's upwind sides (bool per channel) for Newton's first linearisation
        (:meth:`.implicit_two_phase_newton.TwoPhaseNewton._piece_update`), or None (none recorded,
        or another channel count)."""
        if self.upwind is None or len(self.upwind) != n_channels:
            return None
        return self.upwind

    def shift(self, dt: float, n: int):
        """What to add to the next step's unpredicted start for a step of ``dt`` [s] on ``n`` pores
        (the last converged iterate's offset from the state plus the scaled flow change), or None."""
        if self.change is None or len(self.change) != 2 * n or not (0.0 < dt <= MAX_RATIO * self.dt):
            return None
        return self.offset + self.change * (dt / self.dt)

    def as_data(self) -> dict:
        return {"predictor_change": None if self.change is None else np.copy(self.change),
                "predictor_offset": None if self.offset is None else np.copy(self.offset), "predictor_dt": self.dt,
                "predictor_upwind": None if self.upwind is None else np.copy(self.upwind)}

    def load(self, state) -> None:
        change, offset = state.get("predictor_change"), state.get("predictor_offset")
        if change is None or offset is None:
            self.reset()
            return
        self.change, self.offset, self.dt = np.copy(change), np.copy(offset), float(state["predictor_dt"])
        upwind = state.get("predictor_upwind")
        self.upwind = None if upwind is None else np.array(upwind, dtype=bool)
