r"""Newton's predicted start for the implicit two-phase network: the last step's flow change of the
pore state, extrapolated in time.

A step from :math:`t^n` to :math:`t^{n+1}` starts (without a predictor) at
:math:`y_0^{n+1} = (P, \alpha)` of the old masses in the new volumes at the new temperatures
(the split of :mod:`.implicit_two_phase_state`, itself started from the temperature-predicted
pressure); the step's solution is :math:`y^{n+1} = y_0^{n+1} + d^{n+1}`, where :math:`d^{n+1}`
is what the channels' flow does to the pore state over the step: :math:`d^{n+1} = \Delta t_{n+1}
\,\dot y_{flow}(t^{n+1}) + O(\Delta t^2)`. The predictor is

.. math:: y_{guess}^{n+1} = y_0^{n+1} + \frac{\Delta t_{n+1}}{\Delta t_n}\, d^n,\qquad
          d^n = y^n - y_0^n,

the temperature-predicted start plus the last step's flow change scaled to this step (the
brief's :math:`x^n + (x^n - x^{n-1})\,\Delta t_{n+1}/\Delta t_n` with the thermal part, which
the start already carries at the new temperatures, taken out so that it is not counted twice).

Why it helps. For a smooth evolution :math:`\dot y_{flow}(t^{n+1}) - \dot y_{flow}(t^n) =
O(\Delta t)`, so :math:`y^{n+1} - y_{guess}^{n+1} = \Delta t_{n+1}\,[\dot y_{flow}(t^{n+1}) -
\dot y_{flow}(t^n)] + O(\Delta t^2) = O(\Delta t^2)`, while the unpredicted start is off by all of
:math:`d^{n+1} = O(\Delta t)`. Newton's update here is not exact: it solves the pressure system,
whose matrix :math:`\tilde J` drops the upwind conductances' derivatives, so one iteration maps
an error :math:`e` to :math:`(I - \tilde J^{-1} J)\,e + O(e^2)`, a contraction by a fixed factor
:math:`\kappa` (the dropped terms' weight, growing as the cooling builds pressure differences).
From the old state the first iterate's error is :math:`\kappa\, O(\Delta t)`; from the predictor
it is :math:`\kappa\, O(\Delta t^2)`, smaller by a further factor ~ :math:`\Delta t\,|\ddot
y|/|\dot y|`, i.e. by the step over the evolution's time scale (seconds for the 17 s cooling
against millisecond steps). So the first iterate meets the unchanged ``newton_tolerance`` where
from the old state it needed a second iteration; the converged answer is the same one to that
tolerance (the convergence test does not depend on the start).

When it is not used (the unpredicted start instead): before the first step, after a remesh, an
``impose`` or a change of the boundary data (:meth:`reset`), when the step grows more than
``MAX_RATIO`` times over the last one (the extrapolation then multiplies the last step's error by
the ratio), when the predicted state leaves the equations of state's domain, and when Newton from
it fails (the step is then retried from the unpredicted start before it is refused). The last
change :math:`d^n` and :math:`\Delta t_n` are saved state (a restart continues bit-identically).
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
        self.change, self.offset, self.dt = None, None, 0.0

    def record(self, y_start, y_iterate, y_state, dt: float) -> None:
        """The step of ``dt`` [s] started at ``y_start``, converged at ``y_iterate`` and left the
        state ``y_state`` (the split of its flux-form masses)."""
        y_iterate = np.asarray(y_iterate, float)
        self.change = y_iterate - np.asarray(y_start, float)
        self.offset = y_iterate - np.asarray(y_state, float)
        self.dt = float(dt)

    def shift(self, dt: float, n: int):
        """What to add to the next step's unpredicted start for a step of ``dt`` [s] on ``n`` pores
        (the last converged iterate's offset from the state plus the scaled flow change), or None."""
        if self.change is None or len(self.change) != 2 * n or not (0.0 < dt <= MAX_RATIO * self.dt):
            return None
        return self.offset + self.change * (dt / self.dt)

    def as_data(self) -> dict:
        return {"predictor_change": None if self.change is None else np.copy(self.change),
                "predictor_offset": None if self.offset is None else np.copy(self.offset), "predictor_dt": self.dt}

    def load(self, state) -> None:
        change, offset = state.get("predictor_change"), state.get("predictor_offset")
        if change is None or offset is None:
            self.reset()
            return
        self.change, self.offset, self.dt = np.copy(change), np.copy(offset), float(state["predictor_dt"])
