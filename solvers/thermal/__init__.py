"""Heat transfer on the shared mesh: finite volumes (``thermal.fvm``) and a scikit-fem P1
cross-check (``thermal.fem``), with the same options (:class:`~solvers.thermal.options.ThermalOptions`)
and the same Component contract.

Reads (what the coupler finds a source for, :mod:`cosim.wiring`, unless an option says otherwise):
``channel.mass_flux``, ``contact_channel.mass_flux`` and ``boundary.mass_flux`` when advection is
on (thermal.fvm); ``vp.liquid_fraction``, ``vp.liquid_density``, ``vp.gas_density`` when the fluid
comes from hydraulics. Writes ``cell.temperature`` and ``particle.temperature`` (volume mean of each
particle's solid cells).
"""

from __future__ import annotations

from solvers.thermal.declaration import DECLARATION
from solvers.thermal.options import ThermalOptions, parse_options


def create_fvm(options: dict | None, context=None):
    """The ``thermal.fvm`` component from the ``[thermal]`` options and a :class:`cosim.component.BuildContext`."""
    from solvers.thermal.fvm import FiniteVolumeHeat

    return FiniteVolumeHeat(parse_options(options), context)


def create_fem(options: dict | None, context=None):
    """The ``thermal.fem`` component (scikit-fem P1, lumped mass): the same problem and contract."""
    from solvers.thermal.fem import FiniteElementHeat

    return FiniteElementHeat(parse_options(options), context)


create_fvm.declaration = DECLARATION
create_fem.declaration = DECLARATION

__all__ = ["ThermalOptions", "create_fem", "create_fvm", "parse_options"]
