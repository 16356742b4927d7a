"""Options of the bonded DEM component (the ``[mechanics]`` table of a scene), validated by pydantic.

A misspelt or unknown key is refused with a message naming ``mechanics.<key>`` and the allowed keys.
Defaults and their sources:

* ``damping = 0.08``: Cundall's local non-viscous damping alpha_d; "always 0.08" in Krzaczek &
  Tejchman (2023, §2.1), where the loading velocity then does not affect the results.
* ``safety = 0.8``: fraction of the critical step sqrt(m/K); YADE's GlobalStiffnessTimeStepper
  default ``timestepSafetyCoefficient``.
* ``tolerance = 1e-3``: unbalanced-force ratio for quasi-static relaxation (YADE's
  ``unbalancedForce()``; 1e-2 is the usual "equilibrium" threshold, we take ten times tighter).
* ``relaxation_damping = 0.3``: local damping used only for quasi-static relaxation, where the
  dynamics is fictitious and heavier damping converges faster (alpha_d <= 0.4 is common in YADE).
* ``rattler_contacts = 3``: in a quasi-static relaxation a free sphere touched by no pair (bond or
  contact carrying force) is held at rest, one touched by fewer than 3 does not rotate
  (``kernels.hold_rattlers``): under an external (fluid) force a loose sphere has no equilibrium,
  and with no contact moments a sphere on one or two pairs rolls about them under any tangential
  load; 3 non-collinear pairs are the fewest that fix a sphere's rotation. A cluster of free spheres
  joined to no fixed or prescribed one (a fragment, or the whole bar once its ends broke off) has no
  equilibrium under a net fluid force or moment: it gets inertia relief (``floating.relieve_floating``:
  its resultant is taken by its rigid-body acceleration, its rigid motion is held). 0 turns all three off.
* ``neighbour_skin = 0.15``: Verlet skin for new (non-bonded) contacts, as a fraction of the mean radius.
* ``bond_reference = "expanding"``: the rest overlap of a persistent pair (its overlap as built, at
  which it is stress-free) expands with its two spheres, ``u0 (r_a + r_b) / (r0_a + r0_b)``, so that
  the packing as built, scaled by a uniform thermal strain, is stress-free again: a free body heated
  or cooled uniformly carries no stress (thermoelasticity), a body with fixed ends carries
  ``E_c beta dT`` over the centre distance. ``"fixed"``: the rest overlap stays as built (a rest length
  that does not expand); a uniform temperature change then loads every bond by ``kn beta dT u0``,
  which differs between bonds of different overlap: on the §4 packing (u0 up to 0.43 of the centre
  distance) a free bar cooled by 39 K would carry bond strains of up to 1.4%, several times the
  failure strain (docs/paper_comparison.md §4).
"""

from __future__ import annotations

from typing import Literal

from pydantic import Field, field_validator

from cosim.mesh.geometry import BOUNDARY_TAGS as REGIONS
from cosim.options import StrictOptions, parse


class BoundaryOptions(StrictOptions):
    """A particle group with a kinematic condition.

    The group is the spheres reaching into the layer of ``thickness`` [m] at the box face
    ``region`` (e.g. ``zmin``: spheres with ``z - r <= box_zmin + thickness``), or an explicit list
    of particle ``indices``. ``kind``: ``fixed`` (no translation, no rotation), ``velocity``
    (translation at ``velocity`` [m/s], no rotation) or ``free``.
    """

    region: Literal[REGIONS] | None = None
    indices: list[int] | None = None
    thickness: float | None = Field(None, ge=0, le=10.0, description="layer thickness [m]; default: the largest radius")
    kind: Literal["fixed", "velocity", "free"] = "fixed"
    velocity: tuple[float, float, float] = (0.0, 0.0, 0.0)
    name: str | None = None

    @field_validator("indices")
    @classmethod
    def _nonnegative(cls, value):
        if value is not None and any(i < 0 for i in value):
            raise ValueError("particle indices must be >= 0")
        return value

    def model_post_init(self, __context) -> None:
        if (self.region is None) == (self.indices is None):
            raise ValueError("give exactly one of region (one of " + ", ".join(REGIONS) + ") or indices")


class DemOptions(StrictOptions):
    """Options of ``mechanics.dem``; SI units."""

    mode: Literal["dynamic", "quasi_static"] = "dynamic"
    damping: float = Field(0.08, ge=0, lt=1, description="Cundall local damping alpha_d [-]")
    safety: float = Field(0.8, gt=0, le=1, description="max_dt = safety * min sqrt(m/K) [-]")
    gravity: tuple[float, float, float] = (0.0, 0.0, 0.0)
    boundaries: list[BoundaryOptions] = []
    thermal_expansion: bool | None = Field(None, description="read particle.temperature; None: from the scene")
    fluid_forces: bool | None = Field(None, description="read particle.fluid_force; None: from the scene")
    reference_temperature: float | None = Field(
        None, gt=0, le=1.0e4, description="T_ref [K]; None: the particle.temperature of the first receive (the initial exchange)")
    neighbour_skin: float = Field(0.15, gt=0, le=10.0, description="Verlet skin / mean radius [-]")
    tolerance: float = Field(1e-3, gt=0, lt=1, description="quasi-static unbalanced-force ratio [-]")
    max_iterations: int = Field(100_000, ge=1, le=100_000_000, description="quasi-static relaxation cap per step")
    relaxation_damping: float = Field(0.3, ge=0, lt=1, description="local damping during quasi-static relaxation [-]")
    rattler_contacts: int = Field(3, ge=0, le=12, description="quasi-static: fewer pairs: no rotation, none: held; unsupported clusters: inertia relief; 0: off [-]")
    bond_reference: Literal["expanding", "fixed"] = Field(
        "expanding", description="the rest overlap of a persistent pair: expanding with its spheres' thermal radii "
        "(a uniformly heated free body stays stress-free) or fixed as built")
    thermal_increment: float | None = Field(
        None, gt=0, le=0.1, description="quasi-static: largest thermal radius change |dr/r| per relaxation; a step's "
        "change of the radii is applied in equal sub-increments, each relaxed (None: all at once) [-]")


def parse_options(options: dict | DemOptions | None, section: str = "mechanics") -> DemOptions:
    """Validate ``options``; a bad key or value raises ``ValueError`` naming ``section.<key>``."""
    return parse(DemOptions, options, section, drop=("backend",))  # the scene's selector is not an option
