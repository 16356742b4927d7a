"""Acceleration of the implicit scheme's fixed-point iteration ``x_{k+1} = update(x_k, H(x_k))``.

``x`` is the iterate of the coupling fields at the end of the macro step (every field's values
concatenated), ``H(x)`` what the components publish when they read ``x``, ``r = H(x) − x`` the
residual. The three methods follow preCICE's (src/acceleration/: ConstantRelaxation, Aitken,
IQN-ILS; Degroote et al. 2009, Uekermann 2016), written here for one process:

- **none**: plain fixed point, ``x_{k+1} = H(x_k)``;
- **aitken**: dynamic relaxation ``x_{k+1} = x_k + ω_k r_k`` with
  ``ω_k = −ω_{k−1} (r_{k−1} · Δr_k) / (Δr_k · Δr_k)``, ``Δr_k = r_k − r_{k−1}``; the first iteration
  of a macro step uses ``sign(ω) min(ω_0, |ω|)`` with ω from the previous step (preCICE's rule);
- **iqn-ils**: interface quasi-Newton, inverse Jacobian by least squares. The columns
  ``V = [Δr_i]`` and ``W = [ΔH_i]`` of the iteration's differences (newest first) give
  ``c = argmin ‖V c + r_k‖`` (by QR of ``V``) and ``x_{k+1} = H(x_k) + W c``; the first iteration
  is a relaxation by ω_0. Columns whose QR diagonal falls below ``singularity_limit`` times
  their norm are dropped (preCICE's QR2 filter criterion; limit 1e-2); at most ``max_columns`` are kept; none are
  reused from earlier macro steps.

Dot products and least squares are weighted per field by ``1 / ‖H_f‖`` of the macro step's first
iteration (preCICE's value preconditioner), so that fields of different units count alike.
"""

from __future__ import annotations

import numpy as np


class NoAcceleration:
    """Plain fixed point: ``x_{k+1} = H(x_k)``."""

    name = "none"

    def start(self, state: dict) -> None:
        pass

    def update(self, x: np.ndarray, h: np.ndarray, weight: np.ndarray) -> np.ndarray:
        return h.copy()

    def finish(self, state: dict) -> None:
        pass


class AitkenAcceleration:
    """Aitken's dynamic relaxation (module docstring); ω carried across macro steps in ``state``."""

    name = "aitken"

    def __init__(self, relaxation: float = 0.5):
        self.initial = float(relaxation)
        self.omega = self.initial
        self.previous = None

    def start(self, state: dict) -> None:
        self.omega = float(state.get("aitken.omega", self.initial))
        self.previous = None

    def update(self, x, h, weight):
        r = h - x
        if self.previous is None:
            self.omega = float(np.copysign(min(self.initial, abs(self.omega)), self.omega))
        else:
            dr = (r - self.previous) * weight
            den = float(dr @ dr)
            if den > 0:
                self.omega = -self.omega * float((self.previous * weight) @ dr) / den
        self.previous = r
        return x + self.omega * r

    def finish(self, state: dict) -> None:
        state["aitken.omega"] = self.omega


class IQNILSAcceleration:
    """Interface quasi-Newton with an inverse Jacobian from least squares (module docstring)."""

    name = "iqn-ils"

    def __init__(self, relaxation: float = 0.5, max_columns: int = 100, singularity_limit: float = 1e-2):
        self.relaxation = float(relaxation)
        self.max_columns = int(max_columns)
        self.singularity_limit = float(singularity_limit)
        self.start({})

    def start(self, state: dict) -> None:
        self.V, self.W = [], []
        self.r_old = self.h_old = None

    def update(self, x, h, weight):
        r = h - x
        if self.r_old is None:
            self.r_old, self.h_old = r, h.copy()
            return x + self.relaxation * r
        self.V.insert(0, r - self.r_old)
        self.W.insert(0, h - self.h_old)
        self.r_old, self.h_old = r, h.copy()
        limit = min(self.max_columns, len(r))
        del self.V[limit:], self.W[limit:]
        c, keep = least_squares_filtered(np.column_stack(self.V) * weight[:, None], -r * weight, self.singularity_limit)
        self.V = [self.V[i] for i in keep]
        self.W = [self.W[i] for i in keep]
        if not keep:
            return x + self.relaxation * r
        return h + np.column_stack(self.W) @ c

    def finish(self, state: dict) -> None:
        pass


def least_squares_filtered(V: np.ndarray, b: np.ndarray, limit: float) -> tuple[np.ndarray, list[int]]:
    """``c = argmin ‖V c − b‖`` by QR, dropping columns (oldest first among the offending ones)
    whose ``|R_ii| < limit · ‖V_i‖`` (nearly dependent on newer columns: preCICE's QR2 filter);
    returns ``c`` for the kept columns and their indices."""
    keep = list(range(V.shape[1]))
    while keep:
        q, rr = np.linalg.qr(V[:, keep])
        norms = np.linalg.norm(V[:, keep], axis=0)
        bad = [j for j in range(len(keep)) if abs(rr[j, j]) < limit * max(norms[j], 1e-300) or norms[j] == 0]
        if not bad:
            from scipy.linalg import solve_triangular

            return solve_triangular(rr, q.T @ b), keep
        del keep[bad[-1]]
    return np.zeros(0), keep


def make_acceleration(name: str, relaxation: float = 0.5):
    """The acceleration called ``name`` (``none``, ``aitken``, ``iqn-ils``)."""
    if name == "none":
        return NoAcceleration()
    if name == "aitken":
        return AitkenAcceleration(relaxation)
    if name == "iqn-ils":
        return IQNILSAcceleration(relaxation)
    raise ValueError(f"coupling.acceleration = {name!r}: unknown; allowed: none, aitken, iqn-ils")
