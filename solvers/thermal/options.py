"""Options of the thermal component (the ``[thermal]`` table of a scene), validated by pydantic.

Every key is checked: a misspelt or unknown key, or a value outside what is allowed, raises a
:class:`ValueError` whose message names the key as ``thermal.<key>`` and what is allowed.

Example (TOML)::

    [thermal]
    backend = "fvm"                 # or "fem"
    scheme = "implicit"             # "explicit" | "implicit" (backward Euler) | "crank_nicolson" | "tr_bdf2"
    initial_temperature = 323.16    # [K]
    boundary.zmin = { kind = "temperature", value = 293.16 }
    boundary.zmax = { kind = "flux", value = 500.0 }    # [W/m^2], positive INTO the specimen
    fluid = { density = 998.2, thermal_conductivity = 0.598, heat_capacity = 4182.0 }   # default: [fluids] water
"""

from __future__ import annotations

from typing import Literal

from pydantic import Field, model_validator

from cosim.options import StrictOptions, face_boundary, parse


class BoundaryCondition(StrictOptions):
    """One specimen face: ``temperature`` (value [K]), ``flux`` (value [W/m^2] into the specimen)
    or ``adiabatic`` (no value)."""

    kind: Literal["temperature", "flux", "adiabatic"] = "adiabatic"
    value: float = Field(0.0, allow_inf_nan=False, description="[K] for temperature, [W/m^2] for flux")

    @model_validator(mode="after")
    def _bounded(self):
        given = "value" in self.model_fields_set
        if self.kind == "temperature" and not (given and 0 < self.value <= 1.0e4):  # 1e4 K: past any furnace
            raise ValueError(f"kind = 'temperature' needs value = T [K], 0 < T <= 1e4 (got {self.value if given else 'none'})")
        if self.kind == "flux" and not abs(self.value) <= 1.0e9:  # 1e9 W/m^2: 15x the Sun's surface
            raise ValueError(f"kind = 'flux': value = {self.value} W/m^2; allowed |value| <= 1e9")
        return self


#: conditions by specimen face; a face not given is adiabatic
Boundary = face_boundary(BoundaryCondition, BoundaryCondition(), "Boundary",
                         "Conditions by specimen face; a face not given is adiabatic.")


class FluidConstants(StrictOptions):
    """Pore-fluid properties used when they do not come from the hydraulic fields. A constant not
    given here is the scene's ``[fluids]`` water (liquid) or air (gas) at 0.101325 MPa and the
    initial temperature (:meth:`resolved`), so that one water serves every backend. The liquid
    density and the liquid fraction come from ``vp.*`` when hydraulics is wired; conductivities and
    heat capacities are always these constants (the paper keeps them constant, §3)."""

    density: float | None = Field(None, gt=0, le=1.0e5, description="liquid density rho_l [kg/m^3]")
    thermal_conductivity: float | None = Field(None, gt=0, le=1.0e4, description="liquid conductivity lambda_l [W/(m K)]")
    heat_capacity: float | None = Field(None, gt=0, le=1.0e5, description="liquid c_p,l [J/(kg K)]")
    liquid_fraction: float = Field(1.0, ge=0, le=1, description="liquid volume fraction when not from hydraulics [-]")
    gas_density: float | None = Field(None, gt=0, le=1.0e5, description="gas density rho_g [kg/m^3]")
    gas_thermal_conductivity: float | None = Field(None, gt=0, le=1.0e4, description="gas conductivity lambda_g [W/(m K)]")
    gas_heat_capacity: float | None = Field(None, gt=0, le=1.0e5, description="gas c_p,g [J/(kg K)]")

    def resolved(self, water, air, temperature: float, pressure: float = 101325.0) -> "FluidConstants":
        """Every constant not given, from the fluid models ``water`` and ``air`` at (``pressure`` [Pa],
        ``temperature`` [K]): rho(P, T), lambda(P, T), c_p(P, T)."""
        update = {}
        for prefix, model in (("", water), ("gas_", air)):
            for key, value in (("density", model.density), ("thermal_conductivity", model.thermal_conductivity),
                               ("heat_capacity", model.isobaric_heat_capacity)):
                if getattr(self, prefix + key) is None:
                    update[prefix + key] = float(value(pressure, temperature))
        return self.model_copy(update=update)


