"""What ``hydraulics.vpn`` and ``hydraulics.vpn_implicit`` add to the framework: fields, options and reads."""

from __future__ import annotations

import numpy as np

from cosim.declaration import Declaration, Read, field
from solvers.hydraulics.vpn.options import VpnOptions

F8 = np.float64
FIELDS = (
    field("particle.fluid_force", F8, (3,), "N", "pressure and wall-shear force of the fluid on the particle"),
    field("vp.pressure", F8, (), "Pa", "pore pressure shared by both phases"),
    field("vp.liquid_fraction", F8, (), "1", "liquid volume fraction of the pore"),
    field("vp.liquid_density", F8, (), "kg/m^3", "liquid phase density"),
    field("vp.gas_density", F8, (), "kg/m^3", "gas phase density"),
    field("channel.mass_flux", F8, (), "kg/s", "total mass flow rate, positive from first to second cell"),
    field("channel.liquid_mass_flux", F8, (), "kg/s", "liquid mass flow rate, first to second cell"),
    field("channel.gas_mass_flux", F8, (), "kg/s", "gas mass flow rate, first to second cell"),
    field("contact_channel.mass_flux", F8, (), "kg/s",
          "total mass flow rate through a contact channel, positive from its first to its second pore"),
    field("contact_channel.liquid_mass_flux", F8, (), "kg/s", "liquid mass flow rate, first to second pore"),
    field("contact_channel.gas_mass_flux", F8, (), "kg/s", "gas mass flow rate, first to second pore"),
    field("contact_channel.aperture", F8, (), "m", "hydraulic aperture h0 + opening of the contact channel"),
    field("boundary.mass_flux", F8, (), "kg/s",
          "fluid mass flow rate through a boundary face, positive out of the specimen (0 on solid faces)"),
    field("boundary.liquid_mass_flux", F8, (), "kg/s", "liquid mass flow rate out through a boundary face"),
    field("boundary.gas_mass_flux", F8, (), "kg/s", "gas mass flow rate out through a boundary face"),
)

DECLARATION = Declaration(
    physics="hydraulics",
    options=VpnOptions,
    fields=FIELDS,
    reads=(
        Read("cell.volume_rate", required=True, reader="hydraulics",
             fix="the coupler publishes it when the run has a mesh"),
        Read("cell.temperature", required=False, reader="hydraulics",
             fix="enable [thermal] or set hydraulics.read_temperature = false"),
    ),
    writes=tuple(s.name for s in FIELDS),
    on_mesh=True,
    order=1,
    description="virtual pore network",
)
