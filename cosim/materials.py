"""Material constants of the solid phase, one table per material (SI units throughout).

:class:`Material` holds the constants of the built-in backends (the paper's concrete as defaults);
a constant that a registered backend declares (:class:`cosim.declaration.MaterialConstant`) and
that is not one of these is accepted too: :func:`material_model` adds it, with its bounds.
"""

from __future__ import annotations

import functools

from pydantic import BaseModel, ConfigDict, Field, create_model, model_validator

from cosim.options import refuse_coercion


class Material(BaseModel):
    """A solid material of the spheres. Every constant is optional: a solver that needs one that is
    missing says so when it is built. Defaults are concrete-like (aggregate-scale DEM of concrete,
    Nitka & Tejchman 2015 / Krzaczek & Tejchman; thermal values of dense aggregate)."""

    model_config = ConfigDict(extra="forbid", frozen=True, allow_inf_nan=False)

    # Bounds: what a solid can physically be, with a margin (osmium 22.6e3 kg/m^3, aerogels ~1 kg/m^3;
    # diamond 1.2e12 Pa, gels ~1e3 Pa; diamond 2.2e3 W/(m K); solids' c_p 100..5000 J/(kg K)). Values
    # outside are typing slips (1e30) that would also make the DEM's or the heat solver's step vanish.
    density: float = Field(2600.0, ge=1.0, le=1.0e5, description="sphere density rho [kg/m^3]")
    young_modulus: float = Field(11.0e9, ge=1.0e3, le=1.0e13, description="contact modulus E_c [Pa]; kn = E_c 2 Ra Rb / (Ra + Rb)")
    stiffness_ratio: float = Field(0.2, ge=0, le=10.0, description="nu_c = ks / kn [-]")
    friction_angle: float = Field(18.0, ge=0, lt=90, description="inter-particle friction angle mu_c [deg]")
    cohesion: float = Field(140.0e6, ge=0, le=1.0e11, description="cohesive contact stress C [Pa]; Fs_max = C Rmin^2 + tan(mu_c) Fn")
    tensile_strength: float = Field(26.0e6, ge=0, le=1.0e11, description="tensile contact stress T [Pa]; Fn_max = T Rmin^2")
    thermal_expansion: float = Field(1.0e-5, ge=0, le=1.0e-3, description="linear thermal expansion beta [1/K]")
    thermal_conductivity: float = Field(3.0, ge=1.0e-3, le=1.0e4, description="lambda_s [W/(m K)]")
    heat_capacity: float = Field(850.0, ge=10.0, le=1.0e5, description="isobaric specific heat c_p,s [J/(kg K)]")

    @model_validator(mode="before")
    @classmethod
    def _no_coercion(cls, data):
        return refuse_coercion(cls, data)


@functools.lru_cache(maxsize=None)
def _with(constants: tuple) -> type[Material]:
    if not constants:
        return Material
    extra = {c.name: (float | None, Field(c.default, ge=c.low, le=c.high, description=f"{c.description} [{c.unit}]"))
             for c in constants}
    return create_model("Material", __base__=Material, __doc__=Material.__doc__, **extra)


def material_model() -> type[Material]:
    """:class:`Material` with every constant the registered backends declare beyond its own."""
    from cosim import registry

    return _with(tuple(c for name, c in sorted(registry.material_constants().items()) if name not in Material.model_fields))
