"""The bonded DEM as a component of the contract in :mod:`cosim.component` (backend ``mechanics.dem``).

The class only wires state to the kernels: the contact law is in :mod:`.contact_law`, the loops in
:mod:`.kernels`, the neighbour list in :mod:`.neighbours`. Two modes:

* ``dynamic``: one leapfrog step of true inertia per :meth:`DemMechanics.step`; ``max_dt`` is
  ``safety * min sqrt(m/K)`` over the free particles (translation and rotation), and at most ``safety``
  times the fastest particle's time to cover half the neighbour skin; a step after which a particle
  has outrun the skin is refused (:meth:`DemMechanics._check_skin`);
* ``quasi_static``: a step applies the load increment (plate displacement ``v dt``, the radii from
  the last received temperatures) and then relaxes the assembly with fictitious dynamics and
  ``relaxation_damping`` until the unbalanced-force ratio is below ``tolerance`` (at most
  ``max_iterations`` relaxation steps); ``max_dt`` is unlimited, the published velocity is the
  displacement over the step divided by dt. Free spheres touched by no pair are held, those
  touched by fewer than ``rattler_contacts`` do not rotate, and both are left out of the ratio
  (:func:`.kernels.hold_rattlers`); a cluster cut off from every fixed or prescribed sphere gets
  inertia relief (:func:`.floating.relieve_floating`); a relaxation that misses the tolerance undoes the step and
  raises :class:`StepFailed` (an adaptive coupler retries it smaller).
"""

from __future__ import annotations

import logging

import numpy as np

from cosim.component import StepFailed, StepTooLargeError
from cosim.finite import any_non_finite, first_non_finite
from cosim.wiring import SwitchedReads
from cosim.materials import Material

from . import kernels
from .assembly import boundary_groups, pair_constants, persistent_pairs, sphere_constants
from .exchange import expanding_rest_overlaps, external_force
from .contact_law import TENSILE_STRENGTH, sphere_inertia, sphere_mass, thermal_radius
from .gauge_volume import built_gaps, face_layers, flat_layers
from .neighbours import candidate_pairs, carry_history, pair_keys
from .options import DemOptions, parse_options
from .readout import DemReadout

log = logging.getLogger(__name__)

WRITES = frozenset({
    "particle.position", "particle.velocity", "particle.angular_velocity", "particle.orientation",
    "particle.radius", "bond.state", "assembly.stress", "assembly.broken_bonds_tension",
    "assembly.broken_bonds_shear",
})
_REPLAY_MAX = 10_000  # good steps replayed at most to undo a failed one (then a fresh snapshot)


class _Unrelaxed(StepFailed):
    """A quasi-static step whose relaxation did not reach the tolerance (undone by :meth:`DemMechanics.step`)."""


class _Unstable(StepFailed):
    """A particle outran the neighbour list's skin in one step (undone by :meth:`DemMechanics.step`)."""


