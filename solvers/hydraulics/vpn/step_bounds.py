r"""The bound on a step's change of the pore state (``hydraulics.max_pressure_change``,
``hydraulics.pressure_change_floor``, ``hydraulics.max_fraction_change``) of the implicit networks.

Backward Euler is stable at any step, so nothing in the implicit networks limits how far a pore's
state moves in one step: a sealed pore (no open channel, or channels too tight to drain it within
the step) squeezed by the packing's motion takes whatever pressure its mass and new volume give,
and a nearly liquid-filled one goes to hundreds of MPa (the liquid's bulk modulus times the
squeeze). Reservoir simulators bound the change of the primary variables per step instead and cut
the step when it is passed (TOUGH2/3's relative change of the primary variables, Eclipse's
DPMAX/DSMAX, OpenGeoSys's adaptive stepping); this is that bound. A step is refused, with
:class:`cosim.component.StepTooLargeError` and the state unchanged, when some pore's

.. math:: |P^{n+1}_i - P^n_i| > \text{max\_pressure\_change} \cdot \max\big(\max_{j \in \text{part}(i)} |P^n_j|,\,
   \text{pressure\_change\_floor}\big) \quad\text{or}\quad |\alpha^{n+1}_i - \alpha^n_i| > \text{max\_fraction\_change}

(part(i): the pores joined to i through open channels, :func:`part_scale`; for a sealed pore,
itself). Flow alone does not take a pore beyond the pressures of its part and of the held faces
(the floor's default), so the bound refuses what a pore's own volume change (or a mass inflow)
drives beyond that range, not pores equalising with their part (pressures imposed far from the
initial one, a part squeezed as a whole over earlier steps). An adaptive coupler then retries the step smaller, so that the motion that squeezes the pore is
taken in pieces and the other components see the pressure as it builds up (a DEM relaxation, a
remesh before a cell collapses), instead of one step's jump to it.

The floor (``pressure_change_floor``, by default the network's pressure scale: the largest of the
initial pressure and the pressure-held faces' values) keeps the bound meaningful for pores near
zero or in tension, and lets a scene whose held faces drive the pores across their pressure range
do so (the §3 bar, held at 1 and 0.1 MPa, moves pores by up to 11 times max(|P|, 0.1 MPa) in its
1 s steps, 2.0 times its 1 MPa scale).

Defaults (docs/speed-accuracy.md, "``hydraulics.max_pressure_change``"): ``max_pressure_change = 5``
(at the §4 bar's 0.1 MPa, 0.5 MPa per step; a pore's pressure at most x6 per step above it), 3.8
times the largest change of an accepted step over the §4 bar's 17 s (1.31) and 2.5 times the §3
bar's (2.00), both measured relative to max(|P_i|, floor), which the part's scale can only raise; ``max_fraction_change = 0.5``, 2 times the §4 bar's largest (0.247). A sealed pore
squeezed as in the 651 MPa event (6,500 times the scale in one step) is refused.
"""

from __future__ import annotations

import numpy as np
from scipy import sparse
from scipy.sparse.csgraph import connected_components

from cosim.component import StepTooLargeError

__all__ = ["DEFAULT_MAX_PRESSURE_CHANGE", "DEFAULT_MAX_FRACTION_CHANGE", "pressure_floor", "channel_parts", "part_scale", "check_step_change"]

#: ``hydraulics.max_pressure_change``'s default [-] (module docstring)
DEFAULT_MAX_PRESSURE_CHANGE = 5.0
#: ``hydraulics.max_fraction_change``'s default [-] (module docstring)
DEFAULT_MAX_FRACTION_CHANGE = 0.5


def pressure_floor(options) -> float:
    """The pressure [Pa] below which ``max_pressure_change`` is relative to it rather than to |P|:
    ``options.pressure_change_floor``, or the network's pressure scale (the largest of the initial
    pressure and the pressure-held faces' values)."""
    if options.pressure_change_floor is not None:
        return float(options.pressure_change_floor)
    return max([float(options.initial_pressure)] + [float(bc.value) for _, bc in options.pressure_boundaries()])


def channel_parts(n, i, j, open_channels):
    """``(label (V,), count)``: the connected parts of a network of ``n`` pores through its open
    channels (``i``, ``j`` of the channels, ``open_channels`` bool)."""
    graph = sparse.coo_matrix((np.ones(int(np.count_nonzero(open_channels))), (i[open_channels], j[open_channels])),
                              shape=(n, n))
    count, label = connected_components(graph, directed=False)
    return label, count


def part_scale(pressure, label, count) -> np.ndarray:
    """Per pore (V,) [Pa], the largest |P| of ``pressure`` in its connected part (``label``, ``count``
    of :func:`channel_parts`): the range that flow through the network alone can bring into a pore
    within a step (a sealed pore: its own |P|)."""
    largest = np.zeros(count)
    np.maximum.at(largest, label, np.abs(pressure))
    return largest[label]


def check_step_change(options, dt, p_old, p_new, a_old=None, a_new=None, scale=None) -> None:
    """Raise :class:`cosim.component.StepTooLargeError` naming the pore, its change and the option when
    the step of ``dt`` [s] from pressures ``p_old`` to ``p_new`` (V,) [Pa] (and liquid fractions
    ``a_old`` to ``a_new``, two phases) passes ``options.max_pressure_change`` or
    ``options.max_fraction_change`` (module docstring); None bounds nothing. ``scale`` (V,) [Pa]: the
    pressure each pore's change is relative to below the floor (:func:`part_scale` of ``p_old``; |P| if None)."""
    bound = options.max_pressure_change
    if bound is not None and len(p_old):
        floor = pressure_floor(options)
        ratio = np.abs(p_new - p_old) / np.maximum(np.abs(p_old) if scale is None else scale, floor)
        k = int(np.argmax(ratio))
        if not ratio[k] <= bound:  # (a NaN is refused too)
            raise StepTooLargeError(
                f"hydraulics: pore {k}'s pressure would change from {p_old[k]:.4g} to {p_new[k]:.4g} Pa in the step of "
                f"{dt:.3g} s, {ratio[k]:.3g} x its pressure scale (floor {floor:.4g} Pa) > "
                f"hydraulics.max_pressure_change = {bound:g}; take a smaller step")
    bound = options.max_fraction_change
    if bound is not None and a_old is not None and len(a_old):
        change = np.abs(a_new - a_old)
        k = int(np.argmax(change))
        if not change[k] <= bound:
            raise StepTooLargeError(
                f"hydraulics: pore {k}'s liquid fraction would change from {a_old[k]:.4g} to {a_new[k]:.4g} in the step "
                f"of {dt:.3g} s, > hydraulics.max_fraction_change = {bound:g}; take a smaller step")
