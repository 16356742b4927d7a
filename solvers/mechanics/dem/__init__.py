"""Bonded discrete element mechanics (``mechanics.dem``): soft spheres, cohesive bonds, leapfrog.

The paper's §2.1 model (Krzaczek & Tejchman 2023, YADE's CohFrictMat after Nitka & Tejchman):
``kn = E_c 2 Ra Rb / (Ra + Rb)``, ``ks = nu_c kn``, bond strengths ``T Rmin^2`` and
``C Rmin^2 + mu Fn``, brittle break, Coulomb friction after it, Cundall local damping.
:func:`create` is the factory registered as the entry point ``mechanics.dem``.
"""

from __future__ import annotations

from .component import DemMechanics
from .options import BoundaryOptions, DemOptions, parse_options

__all__ = ["BoundaryOptions", "DemMechanics", "DemOptions", "create", "parse_options"]


def _scene_has(scene, section: str) -> bool:
    if scene is None:
        return False
    if isinstance(scene, dict):
        return scene.get(section) is not None
    return getattr(scene, section, None) is not None


def create(options: dict, context) -> DemMechanics:
    """Bonded DEM: soft spheres, cohesive bonds (YADE CohFrictMat), leapfrog, dynamic or quasi-static.

    Builds a :class:`DemMechanics` from the ``[mechanics]`` options and a :class:`cosim.component.BuildContext`.
    ``thermal_expansion`` / ``fluid_forces`` left unset are switched on when the scene has a
    ``thermal`` / ``hydraulics`` section or prescribes ``particle.temperature`` / ``particle.fluid_force``.
    """
    opts = parse_options(options)
    update = {}
    if opts.thermal_expansion is None:
        update["thermal_expansion"] = _scene_has(context.scene, "thermal") or "particle.temperature" in context.prescribed
    if opts.fluid_forces is None:
        update["fluid_forces"] = _scene_has(context.scene, "hydraulics") or "particle.fluid_force" in context.prescribed
    return DemMechanics(context.specimen, context.materials, opts.model_copy(update=update))
