"""What ``mechanics.dem`` adds to the framework: its fields, options, material constants and reads."""

from __future__ import annotations

import numpy as np

from cosim.declaration import Declaration, MaterialConstant, Read, field
from solvers.mechanics.dem.options import DemOptions

#: the fields the DEM introduces (particle.position, .orientation, .radius are the framework's)
FIELDS = (
    field("particle.velocity", np.float64, (3,), "m/s", "translational velocity"),
    field("particle.angular_velocity", np.float64, (3,), "rad/s", "angular velocity"),
    field("bond.state", np.int8, (), "1", "0 intact, 1 broken in tension, 2 broken in shear"),
    field("assembly.stress", np.float64, (3, 3), "Pa", "Love-Weber average stress of the assembly"),
    field("assembly.broken_bonds_tension", np.int64, (), "1", "bonds broken in tension so far"),
    field("assembly.broken_bonds_shear", np.int64, (), "1", "bonds broken in shear so far"),
)

#: the constants of the paper's §2.1 contact law (bounds and defaults: cosim.materials.Material)
MATERIALS = (
    MaterialConstant("density", "kg/m^3", 1.0, 1.0e5, 2600.0, "sphere density rho"),
    MaterialConstant("young_modulus", "Pa", 1.0e3, 1.0e13, 11.0e9, "contact modulus E_c"),
    MaterialConstant("stiffness_ratio", "1", 0.0, 10.0, 0.2, "nu_c = ks / kn"),
    MaterialConstant("friction_angle", "deg", 0.0, 90.0, 18.0, "inter-particle friction angle mu_c"),
    MaterialConstant("cohesion", "Pa", 0.0, 1.0e11, 140.0e6, "cohesive contact stress C"),
    MaterialConstant("tensile_strength", "Pa", 0.0, 1.0e11, 26.0e6, "tensile contact stress T"),
    MaterialConstant("thermal_expansion", "1/K", 0.0, 1.0e-3, 1.0e-5, "linear thermal expansion beta"),
)

DECLARATION = Declaration(
    physics="mechanics",
    options=DemOptions,
    fields=FIELDS,
    materials=MATERIALS,
    reads=(
        Read("particle.temperature", required=False, reader="mechanics",
             fix="enable [thermal] or set mechanics.thermal_expansion = false"),
        Read("particle.fluid_force", required=False, reader="mechanics",
             fix="enable [hydraulics] or set mechanics.fluid_forces = false"),
    ),
    writes=("particle.position", "particle.velocity", "particle.angular_velocity", "particle.orientation",
            "particle.radius", "bond.state", "assembly.stress", "assembly.broken_bonds_tension",
            "assembly.broken_bonds_shear"),
    on_mesh=False,
    order=0,
    description="bonded DEM: soft spheres, cohesive bonds, leapfrog",
)
