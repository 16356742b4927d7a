"""What a thermal component advects (:class:`PhaseAdvectionMixin`, a part of
:class:`solvers.thermal.component_base.ThermalComponentBase`): the liquid and the gas of a two-phase
pore network, each by its own mass fluxes with its own specific heat, or the total fluxes with the
mixture's; and the scale of the mass those fluxes moved over a step (the network's last step need not
be this one: :meth:`PhaseAdvectionMixin._advect_moved_mass`).
"""

from __future__ import annotations

import numpy as np

from cosim.mesh import FLUID
from solvers.thermal.declaration import FLUX_FIELDS, GAS_FLUX_FIELDS, LIQUID_FLUX_FIELDS
from solvers.thermal.properties import AdvectedPhase, phase_capacity_inflow

#: the moved-mass span (PhaseAdvectionMixin._advect_moved_mass) is fitted only when the fluxes' capacity
#: inflow over the step exceeds this fraction of the largest capacity (below it: a balanced flow, round-off)
MOVED_MASS_FLOOR = 1e-12
#: and when the fluxes' capacity inflow times the span reproduces the change to this fraction of the
#: larger of the change and the inflow over the step
#: (a network whose masses follow its published fluxes: 1e-15 measured on the §4 bar; a remesh's
#: remapped masses or the volume average of c_p do not, and keep the fluxes as published)
MOVED_MASS_FIT = 1e-6
#: a span within this of the step is the step (the fit's round-off; the single-phase scenes then
#: advect the published fluxes bit for bit)
MOVED_MASS_SAME_STEP = 1e-9


