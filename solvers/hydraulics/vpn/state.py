"""Saved state and remeshing of the pore network (a mixin of :class:`.component.VirtualPoreNetwork`).

The state is data only: the pores' masses, volumes and temperatures with what follows from them,
the running flux sums of the published averages, the time and the received volume rates.
"""

from __future__ import annotations

import numpy as np

_SUMS = ("_sum_q", "_sum_p", "_sum_bq", "_sum_bp")
_STATE = ("liquid_mass", "gas_mass", "volume", "temperature", "pressure", "liquid_fraction", "liquid_density", "gas_density")


class PoreState:
    """``save_state``, ``restore_state``, ``on_remesh`` and the phase totals."""

    def save_state(self) -> object:
        """The pores' state, the running flux sums (the published averages) and the time: arrays and scalars."""
        state = {k: (None if getattr(self, k) is None else np.copy(getattr(self, k))) for k in _STATE}
        state.update({k: np.copy(getattr(self, k)) for k in _SUMS})
        # (whether a receive has come since the last step is exchange bookkeeping, not state: a
        # restored network continues its saved sums until the next receive)
        return state | {"sum_time": self._sum_t, "time": self.time, "volume_rate": np.copy(self.volume_rate),
                        "temperature_read": bool(self._temperature_read)}

    def restore_state(self, state) -> None:
        for k in _STATE:
            setattr(self, k, None if state[k] is None else np.copy(state[k]))
        for k in _SUMS:
            setattr(self, k, np.copy(state[k]))
        self._sum_t, self._reset_pending = state["sum_time"], False
        self.volume_rate = np.copy(state["volume_rate"])
        self._temperature_read = state["temperature_read"]
        self.time = state["time"]
        self._cached_rates = None
        self._promised = None

    def on_remesh(self, remap) -> None:
        """Move the pore fluid to the new mesh, keeping each phase's total mass exactly.

        The sampled overlap of :class:`cosim.mesh.Remap` is too noisy for liquid masses pore by pore
        (on a packing mesh, remapped densities spread over 0.03–22x the true one, i.e. GPa
        pressures); so the intensive state (P, alpha, T) is remapped as overlap means, the phase
        masses are rebuilt from the EOS on the new volumes, and each phase is scaled by one factor
        so that its total equals the old one to round-off. A change of the total fluid volume
        by the re-discretisation then shows as a uniform pressure change (as in a sealed pore space).
        """
        old_totals = self.total_masses()
        P = remap.vp_intensive(self.pressure)
        alpha = np.clip(remap.vp_intensive(self.liquid_fraction), 0.0, 1.0)
        temperature = remap.vp_intensive(self.temperature)
        new = remap.new_mesh
        self._bind(new)
        self.temperature = temperature
        self.volume = new.volumes[new.fluid_cells].astype(np.float64).copy()
        self.volume_rate = np.zeros(new.n_vp)
        self.liquid_mass = self.gas_mass = None
        self.impose(pressure=P, liquid_fraction=alpha)
        for name, total in zip(("liquid_mass", "gas_mass"), old_totals):
            mass = getattr(self, name)
            if mass.sum() > 0:
                setattr(self, name, mass * (total / mass.sum()))
        self._update_state()
        self._promised = None

    def total_masses(self) -> tuple[float, float]:
        """Total liquid and gas mass in the pores [kg]."""
        return float(self.liquid_mass.sum()), float(self.gas_mass.sum())
