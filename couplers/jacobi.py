"""Parallel (Jacobi) splitting: every component reads the fields of the start of the macro step.

``u_i(t + Δt) = φ_i(Δt; u_j(t) for j ≠ i)``: the components are independent within a macro step
(they could run concurrently), each sees the others' values of time t only; first order in Δt.
This is the first iteration of the implicit scheme (:mod:`couplers.implicit`).
"""

from __future__ import annotations

from couplers.base import Coupler, FrozenFields, StepRecord
from couplers.options import coupler_options


class JacobiCoupler(Coupler):
    """Jacobi splitting through the contract (module docstring; base :class:`couplers.base.Coupler`)."""

    scheme = "jacobi"

    def _macro_step(self, dt: float, record: StepRecord) -> None:
        start = FrozenFields(self.fields, self.read_fields)  # what every component reads: the values of t
        for comp in self.components:
            self._component_step(comp, dt, record, source=start)


def create_jacobi(components, *, scene, mesh=None, prescribed=None, particle_count=None, remesher=None):
    """Parallel (Jacobi) splitting: all components read the fields of the start of the macro step."""
    return JacobiCoupler(components, mesh=mesh, prescribed=prescribed, particle_count=particle_count,
                         remesher=remesher, **coupler_options(scene, components))