class PhaseAdvectionMixin:
    """The advected phases and the moved-mass scale of a thermal component (its ``_fluxes``,
    ``_fluid_state``, ``options``, ``mesh``, ``cp`` and ``_scheme``)."""

    def advected_phases(self) -> list[AdvectedPhase]:
        """What advection carries (:class:`~solvers.thermal.properties.AdvectedPhase`): the liquid and the
        gas, each by its own mass fluxes with its own specific heat per cell, when the per-phase fluxes
        were received (in the layout of the totals) and the network carries gas (a gas flux or a pore
        with gas); else the total fluxes with the cells' mixture c_p (single-phase, or only totals
        published: then a liquid network's results are those of the totals bit for bit)."""
        f = self._fluxes
        totals, liquid, gas = ([f.get(n) for n in names] for names in (FLUX_FIELDS, LIQUID_FLUX_FIELDS, GAS_FLUX_FIELDS))
        # whether to split, kept while the fluxes (new arrays at every receive that changes them) and the
        # pores' state are the same
        key = (*totals, *liquid, *gas, self._fluid_state, self.options.fluid.liquid_fraction)
        kept = getattr(self, "_split_kept", None)
        if kept is None or len(kept[0]) != len(key) or any(a is not b for a, b in zip(kept[0][:-1], key[:-1])) \
                or kept[0][-1] != key[-1]:
            split = any(x is not None for x in liquid) and all(
                (t is None) == (q is None) == (p is None) and (t is None or len(t) == len(q) == len(p))
                for t, q, p in zip(totals, liquid, gas))
            if split and not (any(p is not None and np.any(p) for p in gas) or self._pores_hold_gas()):
                split = False
            kept = self._split_kept = (key, split)
        if not kept[1]:
            phases = [AdvectedPhase(self.cp, *totals)]
        else:
            cp_l, cp_g = self._phase_specific_heats()
            phases = [AdvectedPhase(cp_l, *liquid), AdvectedPhase(cp_g, *gas)]
        scale = getattr(self, "_flux_scale", 1.0)
        if scale == 1.0:
            return phases
        # the fluxes times the scale of the mass moved (_advect_moved_mass), the same arrays while it holds
        key = (scale, *(x for phase in phases for x in phase))
        kept = getattr(self, "_scaled_phases", None)
        if kept is None or len(kept[0]) != len(key) or kept[0][0] != scale or any(a is not b for a, b in zip(key[1:], kept[0][1:])):
            scaled = [AdvectedPhase(p.specific_heat, *(None if x is None else scale * x for x in p[1:])) for p in phases]
            kept = self._scaled_phases = (key, scaled)
        return kept[1]

    def _pores_hold_gas(self) -> bool:
        """Whether some pore's gas fraction is positive (the received fluid state, else the constants)."""
        fraction = self._fluid_state[0] if self._fluid_state is not None else self.options.fluid.liquid_fraction
        return bool(np.any(np.asarray(fraction) < 1.0))

    def _phase_specific_heats(self):
        """(liquid, gas) specific heat per cell (M,) [J/(kg K)], the fluid's constants in the FLUID cells
        and 0 elsewhere; kept per mesh (the same arrays while it lasts)."""
        kept = getattr(self, "_phase_cp", None)
        if kept is None or kept[0] is not self.mesh:
            fluid, f = self.mesh.cell_kind == FLUID, self.options.fluid
            kept = self._phase_cp = (self.mesh, np.where(fluid, f.heat_capacity, 0.0), np.where(fluid, f.gas_heat_capacity, 0.0))
        return kept[1], kept[2]

    def _scale_before_build(self, dt) -> bool:
        """Whether the moved-mass scale of the step's fluxes (:meth:`_advect_moved_mass`) was taken before
        the operator is built, from the capacities the build will give (:meth:`_system_capacity`), so that
        the step's operator is built once, with that scale (a scale taken after a build needs a second
        one): the conservative form of an unconditionally stable scheme, with a system to build."""
        scheme = self._scheme
        if not (self.conservative and (scheme.scheme == "tr_bdf2" or scheme.theta >= 0.5)) or self._keep_heat:
            return False
        self._take_move()
        if not self._dirty:
            return False
        capacity = self._system_capacity()
        if capacity is None:
            return False
        c0 = self._heat_capacity if self._heat_capacity is not None and self._heat_capacity_of is self.u else capacity
        self._advect_moved_mass(c0, dt, capacity)
        return True

    def _system_capacity(self):
        """The unknowns' heat capacities (N,) [J/K] the next build's system will have, its cell properties
        kept for that build; None where only a build gives them."""
        return None

    def _advect_moved_mass(self, c0, dt, capacity=None) -> None:
        r"""Scale the advected fluxes so that the step carries the mass the network moved between the
        pore states it goes between (the capacities ``c0`` the temperatures are at and the operator's).

        The published fluxes are rates averaged over the network's last step, which need not be this
        step: with thermal before hydraulics in a Lie split the fluxes are those of the previous macro
        step, and an adaptive coupler grows the step by 1.5 (or halves it on a retry). Advected over
        dt, they move dt / dt_prev times the mass that changed the capacities, and
        :math:`C^{n+1} - C^n \ne \Delta t\, d`: a uniform temperature is no longer kept (measured on
        the shrunk §4 bar: 378.9 K from 372.16 K with ends at 333.16 K). The span the fluxes cover is
        the one scalar that makes their capacity inflow the capacity change,
        :math:`\tau = \sum_i \Delta C_i d_i / \sum_i d_i^2` over the pores (exact, to round-off, when
        the network's per-phase mass balance is the flux form of the fluxes published), so the step
        advects the fluxes times :math:`\tau / \Delta t` (1 when the network stepped the same dt).
        Energy stays conserved (the flux form of any flux). A step from the same pore state again
        (a later sub-step, or a network whose state did not change) moved no mass: its span is 0
        (the fluxes would otherwise change the capacities by dt d that the pores do not show: 331.8 K
        against ends held at 333.16 K in the full §4 scene). A coupler takes one sub-step of an
        unconditionally stable scheme per macro step (its max_dt is inf); only those schemes are
        scaled (an explicit step's limit is taken before the step). ``capacity``: the operator's
        capacities when it is still to be built (else the built one's)."""
        before, self._flux_scale = getattr(self, "_flux_scale", 1.0), 1.0
        fluid = self.mesh.fluid_cells
        phases = self.advected_phases()
        inflow = phase_capacity_inflow(self.mesh, phases)
        self._inflow = (tuple(a for phase in phases for a in phase), inflow)  # the step's, if the fluxes stay unscaled
        d = inflow[fluid]
        c1 = np.asarray(self._scheme.capacity if capacity is None else capacity, dtype=np.float64)[fluid]
        change = c1 - np.asarray(c0, dtype=np.float64)[fluid]
        norm, scale = float(np.dot(d, d)), 1.0
        # the span is observable only where the fluxes change the capacities (not in a balanced, steady
        # flow: d = 0, no change for any span) and where they explain the change; no change with fluxes
        # that would make one (the same pore state again, a later sub-step) is a span of 0
        size = max(np.abs(change).max(initial=0.0), dt * np.abs(d).max(initial=0.0))
        if norm > 0.0 and dt * np.abs(d).max() > MOVED_MASS_FLOOR * np.abs(c1).max(initial=0.0):
            span = max(float(np.dot(change, d)) / norm, 0.0)
            if np.abs(change - span * d).max() <= MOVED_MASS_FIT * size:
                scale = span / dt
                if abs(scale - 1.0) <= MOVED_MASS_SAME_STEP:
                    scale = 1.0  # the network's step is this one (the fit's round-off): the fluxes as published
        self._flux_scale = scale
        if scale != before:  # the operator was built with the other scale
            self._dirty = True
            self._refresh()
