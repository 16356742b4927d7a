"""The coupler's shared mesh: it follows the particles after every step that moves them, and is
rebuilt from the packing when the remesh policy says so or when a motion inverts cells.

:class:`MeshFollowing` is a part of :class:`couplers.base.Coupler` (it uses the coupler's ``mesh``,
``fields``, ``components``, ``remesher``, ``remesh_policy``, ``adaptive``, ``dt_min``, ``scheme_state``
and ``_step_start``); :meth:`Coupler._component_step` calls :meth:`MeshFollowing._move_mesh` and
:meth:`MeshFollowing._maybe_remesh`.
"""

from __future__ import annotations

import numpy as np

from cosim.component import StepFailed

#: a step within this fraction of a refused one is as long as it (the coupler's stop-time fraction)
SAME_STEP = 1e-9


class MeshInverted(StepFailed):
    """The motion of a macro step inverted cells of the moving mesh; ``volume`` [m^3] is their summed ``|V|``."""

    def __init__(self, message: str, volume: float):
        super().__init__(message)
        self.volume = float(volume)


class MeshFollowing:
    """Mesh motion and remeshing of a coupler (module docstring)."""

    def _move_mesh(self, dt: float) -> None:
        f = self.fields
        nodes = self.mesh.node_positions(f["particle.position"], f.get("particle.orientation"), f.get("particle.radius"),
                                         self.mesh.particle_radii_built)
        spheres = None
        if self.mesh.sphere_centres is not None:
            radii = f.get("particle.radius")
            spheres = (f["particle.position"], self.mesh.sphere_radii if radii is None else radii)
        self.fields["cell.volume_rate"] = self.mesh.move_nodes(nodes, dt, spheres=spheres)

    def _maybe_remesh(self, record: StepRecord, dt: float) -> None:
        """At the end of a macro step: remesh if the policy says so (see :mod:`couplers.remesh_policy`).

        With ``adaptive`` a step whose motion inverted cells is refused (:class:`MeshInverted`) and
        retried smaller, so that the remesh comes before the inversion, unless halving cannot help:

        - a motion proportional to the step (velocity times ``dt``) moves every node by ``s`` times as
          much in a step ``s dt`` (``0 < s < 1``). A cell's volume is linear in each node's position, so
          its inverted part ``max(0, -V)`` is, near the crossing, a convex function of the step that
          vanishes at a zero step; so is the summed inverted volume ``V_inv``, hence
          ``V_inv(s dt) <= s V_inv(dt)`` (strictly below when the cells were valid at the step's start).
          If the step after a refused one of ``dt_r`` (with ``V_inv,r``) is shorter, ``dt < dt_r``, and
          still inverts more, ``V_inv > (dt / dt_r) V_inv,r``, the motion does not shrink with the step
          (a jump: a quasi-static packing snapping to a new equilibrium when a bond breaks, whatever
          the step) and no halving removes it;
        - at the floor (``dt / 2 < dt_min``) it cannot be retried smaller either.

        Then the step is accepted (``record.accepted_inversion``) and the mesh is rebuilt at its end
        from the packing there, with the cell data handed on FROM THE MESH AT THE STEP'S START (its
        nodes are put back first): a component that stepped before the motion (thermal before
        mechanics) holds its cell content on that geometry, and a jump moves spheres by a fraction of
        their radius. Handed on from the inverted mesh instead, a cell's capacity ``rho c V`` would be
        negative where its heat is positive, and the remapped temperatures (heat over capacity, no
        longer a convex combination) leave the physical range (-65 K measured on the §4 bar). The
        remap keeps every extensive total to round-off (columns of non-negative fractions summing to
        1, :class:`cosim.mesh.Remap`), so energy and mass per phase are kept. The refused
        step's ``(V_inv, dt)`` is kept in ``scheme_state["remesh.inverted"]`` across rollbacks (the
        shorter retry may pass before the jump, which then meets the next step) until a remesh or
        a step at least as long as the refused one passes without inversion. The halvings that led to
        an accepted step did not help, so they do not shrink the next step (:meth:`advance`; else a
        run that breaks bonds at every step would halve its step at every step).
        """
        if self.mesh is None or self.remesher is None:
            return
        volumes = self.mesh.volumes
        inverted = int(np.count_nonzero(volumes <= 0))
        if inverted and self.adaptive:
            volume = float(-volumes[volumes <= 0].sum())
            if not self._inversion_is_a_jump(volume, dt):
                raise MeshInverted(f"mesh: {inverted} cells inverted within a motion step of {dt:.4g} s; "
                                   f"the macro step is retried smaller so that the mesh is rebuilt before", volume)
            record.accepted_inversion = record.remeshed = True
            mesh, nodes, spheres = self._step_start
            if mesh is self.mesh:  # (not remeshed within the step)
                self.mesh.move_nodes(nodes.copy(), dt, spheres=spheres)  # the geometry the cell data are on
            self._remesh(record.time)
            self.scheme_state["remesh.reason"] = (f"{inverted} cells inverted by a motion that does not shrink with "
                                                  f"the step; remeshed from the step's start")
            return
        elif self.adaptive:
            last = self.scheme_state.get("remesh.inverted")
            if last is not None and dt >= last[1] * (1 - SAME_STEP):
                self.scheme_state.pop("remesh.inverted")
        if self.remesh_policy.should_remesh(self, dt, record.time):
            self._remesh(record.time)
            record.remeshed = True

    def _inversion_is_a_jump(self, volume: float, dt: float) -> bool:
        """Whether an inversion of summed volume ``volume`` [m^3] in a step ``dt`` [s] is accepted
        (:meth:`_maybe_remesh`: it did not shrink in proportion to the step, or ``dt`` is at the floor)."""
        if dt / 2 < self.dt_min:
            return True
        last = self.scheme_state.get("remesh.inverted")
        if last is None:
            return False
        v_refused, dt_refused = float(last[0]), float(last[1])
        return dt < dt_refused * (1 - SAME_STEP) and volume > (dt / dt_refused) * v_refused

    def _remesh(self, now: float | None = None) -> None:
        """Rebuild the mesh from the current packing; every component moves its cell data."""
        new_mesh, remap = self.remesher(self.mesh, self.fields)
        self.scheme_state.pop("remesh.inverted", None)  # a new mesh: no refused inversion to compare with
        for entity, n in new_mesh.entity_sizes().items():
            self.fields.set_size(entity, n, drop=True)  # the old cell, pore and channel fields go
        self.mesh = new_mesh
        self._apply_prescribed(only_missing=True)  # prescribed cell/pore values on the new rows
        for comp in self.components:
            comp.on_remesh(remap)
        for comp in self.components:
            comp.publish(self.fields)
        self.fields["cell.volume_rate"] = np.zeros(new_mesh.n_cells)
        self.remesh_policy.remeshed(self, self.time if now is None else now)
