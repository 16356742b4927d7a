"""What :class:`~solvers.mechanics.dem.component.DemMechanics` gives to read: its particles' state, the bonds,
the boundary groups' forces and the assembly's stress and energies (a mixin over the component's arrays:
``_x``, ``_v``, ``_w``, ``_q``, ``_r``, ``_mass``, ``_inertia``, the pair arrays and ``_bond_slot``)."""

from __future__ import annotations

import numpy as np

from .contact_law import STIFFNESS_RATIO, normal_stiffness, pair_stress_sum, spring_energy
from .gauge_volume import gauge_elongations, gauge_volume


class DemReadout:
    """The read-only results of the bonded DEM (see the module docstring)."""

    @property
    def positions(self) -> np.ndarray:
        return self._x

    @property
    def velocities(self) -> np.ndarray:
        return self._v

    @property
    def angular_velocities(self) -> np.ndarray:
        return self._w

    @property
    def orientations(self) -> np.ndarray:
        return self._q

    @property
    def radii(self) -> np.ndarray:
        return self._r

    @property
    def masses(self) -> np.ndarray:
        return self._mass

    @property
    def inertias(self) -> np.ndarray:
        return self._inertia

    @property
    def bond_state(self) -> np.ndarray:
        """Per specimen bond: 0 intact, 1 broken in tension, 2 broken in shear."""
        return self._state[self._bond_slot].copy()

    @property
    def bond_break_time(self) -> np.ndarray:
        """Per specimen bond: the time it broke [s] (NaN if intact); the macro-step end in quasi-static mode."""
        return self._break_time[self._bond_slot].copy()

    def bond_forces(self) -> tuple[np.ndarray, np.ndarray]:
        """Per specimen bond: normal force [N] (compression positive) and shear force (B, 3) [N] of the last step."""
        return self._fn[self._bond_slot].copy(), self._shear[self._bond_slot].copy()

    def broken_bond_counts(self) -> tuple[int, int]:
        state = self.bond_state
        return int(np.count_nonzero(state == 1)), int(np.count_nonzero(state == 2))

    def group_force(self, name: str) -> np.ndarray:
        """Sum of the contact forces on a boundary group at the last step [N] (the plate reaction, negated)."""
        return self._force[self.groups[name]].sum(axis=0)

    def volume(self) -> float:
        """Volume for the average stress [m^3]: the box as built stretched by the strain between its face layers'
        median displacements (:mod:`.gauge_volume`: exact for a homogeneous stretch; a loose sphere does not move it)."""
        return gauge_volume(self._box, gauge_elongations(self._x, self._x0, self._face_layers, self._flat_face_layers), self._gaps0)

    def stress(self) -> np.ndarray:
        """Love-Weber average stress of the last step's pair forces [Pa], tension positive."""
        # love_weber_stress's sum of f (x) l over the pairs in one compiled pass (no (C, 3) temporaries)
        return -pair_stress_sum(self._x, self._pi, self._pj, self._fn, self._shear) / self.volume()

    def kinetic_energy(self, velocity=None, angular_velocity=None) -> float:
        """``sum m v^2/2 + I w^2/2`` [J] of the given (default: current half-step) velocities."""
        v = self._v if velocity is None else velocity
        w = self._w if angular_velocity is None else angular_velocity
        return 0.5 * float(np.sum(self._mass * np.sum(v * v, axis=1)) + np.sum(self._inertia * np.sum(w * w, axis=1)))

    def elastic_energy(self) -> float:
        """Spring energy of the last step's pair forces, ``sum Fn^2/(2 kn) + |Fs|^2/(2 ks)`` [J]."""
        a, b = self._pi, self._pj
        kn = normal_stiffness(self._young[a], self._r[a], self._young[b], self._r[b])
        return spring_energy(self._fn, self._shear, kn, self._props[:, STIFFNESS_RATIO] * kn)

    @property
    def n_bonds(self) -> int:
        return self._n_bonds

    @property
    def n_pairs(self) -> int:
        """Pairs the force kernel visits each step (persistent pairs and contact candidates)."""
        return len(self._pi)
