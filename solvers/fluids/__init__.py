"""Fluid property backends (equations of state + transport) and the two-phase pore split.

>>> from solvers.fluids import fluid_model, split_two_phase
>>> water = fluid_model("peng_robinson", "water")        # PR 1976 + Péneloux (SRK form)
>>> air = fluid_model("peng_robinson", "air")
>>> water.density(1e6, 293.15)                           # kg/m^3

Backends (registered in the entry-point group ``cosim.fluids``, :func:`backends`): "peng_robinson",
"coolprop" (HEOS, ``tabular=True`` for TTSE tables), "thermo" (thermo's PR, a slow cross-check), "linear". Fluids: "water", "air". Every model has
density(P, T), pressure(rho, T), dpressure_ddensity(rho, T), dynamic_viscosity(P, T),
thermal_conductivity(P, T), isobaric_heat_capacity(P, T) on numpy arrays, SI units; transport
is constant unless ``transport="coolprop"``.
"""

from __future__ import annotations

from .model import CANONICAL_FLUIDS, ConstantTransport, CoolPropTransport, FluidModel
from .two_phase import split_two_phase

__all__ = ["fluid_model", "scene_fluids", "split_two_phase", "FluidModel", "ConstantTransport",
           "CoolPropTransport", "BACKENDS", "FLUIDS"]

def backends() -> dict:
    """The registered equations of state: ``{name: EntryPoint}`` of the entry-point group
    ``cosim.fluids`` (:func:`cosim.registry.fluid_backends`); a third-party package adds one in its
    own pyproject.toml as ``"name" = "package.module:factory"``, ``factory(fluid, **params) -> FluidModel``."""
    from cosim import registry

    return registry.fluid_backends()


def __getattr__(name):
    if name == "BACKENDS":  # the registered names, in the order of the entry points
        return tuple(sorted(backends()))
    raise AttributeError(name)


FLUIDS = CANONICAL_FLUIDS


def fluid_model(backend: str, fluid: str, **params) -> FluidModel:
    """The fluid model of the registered equation of state ``backend`` for ``fluid``.

    ``params`` go to the backend: for "peng_robinson" and "thermo" any PengRobinsonConstants
    field (critical_temperature [K], critical_pressure [Pa], acentric_factor, molar_mass
    [kg/mol], volume_shift [m^3/mol], peneloux = "srk" | "pr" | "none"), and for
    "peng_robinson" also root = "stable" | "liquid" | "vapour"; for "coolprop" tabular = False |
    True (= "ttse") | "bicubic"; for "linear" any LinearConstants field. All take
    transport = "constant" (default) | "coolprop" | a ConstantTransport | a table of its three
    constants (dynamic_viscosity [Pa s], thermal_conductivity [W/(m K)], isobaric_heat_capacity [J/(kg K)]).
    """
    found = backends()
    if backend not in found:
        raise ValueError(f"unknown fluid backend {backend!r}; allowed: {', '.join(sorted(found))}")
    if fluid not in FLUIDS:
        raise ValueError(f"unknown fluid {fluid!r}; allowed: {', '.join(FLUIDS)}")
    try:
        return found[backend].load()(fluid, **params)
    except TypeError as error:            # an unknown keyword: say which backend refused it
        raise ValueError(f"fluid backend {backend!r}: {error}") from None


def scene_fluids(choices: dict | None = None) -> dict[str, FluidModel]:
    """The pore fluids ``{"water": model, "air": model}`` of a scene's ``[fluids]`` choices
    (:meth:`cosim.scene.FluidsSection.choices`; None: its defaults, PR water on its liquid root and
    PR air); a bad choice raises ValueError naming ``fluids.<fluid>``."""
    if choices is None:
        from cosim.scene import FluidsSection

        choices = FluidsSection().choices()
    models = {}
    for fluid, choice in choices.items():
        params = dict(choice)
        try:
            models[fluid] = fluid_model(params.pop("eos"), fluid, **params)
        except ValueError as err:
            raise ValueError(f"fluids.{fluid}: {err}") from None
    return models
