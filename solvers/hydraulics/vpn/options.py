"""Options of the virtual pore network (the ``[hydraulics]`` table of a scene), validated by pydantic.

A misspelt or unknown key, or a value outside what is allowed, raises :class:`ValueError` whose
message names the key as ``hydraulics.<key>`` and what is allowed. Example (TOML)::

    [hydraulics]
    backend = "vpn"                     # or "vpn_implicit" (single phase)
    gamma = 1.0                         # aperture reduction factor of eq. 2 [-]
    contact_aperture = 5e-7             # [m] residual aperture h0 of the contact channels
    aperture = "face"                   # or "gap": from the pore space, mesh-independent
    initial_pressure = 101325.0         # [Pa]
    initial_liquid_fraction = 0.8       # [-], 80 % water, 20 % air
    initial_temperature = 293.15        # [K], the pore temperature when thermal is off
    liquid = { backend = "peng_robinson", fluid = "water", root = "liquid" }
    gas = { backend = "peng_robinson", fluid = "air" }
    boundary.xmin = { kind = "pressure", value = 2e6, liquid_fraction = 1.0, temperature = 293.15 }
    boundary.xmax = { kind = "mass_flow", value = -1e-6 }    # [kg/s] INTO the specimen
    # faces not given: no flow

Defaults and their sources:

* ``gamma = 1``: the paper calibrates gamma per material (§2.2, eq. 2); 1 is the geometric aperture.
* ``aperture = "face"``: the paper's eq. 2 (its 3D analogue, :func:`cosim.mesh.geometry.channel_geometry`):
  apertures from the cell faces, so the network's permeability scales with the cell size squared
  and gamma is calibrated per mesh, as in the paper. ``"gap"``: aperture = the local gap of the
  pore space at the face (:func:`cosim.mesh.geometry.pore_gap`, the sum of the distances to the two
  nearest sphere surfaces), width = projected face area / gap, so each channel is the face's share
  of a slot flow and the permeability converges as the mesh is refined (needs a mesh built from a
  packing).
* ``contact_aperture = 5e-7 m`` (h0): the residual aperture of an intact contact channel
  (:mod:`cosim.mesh.contacts`, aperture h0 + opening); the intact 10%-porosity heat bar then has
  an effective permeability of 1.3e-17 m^2 (k = 106 m^-1 h0^3), mid-range for concrete
  (docs/hydraulics_contacts.md).
  ``contact_channels = true``: every sphere contact carries channels (false: they are closed).
* ``liquid`` / ``gas``: the scene's ``[fluids]`` water and air (:class:`cosim.scene.FluidsSection`,
  shared with every backend; default Peng–Robinson + Péneloux water on its liquid root, the paper's
  EOS, the liquid root because the VPN has no phase change, see :mod:`solvers.fluids.two_phase`,
  and PR air). Given here, they choose this backend's fluids when the scene has no ``[fluids]``.
* ``initial_pressure = 0.101325 MPa``, ``initial_temperature = 293.15 K``, ``initial_liquid_fraction = 1``.
* ``phases = "auto"``: single phase (liquid or gas) when the initial state and every pressure
  boundary hold only that phase, which skips the two-phase algebra; otherwise two-phase.
* ``geometry_tolerance = 1e-2``: the channel geometry (lengths, widths, face apertures) kept through
  moves of the mesh smaller than 1% of the smallest altitude of each cell, as the heat operator
  (``thermal.geometry_tolerance``); its error is in docs/speed-accuracy.md.
* ``reference_pressure = None``: the initial pressure; particle forces come from P − P_ref (the
  specimen is stress-free in its initial, fluid-filled state).
* ``max_pressure_change = 5``, ``pressure_change_floor = None``, ``max_fraction_change = 0.5``
  (``vpn_implicit``): a step that changes a pore's pressure by more than 5 times the larger of the
  largest pressure of its connected part and the network's pressure scale (the initial and held
  pressures), or its liquid
  fraction by more than 0.5, is refused with :class:`cosim.component.StepTooLargeError` (an
  adaptive coupler retries it smaller): a sealed pore squeezed within one step otherwise takes any
  pressure (:mod:`.step_bounds`; the scenes' largest ordinary changes in docs/speed-accuracy.md).
* ``max_refinements = None`` (``vpn_implicit``, the linear liquid only): each step's solve refined to
  the Newton tolerance; k limits it to k triangular-solve pairs where that leaves an estimated error below
  1e-6 of the pressure scale (:mod:`.implicit`, "Limited solves"; its cost and error in
  docs/speed-accuracy.md).
"""

