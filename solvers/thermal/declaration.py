"""What ``thermal.fvm`` and ``thermal.fem`` add to the framework: fields, options, material constants and reads."""

from __future__ import annotations

import numpy as np

from cosim.declaration import Declaration, MaterialConstant, Read, field
from solvers.thermal.options import ThermalOptions

FIELDS = (
    field("cell.temperature", np.float64, (), "K", "cell temperature"),
    field("particle.temperature", np.float64, (), "K", "volume mean temperature of the particle's solid cells"),
)

MATERIALS = (
    MaterialConstant("density", "kg/m^3", 1.0, 1.0e5, 2600.0, "sphere density rho"),
    MaterialConstant("thermal_conductivity", "W/(m K)", 1.0e-3, 1.0e4, 3.0, "lambda_s"),
    MaterialConstant("heat_capacity", "J/(kg K)", 10.0, 1.0e5, 850.0, "isobaric specific heat c_p,s"),
)


#: what advection reads: interior channels, contact channels and boundary faces [kg/s]
FLUX_FIELDS = ("channel.mass_flux", "contact_channel.mass_flux", "boundary.mass_flux")
#: the same per phase (a two-phase network's), in the order of FLUX_FIELDS: read with advection when
#: published, so that each phase is upwinded by its own flux with its own specific heat
LIQUID_FLUX_FIELDS = ("channel.liquid_mass_flux", "contact_channel.liquid_mass_flux", "boundary.liquid_mass_flux")
GAS_FLUX_FIELDS = ("channel.gas_mass_flux", "contact_channel.gas_mass_flux", "boundary.gas_mass_flux")
PHASE_FLUX_FIELDS = LIQUID_FLUX_FIELDS + GAS_FLUX_FIELDS
#: the pore fluid state of the hydraulics (liquid fraction, liquid and gas densities)
FLUID_FIELDS = ("vp.liquid_fraction", "vp.liquid_density", "vp.gas_density")

DECLARATION = Declaration(
    physics="thermal",
    options=ThermalOptions,
    fields=FIELDS,
    materials=MATERIALS,
    reads=tuple(Read(n, required=False, reader="thermal advection",
                     fix="enable [hydraulics] or set thermal.advection = false") for n in FLUX_FIELDS)
    + tuple(Read(n, required=False, reader="thermal advection (per phase, when published)",
                 fix="enable [hydraulics] or set thermal.advection = false") for n in PHASE_FLUX_FIELDS)
    + tuple(Read(n, required=False, reader="thermal",
                 fix="enable [hydraulics] or set thermal.fluid_from_hydraulics = false") for n in FLUID_FIELDS),
    writes=("cell.temperature", "particle.temperature"),
    on_mesh=True,
    order=2,
    description="heat transfer on the shared mesh",
)
