"""What a thermal component's steps reuse (:class:`StepReuseMixin`, a part of
:class:`solvers.thermal.component_base.ThermalComponentBase`): whether a build now would give the last
system's operators (the mesh only moved, and the backend keeps its operator through the move), so that
``max_dt`` after the DEM's move needs no build of the system the step builds again after its receive;
and the capacity inflow of the conservative step, given to the time scheme once per system and inputs
(the coupler's further sub-steps of a macro step take it as it is).
"""

from __future__ import annotations

from solvers.thermal.properties import phase_capacity_inflow


def _same_key(a, b) -> bool:
    """Whether two keys of :meth:`ThermalComponentBase._build_key` agree: the same objects (arrays and the
    fluid state's tuple, new ones whenever they change), equal names and scale."""
    if a is None or b is None or len(a) != len(b):
        return False
    for x, y in zip(a, b):  # (the same object first: a key's arrays, the cheap test; a float by its value)
        if x is y and not isinstance(x, float):
            continue
        if not (isinstance(x, (float, str)) or (isinstance(x, tuple) and all(isinstance(v, str) for v in x))) \
                or not x == y:
            return False
    return True


class StepReuseMixin:
    """The reuse of a thermal component's system over its steps (its ``mesh``, ``_fluid_state``,
    ``_fluxes``, ``_flux_scale``, ``_keep_heat``, ``_remesh_fluid_heat``, ``_inflow``, ``cp`` and ``_scheme``)."""

    def _build_key(self) -> tuple:
        """What the operator is built from besides the mesh's node positions: the mesh, its boundary tags,
        the fluid state and the fluxes received (new objects whenever they change), the fluxes' scale."""
        mesh, names = self.mesh, tuple(sorted(self._fluxes))
        return (mesh, None if mesh is None else mesh.boundary_tag, self._fluid_state, names,
                *(self._fluxes[n] for n in names), float(getattr(self, "_flux_scale", 1.0)))

    def _operator_kept(self) -> bool:
        """Whether a build now would give the last system's operators bit for bit: the same inputs
        (:meth:`_build_key`) and the backend's operator kept through the mesh's move
        (:meth:`_operator_kept_through_move`)."""
        key = getattr(self, "_built_from", None)
        if key is None or self._keep_heat or self._remesh_fluid_heat is not None:
            return False
        if not _same_key(self._build_key(), key):
            return False
        return self._operator_kept_through_move()

    def _operator_kept_through_move(self) -> bool:
        """Whether the backend's operator built at the last system's nodes serves the moved ones unchanged."""
        return False

    def _step_inflow(self):
        """The capacity inflow (M,) [W/K] of the advected fluxes the step takes (the conservative form), or
        None; kept while the advected phases are the same arrays."""
        if not self.conservative:
            return None
        phases = self.advected_phases()
        key = tuple(a for phase in phases for a in phase)
        if self._inflow is None or len(key) != len(self._inflow[0]) or any(a is not b for a, b in zip(key, self._inflow[0])):
            self._inflow = (key, phase_capacity_inflow(self.mesh, phases))
        return self._inflow[1]

    def _take_inflow(self) -> None:
        """Give the time scheme the capacity inflow of the step (:meth:`_step_inflow`); nothing to do again
        for the same system and the same inputs (a further sub-step of a macro step)."""
        scheme = self._scheme
        if scheme.scheme == "tr_bdf2" or scheme.theta >= 0.5:  # one step per macro step: taken as it comes
            scheme.set_inflow(self._step_inflow())
            return
        token = (scheme.capacity, self.cp, *self._build_key())
        if _same_key(token, getattr(self, "_inflow_taken", None)):
            return
        scheme.set_inflow(self._step_inflow())
        self._inflow_taken = token