from __future__ import annotations

from typing import Annotated, Any, Literal, Union

from pydantic import BaseModel, ConfigDict, Field, field_validator

from cosim.options import StrictOptions as _Strict
from cosim.options import face_boundary, parse
from solvers.hydraulics.apertures import DEFAULT_CONTACT_APERTURE

from .step_bounds import DEFAULT_MAX_FRACTION_CHANGE, DEFAULT_MAX_PRESSURE_CHANGE


class FluidChoice(BaseModel):
    """A phase's fluid model: ``backend`` and ``fluid`` of :func:`solvers.fluids.fluid_model`; any
    further key goes to the backend (e.g. ``root``, ``bulk_modulus``, ``transport``)."""

    model_config = ConfigDict(extra="allow", frozen=True)

    backend: str = "peng_robinson"
    fluid: Literal["water", "air"]

    @field_validator("backend")
    @classmethod
    def _registered(cls, backend):
        from cosim import registry

        known = sorted(registry.fluid_backends())
        if backend not in known:
            raise ValueError(f"allowed: {', '.join(known) or 'none installed'} (registered in cosim.fluids)")
        return backend

    def parameters(self) -> dict[str, Any]:
        return dict(self.model_extra or {})


class PressureBoundary(_Strict):
    """Pressure held on a specimen face [Pa]; fluid flowing in has this ``liquid_fraction`` [-]
    (default: the initial one) and ``temperature`` [K] (default: the initial one)."""

    kind: Literal["pressure"]
    value: float = Field(gt=0, le=1.0e10, description="pressure [Pa]")
    liquid_fraction: float | None = Field(None, ge=0, le=1, description="inflow liquid volume fraction [-]")
    temperature: float | None = Field(None, gt=0, le=1.0e4, description="inflow temperature [K]")


class MassFlowBoundary(_Strict):
    """A total mass flow rate ``value`` [kg/s] INTO the specimen through a face, shared over its
    fluid boundary faces by area. Inflow is of ``phase``; outflow (value < 0) takes the pore's
    mixture in proportion to its phase masses."""

    kind: Literal["mass_flow"]
    value: float = Field(ge=-1.0e3, le=1.0e3, description="mass flow rate into the specimen [kg/s]")
    phase: Literal["liquid", "gas"] = "liquid"


class NoFlowBoundary(_Strict):
    """An impervious face (the default)."""

    kind: Literal["no_flow"] = "no_flow"


BoundaryCondition = Annotated[Union[PressureBoundary, MassFlowBoundary, NoFlowBoundary], Field(discriminator="kind")]


#: conditions by specimen face; a face not given is impervious
Boundary = face_boundary(BoundaryCondition, NoFlowBoundary(), "Boundary",
                         "Conditions by specimen face; a face not given is impervious.")


