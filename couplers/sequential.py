"""Sequential operator splitting: Lie (first order, order configurable) and Strang (symmetric, second order).

**Lie.** Over one macro step Δt each component, in order, receives, sub-cycles over Δt and
publishes, so that the next component sees the new values:
``u(t + Δt) ≈ φ_K(Δt) ∘ … ∘ φ_1(Δt) u(t)``; the splitting error is O(Δt) per unit time.

**Strang.** The half steps of all components but the last in order, the last a full step, then the
half steps in reverse order: ``φ_1(Δt/2) ∘ … ∘ φ_{K-1}(Δt/2) ∘ φ_K(Δt) ∘ φ_{K-1}(Δt/2) ∘ … ∘
φ_1(Δt/2)`` (the first applied first); symmetric, so the splitting error is O(Δt²) when each
component's own step is second-order accurate or better. A component that takes half steps is
stepped twice per macro step; its sub-steps and wall time are summed in the StepRecord.

After a component that writes ``particle.position`` the shared mesh follows the particles and
``cell.volume_rate`` is published, and the remesh policy is consulted at once, so that the next
components work on a sound mesh (Jacobi and implicit consult it at the end of the macro step).
"""

from __future__ import annotations

from couplers.base import Coupler, StepRecord, WiringError, check_wiring, macro_steps  # noqa: F401 (re-exported)
from couplers.options import coupler_options


class SequentialCoupler(Coupler):
    """Lie splitting through the contract (see the module docstring and :class:`couplers.base.Coupler`)."""

    scheme = "lie"
    remesh_after_motion = True

    def _macro_step(self, dt: float, record: StepRecord) -> None:
        for comp in self.components:
            self._component_step(comp, dt, record)


class StrangCoupler(Coupler):
    """Strang splitting: half steps around the last component's full step (module docstring)."""

    scheme = "strang"
    remesh_after_motion = True

    def _macro_step(self, dt: float, record: StepRecord) -> None:
        *outer, last = self.components
        for comp in outer:
            self._component_step(comp, 0.5 * dt, record)
        self._component_step(last, dt, record)
        for comp in reversed(outer):
            self._component_step(comp, 0.5 * dt, record)


def create_lie(components, *, scene, mesh=None, prescribed=None, particle_count=None, remesher=None):
    """Sequential (Lie) splitting in ``coupling.order``: each component sees the others' new values."""
    return SequentialCoupler(components, mesh=mesh, prescribed=prescribed, particle_count=particle_count,
                             remesher=remesher, **coupler_options(scene, components))


def create_strang(components, *, scene, mesh=None, prescribed=None, particle_count=None, remesher=None):
    """Symmetric (Strang) splitting in ``coupling.order``: second order in the macro step."""
    return StrangCoupler(components, mesh=mesh, prescribed=prescribed, particle_count=particle_count,
                         remesher=remesher, **coupler_options(scene, components))
