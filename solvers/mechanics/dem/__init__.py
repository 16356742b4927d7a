"""Bonded discrete element mechanics (``mechanics.dem``): soft spheres, cohesive bonds, leapfrog.

The paper's §2.1 model (Krzaczek & Tejchman 2023, YADE's CohFrictMat after Nitka & Tejchman):
``kn = E_c 2 Ra Rb / (Ra + Rb)``, ``ks = nu_c kn``, bond strengths ``T Rmin^2`` and
``C Rmin^2 + mu Fn``, brittle break, Coulomb friction after it, Cundall local damping.
:func:`create` is the factory registered as the entry point ``mechanics.dem``.
"""

from __future__ import annotations

from .component import DemMechanics
from .declaration import DECLARATION
from .options import BoundaryOptions, DemOptions, parse_options

__all__ = ["BoundaryOptions", "DemMechanics", "DemOptions", "create", "parse_options"]


def create(options: dict, context) -> DemMechanics:
    """Bonded DEM: soft spheres, cohesive bonds (YADE CohFrictMat), leapfrog, dynamic or quasi-static.

    Builds a :class:`DemMechanics` from the ``[mechanics]`` options and a :class:`cosim.component.BuildContext`.
    ``thermal_expansion`` / ``fluid_forces`` left unset are switched on by the coupler when some
    component writes (or the scene prescribes) ``particle.temperature`` / ``particle.fluid_force``
    (:mod:`cosim.wiring`).
    """
    return DemMechanics(context.specimen, context.materials, parse_options(options))


create.declaration = DECLARATION