class ThermalOptions(StrictOptions):
    """The ``[thermal]`` options shared by ``thermal.fvm`` and ``thermal.fem``."""

    backend: Literal["fvm", "fem"] | None = Field(None, description="which solver; checked against the factory")
    scheme: Literal["explicit", "implicit", "crank_nicolson", "tr_bdf2"] = Field(
        "implicit",
        description="time scheme: 'implicit' = backward Euler (L-stable, first order); 'tr_bdf2' = L-stable second "
        "order; 'crank_nicolson' (second order, rings after a temperature step); 'explicit' (Fourier-limited)",
    )
    initial_temperature: float = Field(293.15, gt=0, le=1.0e4, description="uniform initial temperature [K]")
    boundary: Boundary = Boundary()
    advection: bool | None = Field(
        None, description="upwind advection in fluid cells from channel.mass_flux, contact_channel.mass_flux and "
        "boundary.mass_flux (inflow enthalpy); default: on when hydraulics is"
    )
    advection_scheme: Literal["upwind", "minmod", "van_leer"] = Field(
        "upwind",
        description="fvm: face temperature of the channel advection: 'upwind' (first order) or a TVD limiter "
        "('minmod', 'van_leer': second order where smooth, as a deferred correction bounded by the monotone limiter)",
    )
    fluid_from_hydraulics: bool | None = Field(
        None, description="read vp.liquid_fraction, vp.liquid_density, vp.gas_density; default: on when hydraulics is"
    )
    fluid: FluidConstants = FluidConstants()
    heat_capacity_average: Literal["volume", "mass"] = Field(
        "volume",
        description="fluid c_p over phases: 'volume' = sum alpha_i c_p,i (paper eq. 5); "
        "'mass' = sum alpha_i rho_i c_p,i / sum alpha_i rho_i (energy-consistent)",
    )
    nonorthogonal_correction: bool = Field(
        True,
        description="fvm: add the least-squares-gradient correction to the two-point flux, which makes it "
        "consistent on tetrahedra whose centroid line is not normal to the face",
    )
    correction_limiter: Literal["monotone", "none"] = Field(
        "monotone",
        description="fvm, with nonorthogonal_correction: 'monotone' = flux-corrected transport between the two-point "
        "and the corrected solution (no new extrema at any conductivity contrast or step with the implicit scheme; "
        "two solves per stage); 'none' = the linear correction (new extrema at high contrast)",
    )
    linear_solver: Literal["auto", "direct", "iterative"] = Field(
        "auto",
        description="implicit schemes: 'direct' = sparse LU (scipy SuperLU) kept while mesh, step and properties "
        "are unchanged; 'iterative' = conjugate gradients (BiCGSTAB with advection) preconditioned by classical AMG "
        "(pyamg), residual 1e-10 of the right-hand side, checked, with fallbacks; 'auto' = direct up to 5,000 "
        "unknowns, iterative above",
    )
    geometry_tolerance: float = Field(
        1e-2, ge=0, le=0.1,
        description="fvm: the conduction operator built at the nodes of a moving mesh is kept while no node has "
        "moved by more than this fraction of the smallest altitude of a cell it belongs to since it was built "
        "(0: rebuilt at every move); the heat capacities follow every move, so the energy balance stays exact. "
        "Default 1e-2: 1.1e-8 K after 30 DEM-step-long coupled steps of a 2,273-sphere pull with one build "
        "instead of 31 (BENCHMARKS.md, coupled THM step); YADE's FlowEngine keeps its triangulation up to "
        "meshUpdateInterval = 1000 steps or defTolerance = 5% cumulated volumetric strain",
    )
    safety: float = Field(
        1.0, gt=0, le=1,
        description="max_dt() = safety x the explicit stability limit (the coupler applies coupling.safety on top)",
    )


def parse_options(options: dict | ThermalOptions | None) -> ThermalOptions:
    """Validate ``options``; a ValueError naming ``thermal.<key>`` and what is allowed on bad input."""
    return parse(ThermalOptions, options, "thermal")


def resolve_fluid(options: ThermalOptions, context=None) -> ThermalOptions:
    """``options`` with every fluid constant not given taken from the scene's ``[fluids]``
    (``context.fluids``; their defaults without one) at the initial temperature."""
    fluid = options.fluid
    if None in (fluid.density, fluid.thermal_conductivity, fluid.heat_capacity, fluid.gas_density,
                fluid.gas_thermal_conductivity, fluid.gas_heat_capacity):
        from solvers.fluids import scene_fluids

        models = getattr(context, "fluids", None) or scene_fluids()
        fluid = fluid.resolved(models["water"], models["air"], options.initial_temperature)
    return options.model_copy(update={"fluid": fluid})