class DemMechanics(DemReadout, SwitchedReads):
    """Bonded spheres with translation and rotation; see the module docstring.

    Parameters: ``specimen`` (:class:`cosim.specimen.Specimen`), ``materials`` (a list indexed by
    ``specimen.material``; default one concrete-like :class:`cosim.materials.Material`), ``options``
    (a dict or :class:`DemOptions`).
    """

    name = "mechanics"

    def __init__(self, specimen, materials=None, options: dict | DemOptions | None = None):
        self.options = o = parse_options(options)
        self.mode = o.mode
        # thermal expansion and fluid forces: on when the coupler finds a source, unless set (cosim.wiring)
        self._set_switches({"thermal_expansion": (o.thermal_expansion, ("particle.temperature",)),
                            "fluid_forces": (o.fluid_forces, ("particle.fluid_force",))})
        self.writes = WRITES
        materials = list(materials) if materials else [Material()]
        n = specimen.n_particles
        self._constants = sphere_constants(materials, specimen.material)
        self._init_particles(specimen)
        self._init_pairs(specimen)
        held = boundary_groups(o.boundaries, self._x, self._r0, self._box)
        self.groups: dict[str, np.ndarray] = held.groups
        self._dof, self._v_prescribed = held.dof, held.v_prescribed
        # unbalanced-force ratio floor: 1e-3 of the mean bond strength T Rmin^2 (any positive value if no pairs)
        rmin = np.minimum(self._r0[self._pi], self._r0[self._pj])
        tensile = self._props[:, TENSILE_STRENGTH]
        self._force_floor = 1e-3 * float(np.mean(tensile * rmin**2)) if len(rmin) else 1e-30
        self._force_floor = max(self._force_floor, 1e-30)
        self._skin = o.neighbour_skin * float(np.mean(self._r0)) if n else 0.0
        self._v_published = np.zeros_like(self._v)
        self._replay = None  # (state at the first step since the last exchange, the steps taken after it)
        self.rebuilds = -1  #: neighbour-list rebuilds after the first build
        self._rebuild()
        self._max_dt = self.max_dt()

    def _init_particles(self, specimen) -> None:
        """Per-sphere state and constants: at rest, unrotated, radii as built, gravity as external force."""
        o, c, n = self.options, self._constants, specimen.n_particles
        self._young, self._beta = c.young, c.thermal_expansion
        self._r0 = specimen.radii.copy()
        self._r = self._r0.copy()
        self._r_target = self._r0.copy()  # quasi-static with thermal_increment: the radii the next step relaxes to
        self._mass = sphere_mass(c.density, self._r0)
        self._inertia = sphere_inertia(self._mass, self._r0)
        self._x = specimen.positions.copy()
        self._x0 = self._x.copy()
        self._v = np.zeros((n, 3))
        self._w = np.zeros((n, 3))
        self._q = np.zeros((n, 4))
        self._q[:, 0] = 1.0
        self._force = np.zeros((n, 3))
        self._torque = np.zeros((n, 3))
        self._gravity = np.asarray(o.gravity, dtype=np.float64)
        self._fluid = np.zeros((n, 3))
        self._external = self._mass[:, None] * self._gravity[None, :]
        self._box = specimen.box.copy()
        self._face_layers = face_layers(self._x, self._r0, self._box)  # the stress's volume gauges (volume())
        self._flat_face_layers = flat_layers(self._face_layers)
        self._gaps0 = built_gaps(self._x, self._face_layers)
        # T_ref: the option if given, else taken at the first receive (NaN until then; see receive)
        self._t_ref = np.full(n, np.nan if o.reference_temperature is None else o.reference_temperature)
        self.time = 0.0
        self.last_iterations = 0
        self.last_unbalanced = np.nan
        self.last_held = 0  #: quasi-static: loose spheres held at the end of the last relaxation (kernels.hold_rattlers)

    def _init_pairs(self, specimen) -> None:
        """The persistent pairs (bonds, then initially overlapping unbonded pairs), stress-free as built."""
        pairs = persistent_pairs(specimen.bonds, self._x, self._r0)
        self._bond_slot = pairs.bond_slot  # internal row of each specimen bond
        self._persistent_keys = pairs.keys
        self._n_bonds = len(pairs.bond_slot)
        self._n_persistent = len(pairs.keys)
        self._pi, self._pj, self._state = pairs.pi, pairs.pj, pairs.state
        d = np.linalg.norm(self._x[self._pj] - self._x[self._pi], axis=1)
        self._u0 = self._r0[self._pi] + self._r0[self._pj] - d
        # the rest overlaps as built and their pairs' radius sums (options.bond_reference; _set_radii)
        self._u0_built = self._u0.copy()
        self._r_sum0 = self._r0[self._pi] + self._r0[self._pj]
        self._props = np.ascontiguousarray(self._pair_props(self._pi, self._pj))
        self._shear = np.zeros((len(self._pi), 3))
        self._fn = np.zeros(len(self._pi))
        self._break_time = np.full(len(self._pi), np.nan)

    def _pair_props(self, i, j) -> np.ndarray:
        """The kernels' pair table of the pairs ``(i, j)`` (:func:`.assembly.pair_constants`)."""
        return pair_constants(self._constants, i, j)

    # --- contract -----------------------------------------------------------------------------

    def initialize(self, mesh, fields) -> None:
        """Declare the particle and bond sizes and publish the initial state (``mesh`` unused).

        Nothing is read here: by the contract's initial exchange the reference temperature is taken
        at the first :meth:`receive`, from the temperature every component has published by then.
        """
        fields.set_size("particle", len(self._r0))
        fields.set_size("bond", self._n_bonds)
        self.publish(fields)

    def max_dt(self) -> float:
        """``safety`` times the smaller of the critical step and the time the fastest particle takes to
        cover half the neighbour skin (so that no particle outruns the list in one step, :meth:`_check_skin`;
        this binds only for particles in flight, e.g. fragments with no pair to stiffen them)."""
        if self.mode == "quasi_static":
            return np.inf
        critical, speed = kernels.critical_step_and_speed(self._pi, self._pj, self._state, self._u0, self._props, self._x,
                                                          self._r, self._young, self._mass, self._inertia, self._dof, self._v)
        kinematic = 0.5 * self._skin / speed if speed > 0 and self._skin > 0 else np.inf
        self._max_dt = self.options.safety * min(critical, kinematic)
        return self._max_dt

    def critical_time_step(self) -> float:
        """``min sqrt(m/K)`` and ``min sqrt(I/Kr)`` over free particles [s] (see :func:`.critical_time_step`),
        in one compiled call (:func:`.kernels.critical_step_and_speed`)."""
        return kernels.critical_step_and_speed(self._pi, self._pj, self._state, self._u0, self._props, self._x, self._r,
                                               self._young, self._mass, self._inertia, self._dof, self._v)[0]

    def step(self, dt: float) -> None:
        """Advance by ``dt`` [s]; :class:`StepFailed` (state as before) beyond the limit or on a non-finite value."""
        if not (dt > 0 and np.isfinite(dt)):
            raise ValueError(f"mechanics: step must be positive and finite, got {dt!r}")
        if any_non_finite(self._external):
            bad = first_non_finite(self._external)
            raise StepFailed(f"mechanics.dem: the external force on particle {bad} is not finite "
                             f"(particle.fluid_force received); the step is not taken")
        if self.mode == "dynamic" and dt > self._max_dt * (1 + 1e-12) and dt > self.max_dt() * (1 + 1e-12):
            raise StepTooLargeError(
                f"mechanics.dem: step {dt:.4g} s exceeds the stable limit {self._max_dt:.4g} s "
                f"(safety {self.options.safety} x critical step min sqrt(m/K)); sub-cycle the macro step")
        if self._replay is None or len(self._replay[1]) >= _REPLAY_MAX:
            self._replay = (self._step_snapshot(), [])  # taken once per macro step: see _undo_last_step
        try:
            self._advance(dt)
        except (_Unrelaxed, _Unstable):
            self._undo_last_step()
            raise
        for attr, what in (("_x", "position"), ("_v", "velocity"), ("_w", "angular velocity")):
            if any_non_finite(getattr(self, attr)):
                bad = first_non_finite(getattr(self, attr))
                self._undo_last_step()
                raise StepFailed(f"mechanics.dem: particle {bad} has a non-finite {what} "
                                 f"after a step of {dt:.4g} s; the step is undone")
        self._replay[1].append(dt)

    def _advance(self, dt: float) -> None:
        if self.mode == "quasi_static":
            self._relax_step(dt)
        else:
            self._run(1, dt, self.time, dt, self.options.damping, 1.0, -1.0, 1)
        self.time += dt

    def _undo_last_step(self) -> None:
        """Back to the state before the failed step without copying the state at every step: restore
        the snapshot of the first step since the last exchange and replay the good steps after it
        (deterministic, so bit-identical)."""
        snapshot, good = self._replay
        self.restore_state(snapshot)
        for h in good:
            self._advance(h)
        self._replay = (snapshot, good)

    def receive(self, fields) -> None:
        """Take the temperatures (the first received ones are the reference, unless the options give it) and fluid forces."""
        if self.thermal_expansion and "particle.temperature" in fields:
            temperature = np.asarray(fields["particle.temperature"], dtype=np.float64)
            if np.isnan(self._t_ref).any():  # the first receive: the initial exchange's temperature
                self._t_ref = np.where(np.isnan(self._t_ref), temperature, self._t_ref)
            self._r_target = thermal_radius(self._r0, self._beta, temperature, self._t_ref)
            if not (self.mode == "quasi_static" and self.options.thermal_increment):
                self._set_radii(self._r_target.copy())
            self._rebuild_if_grown(self._r_target)
        if self.fluid_forces and "particle.fluid_force" in fields:
            self._fluid = np.array(fields["particle.fluid_force"], dtype=np.float64)
        self._external = external_force(self._mass, self._gravity, self._fluid, np.empty_like(self._fluid))
        self._replay = None  # new inputs: the next step takes a fresh snapshot

    def publish(self, fields) -> None:
        fields["particle.position"] = self._x
        fields["particle.velocity"] = self._v_published if self.mode == "quasi_static" else self._v
        fields["particle.angular_velocity"] = self._w
        fields["particle.orientation"] = self._q
        fields["particle.radius"] = self._r
        state = self._state[self._bond_slot]
        fields["bond.state"] = state
        fields["assembly.stress"] = self.stress()
        fields["assembly.broken_bonds_tension"] = int(np.count_nonzero(state == 1))  # broken_bond_counts()
        fields["assembly.broken_bonds_shear"] = int(np.count_nonzero(state == 2))

    _STATE = ("_x", "_v", "_w", "_q", "_r", "_pi", "_pj", "_state", "_u0", "_props", "_shear", "_fn",
              "_break_time", "_x_ref", "_r_ref", "_r_target", "_v_prescribed", "_external", "_fluid", "_force", "_torque", "_t_ref")

    def save_state(self) -> object:
        state = {k: getattr(self, k).copy() for k in self._STATE}
        state.update(time=self.time, _v_published=self._v_published.copy())
        return state

    #: the state a step writes into in place (kernels.advance; the quasi-static relaxation; _set_radii's rest
    #: overlaps); a step only replaces the rest of _STATE by new arrays (a neighbour-list rebuild, new radii)
    _STEP_WRITES = frozenset(("_x", "_v", "_w", "_q", "_state", "_u0", "_shear", "_fn", "_break_time", "_force", "_torque"))

    def _step_snapshot(self) -> dict:
        """:meth:`save_state` for undoing a failed step (:meth:`_undo_last_step`, through :meth:`restore_state`,
        which copies): copies of what a step writes into, and the other arrays themselves, which a step leaves
        as they are (the snapshot is dropped by anything else that changes them: receive, restore_state,
        set_boundary_velocity)."""
        state = {k: getattr(self, k).copy() if k in self._STEP_WRITES else getattr(self, k) for k in self._STATE}
        state.update(time=self.time, _v_published=self._v_published)
        return state

    def restore_state(self, state) -> None:
        for k in self._STATE:
            setattr(self, k, state[k].copy())
        self._v_published = state["_v_published"].copy()
        self._replay = None
        self.time = state["time"]
        self._max_dt = self.max_dt() if self.mode == "dynamic" else np.inf

    def on_remesh(self, remap) -> None:
        """The DEM keeps no cell data; nothing to move."""

    # --- stepping -----------------------------------------------------------------------------

    def _rebuild(self) -> None:
        """Rebuild the candidate list from the current positions; keep persistent pairs and histories."""
        npers = self._n_persistent
        n = len(self._r)
        old_keys = pair_keys(self._pi[npers:], self._pj[npers:], n)
        cand = candidate_pairs(self._x, self._r, self._skin, self._persistent_keys)
        new_keys = pair_keys(cand[:, 0], cand[:, 1], n)
        shear = carry_history(old_keys, self._shear[npers:], new_keys)
        self._pi = np.concatenate([self._pi[:npers], cand[:, 0]])
        self._pj = np.concatenate([self._pj[:npers], cand[:, 1]])
        self._state = np.concatenate([self._state[:npers], np.full(len(cand), 3, np.int8)])
        self._u0 = np.concatenate([self._u0[:npers], np.zeros(len(cand))])
        self._props = np.ascontiguousarray(np.concatenate([self._props[:npers], self._pair_props(cand[:, 0], cand[:, 1])]))
        self._shear = np.concatenate([self._shear[:npers], shear])
        self._fn = np.concatenate([self._fn[:npers], np.zeros(len(cand))])
        self._break_time = np.concatenate([self._break_time[:npers], np.full(len(cand), np.nan)])
        self._x_ref = self._x.copy()
        self._r_ref = self._r.copy()
        self.rebuilds += 1

    def _set_radii(self, radii) -> None:
        """Take the thermal radii; with ``bond_reference = "expanding"`` the persistent pairs' rest
        overlaps follow them, ``u0 = u0_built (r_a + r_b) / (r0_a + r0_b)`` (options.py)."""
        self._r = radii
        if self.options.bond_reference == "expanding":
            # the first n_persistent pairs, in place (exchange.expanding_rest_overlaps)
            expanding_rest_overlaps(self._u0, self._u0_built, radii, self._pi, self._pj, self._r_sum0)

    def _rebuild_if_grown(self, radii) -> None:
        if 2.0 * float(np.max(radii - self._r_ref, initial=0.0)) >= self._skin:
            self._rebuild()

    def _check_skin(self, dt: float) -> None:
        """:class:`_Unstable` if a particle moved more than the skin since the neighbour list was built.

        The kernel stops at the first step after which a particle has moved more than half the skin
        (:meth:`_disp2_limit`), so such a particle covered more than half the skin in that one step:
        contacts it crossed on the way may be missing from the list, and a motion that fast is a
        blow-up (the default skin, 0.15 mean radii, is 1e-4 m on 0.65 mm spheres: half of it in a
        step of 1.3e-7 s is 400 m/s), e.g. an external force the packing cannot hold. Left alone it
        runs on to finite positions of 1e150 m and more, on which the neighbour search overflows.
        """
        if not self._skin > 0:
            return
        moved = np.sqrt(np.einsum("ij,ij->i", self._x - self._x_ref, self._x - self._x_ref))
        i = int(np.argmax(moved))
        if moved[i] > self._skin:
            raise _Unstable(
                f"mechanics.dem: particle {i} moved {moved[i]:.4g} m since the neighbour list was built, beyond its skin "
                f"{self._skin:.4g} m, half of it or more in one step of {dt:.4g} s (speed {np.linalg.norm(self._v[i]):.3g} "
                f"m/s, external force {np.linalg.norm(self._external[i]):.3g} N): the motion is unstable; the step is undone")

    def _disp2_limit(self) -> float:
        half = 0.5 * self._skin - float(np.max(self._r - self._r_ref, initial=0.0))
        return max(half, 0.0) ** 2

    def _run(self, n_steps, dt, time, time_per_step, damping, velocity_scale, tolerance, check_every, hold_below=0):
        """Advance up to ``n_steps``, rebuilding the neighbour list whenever it is due."""
        done, ratio = 0, np.nan
        while done < n_steps:
            steps, ratio, _, _, rebuild = kernels.advance(
                n_steps - done, dt, time + done * time_per_step, time_per_step, damping, velocity_scale,
                tolerance, check_every, self._disp2_limit(), self._force_floor,
                self._pi, self._pj, self._state, self._u0, self._props, self._shear, self._fn, self._break_time,
                self._x, self._v, self._w, self._q, self._r, self._young, self._mass, self._inertia,
                self._external, self._dof, self._v_prescribed, self._x_ref, self._force, self._torque, hold_below)
            done += steps
            if any_non_finite(self._x):  # no neighbour search on non-finite positions; step() reports it
                break
            if rebuild:
                self._check_skin(dt)
                self._rebuild()
            elif ratio < tolerance:
                break
        self.last_iterations, self.last_unbalanced = done, ratio
        return done, ratio

    def _relax_step(self, dt: float) -> None:
        """Quasi-static: apply the plate increment ``v dt`` and the received radii, then relax to the tolerance.

        With ``thermal_increment`` the radii go from the last relaxed ones to the received ones in
        ``n = ceil(max |dr/r| / thermal_increment)`` equal sub-increments (the plates by ``v dt / n`` in
        each), each relaxed to the tolerance: the assembly follows the load path instead of taking the
        whole step's shrink at once (which overloads every bond of a uniformly stressed section in the
        same relaxation, so they break together instead of the weakest one first)."""
        o = self.options
        x_start = self._x.copy()
        moving = self._dof == 2
        self._v[:] = 0.0
        self._w[:] = 0.0
        h = o.safety * self.critical_time_step()
        r_from, r_to = self._r.copy(), self._r_target.copy()
        if not np.isfinite(h):  # nothing touches anything: nothing to relax
            self._x[moving] += dt * self._v_prescribed[moving]
            self._set_radii(r_to)
            self._v_published = (self._x - x_start) / dt
            return
        n_sub = 1
        if o.thermal_increment:
            change = float(np.max(np.abs(r_to / r_from - 1.0), initial=0.0))
            n_sub = max(1, int(np.ceil(change / o.thermal_increment - 1e-9)))
        done = 0
        for k in range(1, n_sub + 1):
            if o.thermal_increment:
                self._set_radii(r_to if k == n_sub else r_from + (r_to - r_from) * (k / n_sub))
            # the plates move by v dt / n in one relaxation step at velocity v dt / (n h), so that the incremental
            # shear springs see the increment (a bare jump of the positions would skip its tangential part)
            plates = 0
            if np.any(moving):
                plates, _ = self._run(1, h, self.time + dt, 0.0, o.relaxation_damping, dt / (n_sub * h), -1.0, 1,
                                      o.rattler_contacts)
            more, ratio = self._run(o.max_iterations - plates, h, self.time + dt, 0.0, o.relaxation_damping, 0.0,
                                    o.tolerance, 10, o.rattler_contacts)
            done += plates + more
            if not ratio < o.tolerance:
                break
        self.last_iterations = done
        self.last_substeps = n_sub
        active = (self._state == 0) | (self._fn != 0) | self._shear.any(axis=1)
        n = len(self._r)
        touches = np.bincount(self._pi[active], minlength=n) + np.bincount(self._pj[active], minlength=n)
        self.last_held = int(np.count_nonzero((self._dof == 0) & (touches == 0))) if o.rattler_contacts else 0
        self._v_published = (self._x - x_start) / dt
        if not ratio < o.tolerance:
            raise _Unrelaxed(f"mechanics.dem: the quasi-static relaxation of a step of {dt:.4g} s stopped at {done} "
                             f"iterations (mechanics.max_iterations) with unbalanced-force ratio {ratio:.3g} > "
                             f"mechanics.tolerance {o.tolerance:.3g}; the step is undone (retry it smaller)")

    # --- driving ----------------------------------------------------------------------------

    def set_boundary_velocity(self, name: str, velocity) -> None:
        """Change the prescribed velocity of a ``velocity`` group [m/s]."""
        idx = self.groups[name]
        if not np.all(self._dof[idx] == 2):
            raise ValueError(f"mechanics: group {name!r} is not of kind 'velocity'")
        self._v_prescribed[idx] = np.asarray(velocity, dtype=np.float64)
        self._replay = None