class VpnOptions(_Strict):
    """Options of ``hydraulics.vpn`` and ``hydraulics.vpn_implicit``; SI units."""

    backend: Literal["vpn", "vpn_implicit"] | None = Field(None, description="which solver; checked by the factory")
    gamma: float = Field(1.0, gt=0, le=1.0e3, description="aperture reduction factor gamma of eq. 2 [-]")
    aperture: Literal["face", "gap"] = Field("face", description="channel apertures from the cell faces (eq. 2) or the pore gap")
    contact_aperture: float = Field(DEFAULT_CONTACT_APERTURE, ge=0,
                                    description="residual aperture h0 of an intact contact channel [m]")
    contact_channels: bool = Field(True, description="channels through the sphere contacts (false: closed)")
    liquid: FluidChoice | None = Field(None, description="the liquid's model; None: the scene's [fluids] water")
    gas: FluidChoice | None = Field(None, description="the gas's model; None: the scene's [fluids] air")
    phases: Literal["auto", "liquid", "gas", "two_phase"] = "auto"
    initial_pressure: float = Field(101325.0, gt=0, le=1.0e10, description="uniform initial pore pressure [Pa]")
    initial_liquid_fraction: float = Field(1.0, ge=0, le=1, description="uniform initial liquid fraction [-]")
    initial_temperature: float = Field(293.15, gt=0, le=1.0e4, description="initial (and, thermal off, constant) pore temperature [K]")
    read_temperature: bool | None = Field(None, description="read cell.temperature; None: when the scene has thermal")
    reference_pressure: float | None = Field(None, ge=0, le=1.0e10, description="particle forces from P - reference [Pa]; None: initial_pressure")
    pressure_force: Literal["faces", "volume_work"] = Field(
        "volume_work",
        description="the pore pressure's force on the particles: 'volume_work' (default) = sum over the pores of "
        "(P - P_ref) dV/dx of the pore's nodes on the particle, the transpose of the volume rate the network receives, "
        "so that the power on the particles is sum (P - P_ref) dV/dt: a conservative force, whose undrained stiffness "
        "is symmetric; 'faces' = (P - P_ref) A n on every pore-solid face (the paper's), not the derivative of the "
        "pore volumes: with water-filled pores it gives the coupled stiffness negative eigenvalues and a pulled "
        "packing's pressures grow without bound (docs/coupling.md)")
    boundary: Boundary = Boundary()
    geometry_tolerance: float = Field(
        1e-2, ge=0, le=0.1,
        description="the channels' lengths, widths and face apertures computed at the nodes of a moving mesh are kept "
        "while no node has moved by more than this fraction of the smallest altitude of a cell it belongs to (0: "
        "recomputed at every move); the contact openings and the pore volumes follow every move. Default 1e-2, as "
        "thermal.geometry_tolerance (docs/speed-accuracy.md)")
    # implicit backend only
    newton_tolerance: float = Field(1e-10, gt=0, lt=1, description="vpn_implicit: Newton stop, |mass residual| / pore mass [-]")
    max_newton_iterations: int = Field(50, ge=2, le=10_000, description="vpn_implicit: Newton iterations per step before giving up")
    pressure_solver: Literal["lu", "amg", "auto"] = Field(
        "auto", description="vpn_implicit, two phases: preconditioner of the pressure solves (auto: LU below 500,000 pores)")
    max_refinements: int | None = Field(
        None, ge=1, le=12,
        description="vpn_implicit, linear liquid: the step's linear solve stops after this many refinement steps "
        "(triangular-solve pairs) with the kept factors from the recycled start, instead of refining to "
        "newton_tolerance, when its estimated error is below 1e-6 of the pressure scale (else it refines on); a speed "
        "knob for steps far below the network's relaxation times (the DEM's step). Masses stay exactly conservative; "
        "the pressures carry the solve's error, 0.7 Pa after 40 DEM-length steps of the coupled benchmark at 1 "
        "(docs/speed-accuracy.md). None: to the tolerance")
    max_pressure_change: float | None = Field(
        DEFAULT_MAX_PRESSURE_CHANGE, gt=0, le=1.0e6,
        description="vpn_implicit: largest change of a pore's pressure in one step, relative to the larger of the "
        "largest |P| of its connected part at the step's start and pressure_change_floor [-]; a step beyond it is refused (StepTooLargeError: "
        "an adaptive coupler retries it smaller); None: unbounded (docs/speed-accuracy.md)")
    pressure_change_floor: float | None = Field(
        None, gt=0, le=1.0e10, description="vpn_implicit: the pressure [Pa] below which max_pressure_change is "
        "relative to this value rather than to |P|; None: the network's pressure scale, the largest of "
        "initial_pressure and the pressure-held faces' values")
    max_fraction_change: float | None = Field(
        DEFAULT_MAX_FRACTION_CHANGE, gt=0, le=1,
        description="vpn_implicit, two phases: largest change of a pore's liquid fraction in one step [-]; beyond it "
        "the step is refused as for max_pressure_change; None: unbounded")

    def pressure_boundaries(self):
        return [(tag, bc) for tag, bc in self.boundary.items() if bc.kind == "pressure"]


def parse_options(options: dict | VpnOptions | None, section: str = "hydraulics") -> VpnOptions:
    """Validate ``options``; a bad key or value raises ``ValueError`` naming ``section.<key>``."""
    return parse(VpnOptions, options, section)
