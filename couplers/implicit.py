"""Implicit coupling: fixed-point iterations per macro step over declared coupling fields.

Per macro step [t, t + Δt], with the coupling fields' values at t + Δt as the unknown ``x``:

1. ``x_0`` = their values at t (constant extrapolation);
2. iteration k: every component is restored to its state at t (the mesh, the fields and the
   scheme's state too), the store holds ``x_k`` for the coupling fields and the values of t for
   the other fields; every component receives from that store, sub-cycles over Δt and publishes:
   ``H(x_k)``. (This is preCICE's parallel-implicit scheme; its first iteration is Jacobi.)
3. convergence when, for every coupling field f, ``‖H_f(x_k) − x_{k,f}‖₂ ≤ tolerance · ‖H_f(x_k)‖₂``
   (preCICE's relative convergence measure); the macro step ends with the components' state of
   that iteration. Else ``x_{k+1}`` from the acceleration (:mod:`couplers.acceleration`) and again,
   at most ``max_iterations`` times; then :class:`~cosim.component.StepFailed` (an adaptive
   coupler retries with half the step).

At convergence the components have read, for every coupling field, the value it takes at the
end of the step: the monolithic implicit coupling (the backward-Euler coupling for components
that integrate implicitly). The iterations of each macro step are recorded in its StepRecord;
sub-steps and wall time are summed over the iterations.
"""

from __future__ import annotations

import numpy as np

from cosim.component import StepFailed

from couplers.acceleration import make_acceleration
from couplers.base import Coupler, FrozenFields, StepRecord
from couplers.options import coupler_options


class ImplicitCoupler(Coupler):
    """Fixed-point implicit coupling (module docstring; base :class:`couplers.base.Coupler`).

    ``coupling_fields``: the iterated fields; default every field written by one component and
    read by another. ``tolerance`` (> 0), ``max_iterations`` (>= 1), ``acceleration`` (``none``,
    ``aitken``, ``iqn-ils``) and its first-iteration ``relaxation``.
    """

    scheme = "implicit"

    def __init__(self, components, *, tolerance: float = 1e-6, max_iterations: int = 50, acceleration: str = "iqn-ils",
                 relaxation: float = 0.5, coupling_fields=None, **kwargs):
        super().__init__(components, **kwargs)
        if not tolerance > 0:
            raise ValueError(f"coupling.tolerance = {tolerance}: must be positive")
        if not max_iterations >= 1:
            raise ValueError(f"coupling.max_iterations = {max_iterations}: must be at least 1")
        writer = {name: c.name for c in self.components for name in c.writes}
        if coupling_fields is None:
            coupling_fields = sorted(name for c in self.components for name in c.reads
                                     if name in writer and writer[name] != c.name)
        for name in coupling_fields:
            if name not in writer:
                raise ValueError(f"coupling.coupling_fields: {name} is written by no component of this scene "
                                 f"(written: {', '.join(sorted(writer))})")
        self.coupling_fields = list(dict.fromkeys(coupling_fields))
        self.tolerance = float(tolerance)
        self.max_iterations = int(max_iterations)
        self.acceleration = make_acceleration(acceleration, relaxation)
        self.last_residuals: dict[str, float] = {}

    def _gather(self) -> tuple[np.ndarray, list[tuple[str, slice, tuple]]]:
        parts, layout, offset = [], [], 0
        for name in self.coupling_fields:
            value = np.asarray(self.fields[name], dtype=np.float64)
            parts.append(value.ravel())
            layout.append((name, slice(offset, offset + value.size), value.shape))
            offset += value.size
        return (np.concatenate(parts) if parts else np.zeros(0)), layout

    def _scatter(self, x: np.ndarray, layout) -> None:
        for name, sl, shape in layout:
            self.fields[name] = x[sl].reshape(shape)

    def _macro_step(self, dt: float, record: StepRecord) -> None:
        if not self.coupling_fields:  # nothing to iterate: one Jacobi pass
            source = FrozenFields(self.fields, self.read_fields)
            for comp in self.components:
                self._component_step(comp, dt, record, source=source)
            return
        start = self._snapshot()
        x, layout = self._gather()
        self.acceleration.start(self.scheme_state)
        weight = None
        for k in range(1, self.max_iterations + 1):
            if k > 1:
                self._restore(start)
                self._scatter(x, layout)
            source = FrozenFields(self.fields, self.read_fields)  # x_k for the coupling fields, the values of t for the others
            for comp in self.components:
                self._component_step(comp, dt, record, source=source)
            h, _ = self._gather()
            residuals = {}
            for name, sl, _ in layout:
                norm = float(np.linalg.norm(h[sl]))
                residuals[name] = float(np.linalg.norm(h[sl] - x[sl])) / norm if norm > 0 else float(np.linalg.norm(h[sl] - x[sl]))
            self.last_residuals = residuals
            if all(r <= self.tolerance for r in residuals.values()):
                record.iterations = k
                state = self.scheme_state
                self.acceleration.finish(state)
                return
            if weight is None:  # value preconditioner, from the first iteration
                weight = np.empty_like(h)
                for name, sl, _ in layout:
                    norm = float(np.linalg.norm(h[sl]))
                    weight[sl] = 1.0 / norm if norm > 0 else 1.0
            x = self.acceleration.update(x, h, weight)
        worst = max(residuals, key=residuals.get)
        raise StepFailed(f"coupling.implicit: not converged in {self.max_iterations} iterations at t = {self.time:.6g} s "
                         f"(relative residual of {worst} {residuals[worst]:.3g} > tolerance {self.tolerance:.3g})")


def create_implicit(components, *, scene, mesh=None, prescribed=None, particle_count=None, remesher=None):
    """Implicit coupling: fixed-point iterations per macro step (none, Aitken or IQN-ILS acceleration)."""
    extra = {}
    if scene is not None:
        c = scene.coupling
        extra = {"tolerance": c.tolerance, "max_iterations": c.max_iterations, "acceleration": c.acceleration,
                 "relaxation": c.relaxation, "coupling_fields": c.coupling_fields}
    return ImplicitCoupler(components, mesh=mesh, prescribed=prescribed, particle_count=particle_count,
                           remesher=remesher, **coupler_options(scene, components), **extra)
