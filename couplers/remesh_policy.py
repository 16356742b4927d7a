"""When the coupler rebuilds the moving mesh (``[mesh.remesh]``): before cells invert, and when bonds break.

The mesh's nodes ride on their particles, so cells deform with the packing. Every cell's volume
ratio ``q = V / V_built`` is watched at the end of each macro step:

- **quality**: remesh when ``min q < quality`` or any cell has inverted (``V <= 0``);
- **before inversion, from the trend**: each cell's ratio is extrapolated linearly over the next
  macro step from its change over the last one, ``q_next = q + (q - q_prev) · dt_next / dt``
  (``dt_next``: the coupler's current macro step); remesh now when ``min q_next < quality``. A
  cell shrinking steadily is thus rebuilt one step before it would cross the threshold (and
  before it could invert), whatever the threshold;
- **on bond breaks** (``on_bond_break``): remesh when the number of broken bonds in ``bond.state``
  has grown since the last remesh, so that a crack opening between two spheres gets fluid cells;
  at most once per ``min_interval`` [s] (quality remeshes are never delayed).

- **kept across a retry**: when an adaptive step remeshed for the cells' quality (or its prediction)
  and then failed later in the step (a component after the motion refused it), the retry, shorter,
  remeshes at the same point too (``scheme_state["remesh.kept"]``, the refused step's reason): the
  longer step saw the cells degrade within its horizon, and a shorter retry's own prediction may
  not (its motion and horizon are shorter), so it would go on with the cells the longer step had
  to rebuild. Without it the §4 flux bar's 0.25 s step at 3.90 s remeshed (ratio predicted to
  fall to -0.319), failed in the hydraulics on the new mesh (singular Newton matrix), and its
  0.125 s retry kept the old mesh (its own prediction 0.035 > 0.001): a sealed pore (one fluid
  cell, 13% gas) lost 20% of its volume in that step on the old cells, went to alpha = 0.9997 and
  651 MPa, and the next step broke 583 bonds. A remesh resets that (the pore network remaps the
  intensive state, and the new cells start with no volume rate).

A motion that inverts a cell within one step cannot be seen coming; an adaptive coupler treats it
as a failed step and retries smaller (``couplers.base.Coupler._maybe_remesh``), which limits the
motion per step. A motion that does not shrink with the step (a quasi-static packing snapping to a
new equilibrium when a bond breaks) is recognised there by its inverted volume not falling in
proportion to the step; that step is accepted and the mesh rebuilt at its end ("cells inverted").

The policy's memory (the last ratios, broken-bond count and remesh time) lives in the coupler's
``scheme_state`` under ``remesh.*`` keys, so that a checkpoint keeps it.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numba import njit


@njit(cache=True)
def _ratio_trend(volumes, built, previous, factor, trend):
    """One pass over the cells: ``(q, min(1, min q), cells with V <= 0, min(1, min q_next))`` with
    ``q = V / max(V_built, 1e-300)`` (:meth:`RemeshPolicy.ratios`) and, if ``trend``,
    ``q_next = q + (q - q_prev) factor`` (``previous`` = q_prev; the numpy expressions, operation for operation)."""
    n = volumes.shape[0]
    q = np.empty(n)
    q_min = 1.0
    predicted_min = 1.0
    inverted = 0
    for m in range(n):
        q[m] = volumes[m] / max(built[m], 1e-300)
        if volumes[m] <= 0.0:
            inverted += 1
        if q[m] < q_min:
            q_min = q[m]
        if trend:
            predicted = q[m] + (q[m] - previous[m]) * factor
            if predicted < predicted_min:
                predicted_min = predicted
    return q, q_min, inverted, predicted_min


@dataclass
class RemeshPolicy:
    """``quality`` in (0, 1): smallest allowed V / V_built; ``on_bond_break``; ``min_interval`` [s]."""

    quality: float = 0.2
    on_bond_break: bool = True
    min_interval: float = 0.0
    predict: bool = True

    def __post_init__(self):
        if not 0 < self.quality < 1:
            raise ValueError(f"mesh.remesh.quality = {self.quality}: must lie in (0, 1)")
        if not self.min_interval >= 0:
            raise ValueError(f"mesh.remesh.min_interval = {self.min_interval}: must be >= 0 s")

    @staticmethod
    def _broken(coupler) -> int:
        state = coupler.fields.get("bond.state")
        return 0 if state is None else int(np.count_nonzero(np.asarray(state) != 0))

    def start(self, coupler) -> None:
        """Remember the state after the initial exchange (no remesh yet: none is waited for)."""
        self.remeshed(coupler, -np.inf)

    def remeshed(self, coupler, now: float) -> None:
        """Remember the state after a remesh at time ``now`` [s]."""
        s = coupler.scheme_state
        s["remesh.last_time"] = float(now)
        s.pop("remesh.kept", None)  # done
        s["remesh.broken_bonds"] = self._broken(coupler)
        s.setdefault("remesh.reason", "")  # why the last remesh happened (kept for the record)
        if coupler.mesh is not None:
            s["remesh.ratio"] = self.ratios(coupler.mesh)

    @staticmethod
    def ratios(mesh) -> np.ndarray:
        return mesh.volumes / np.maximum(mesh.built_volumes, 1e-300)

    def should_remesh(self, coupler, dt: float, now: float) -> bool:
        """Whether to remesh now, at the end ``now`` [s] of a macro step of ``dt`` [s]; the reason goes to
        ``scheme_state["remesh.reason"]`` and the trend memory is updated."""
        s = coupler.scheme_state
        previous = s.get("remesh.ratio")
        mesh = coupler.mesh
        trend = self.predict and previous is not None and len(previous) == len(mesh.volumes) and dt > 0
        q, q_min, inverted, predicted_min = _ratio_trend(
            np.ascontiguousarray(mesh.volumes, dtype=np.float64), np.ascontiguousarray(mesh.built_volumes, dtype=np.float64),
            np.ascontiguousarray(previous if trend else mesh.volumes, dtype=np.float64),
            float(coupler.dt / dt) if trend else 0.0, trend)
        s["remesh.ratio"] = q
        reason = ""
        if inverted:
            reason = f"{inverted} cells inverted"
        elif q_min < self.quality:
            reason = f"cell volume ratio {q_min:.3g} < quality {self.quality}"
        elif trend and predicted_min < self.quality:
            reason = f"cell volume ratio predicted to fall to {predicted_min:.3g} < quality {self.quality} next step"
        if not reason and s.get("remesh.kept"):
            reason = f"kept from the refused longer step: {s['remesh.kept']}"
        if not reason and self.on_bond_break:
            broken = self._broken(coupler)
            waited = now - s.get("remesh.last_time", -np.inf) >= self.min_interval * (1 - 1e-12)
            if broken > s.get("remesh.broken_bonds", 0) and waited:
                reason = f"{broken - s.get('remesh.broken_bonds', 0)} bonds broke"
        s["remesh.reason"] = reason
        return bool(reason)

    def keep(self, coupler, reason: str) -> None:
        """A step that remeshed for ``reason`` was refused after the remesh and rolled back: unless the
        reason was bond breaks (the retry breaks its own), its retry remeshes at the same point."""
        if reason and not reason.endswith("bonds broke"):
            coupler.scheme_state["remesh.kept"] = reason.removeprefix("kept from the refused longer step: ")
