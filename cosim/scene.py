"""Scene: the validated description of a run, read from and written to TOML, with dotted overrides.

A scene lists the physics it needs; a missing section means that physics is off::

    [specimen]   size, radius_range, porosity | n, overlap, seed, bond_factor   (or file = "packing.csv")
    [mesh]       resolution (surface points per sphere), pore_points
    [mesh.remesh]  quality, on_bond_break, min_interval
    [materials.NAME]   solid constants (see cosim.materials.Material), in the order of material index
    [mechanics] [hydraulics] [thermal]   backend = "...", then that backend's own options (one section
                 per registered physics: a package that registers "chemistry.x" adds [chemistry])
    [fluids]     water, air: eos = "..." (registered in cosim.fluids) and its parameters, used by every backend
    [prescribed] field name = constant value, for fields no component writes
    [coupling]   scheme, dt [s] (macro step), safety, order, tolerance, max_iterations, acceleration,
                 relaxation, coupling_fields, adaptive, dt_min, dt_max, max_substeps
    [time]       end [s]
    [output]     file, every | interval, checkpoint_every, fields, particles, postprocess

Bad input raises :class:`SceneError` whose message is one line naming the key, the value and what
is allowed.
"""

from __future__ import annotations

import functools
from typing import Annotated, Any, Literal

import tomli_w
from pydantic import BaseModel, ConfigDict, Field, ValidationError, create_model, field_validator, model_validator

from cosim.fields import FieldConflictError, UnknownFieldError, field_spec, vocabulary
from cosim.materials import Material, material_model
from cosim.options import format_validation_error, non_finite_key, one_line, refuse_coercion


def physics_sections() -> tuple[str, ...]:
    """The scene's physics sections, one per registered physics (:func:`cosim.registry.physics_sections`)."""
    from cosim import registry

    return registry.physics_sections()


class SceneError(ValueError):
    """Invalid scene input; the message is one line naming the key, the value and what is allowed."""


#: sizes [m]: a specimen edge or sphere radius beyond this is not an aggregate-scale specimen
MAX_LENGTH = 10.0
#: spheres in one specimen: the DEM and the packing relaxation take hours beyond this (see BENCHMARKS.md)
MAX_SPHERES = 200_000
#: cells of a structured mesh (6 per cube): about 1 kB each in the solvers, so 2e6 cells ~ 2 GB
MAX_STRUCTURED_CELLS = 2_000_000
#: macro steps of a run: each writes statistics and may write a frame; beyond this a run never ends
MAX_MACRO_STEPS = 10_000_000


class _Strict(BaseModel):
    model_config = ConfigDict(extra="forbid", allow_inf_nan=False)

    @model_validator(mode="before")
    @classmethod
    def _no_coercion(cls, data):
        return refuse_coercion(cls, data)


PositiveLength = Annotated[float, Field(gt=0, le=MAX_LENGTH, allow_inf_nan=False)]
CubeCount = Annotated[int, Field(ge=1, le=10_000)]


class SpecimenSection(_Strict):
    file: str | None = Field(None, description="packing file (CSV x,y,z,r[,material] or HDF5) instead of generating one")
    size: tuple[PositiveLength, PositiveLength, PositiveLength] | None = Field(
        None, description="box edge lengths [m], lower corner at the origin")
    radius_range: tuple[PositiveLength, PositiveLength] | None = Field(None, description="(rmin, rmax) [m]")
    porosity: float | None = Field(None, gt=0, lt=1, description="target porosity [-]")
    n: int | None = Field(None, gt=1, le=MAX_SPHERES, description="number of spheres (instead of a porosity)")
    overlap: float = Field(0.4, ge=0, lt=1, description="largest overlap as a fraction of the smaller radius")
    bond_factor: float = Field(1.0, gt=0, description="bond spheres with |xi - xj| <= factor (ri + rj)")
    seed: int = Field(0, ge=0, description="random seed of the packing")
    cut: bool = Field(False, description="spheres may cross the box faces (a specimen cut from a larger body)")

    @model_validator(mode="after")
    def _complete(self):
        if self.porosity is not None and self.n is not None:
            raise ValueError(f"porosity = {self.porosity} and n = {self.n} exclude each other: give one")
        if self.radius_range is not None and self.radius_range[0] > self.radius_range[1]:
            raise ValueError(f"radius_range = {list(self.radius_range)}: need rmin <= rmax")
        if self.file is not None and (self.size is not None or self.radius_range is not None):
            raise ValueError("file = ... reads the packing: drop size and radius_range")
        if self.file is None:
            if self.size is None:
                raise ValueError("give file = ... or size = [x, y, z]")
            if self.radius_range is not None and self.porosity is None and self.n is None:
                raise ValueError("give porosity = ... or n = ... (number of spheres)")
        return self

    def has_spheres(self) -> bool:
        return self.file is not None or self.radius_range is not None


class RemeshSection(_Strict):
    """When the moving mesh is rebuilt (see couplers.remesh_policy)."""

    quality: float = Field(0.2, gt=0, lt=1, description="remesh when a cell's V / V_built falls (or is predicted to "
                           "fall within the next macro step) below this [-]")
    on_bond_break: bool = Field(True, description="remesh when bonds break (bond.state changes), to open the crack")
    min_interval: float = Field(0.0, ge=0, description="at least this long between bond-break remeshes [s]")


class MeshSection(_Strict):
    resolution: int = Field(16, ge=8, le=1000, description="surface points per sphere (speed vs accuracy; see BENCHMARKS.md)")
    pore_points: bool = Field(True, description="also place points in the pore space at the surface spacing, so that "
                              "fluid cells shrink with the resolution in every direction (see cosim.mesh.builder)")
    structured: tuple[CubeCount, CubeCount, CubeCount] | None = Field(
        None, description="instead of a packing mesh: the box split in nx x ny x nz cubes of six "
        "tetrahedra, all FLUID (continuum verification of the pore network; no spheres)")
    remesh: RemeshSection = RemeshSection()

    @field_validator("structured")
    @classmethod
    def _not_too_many(cls, value):
        if value is not None and 6 * value[0] * value[1] * value[2] > MAX_STRUCTURED_CELLS:
            cells = 6 * value[0] * value[1] * value[2]
            raise ValueError(f"{cells:.3g} cells; at most {MAX_STRUCTURED_CELLS:.0e} (about 1 kB of memory per cell)")
        return value


class PhysicsSection(BaseModel):
    """``backend`` plus that backend's own options (validated by the backend when it is built)."""

    model_config = ConfigDict(extra="allow")
    backend: str

    def options(self) -> dict[str, Any]:
        return dict(self.model_extra or {})


class CouplingSection(_Strict):
    """``[coupling]``: the scheme and its time stepping (see couplers/ and docs/coupling.md)."""

    scheme: str = Field("lie", description="coupling scheme, registered in the entry-point group cosim.couplers: "
                        "lie, strang, jacobi, implicit")
    dt: float = Field(gt=0, description="macro step [s] (the first one, with adaptive = true)")
    safety: float = Field(0.9, gt=0, le=1, description="sub-steps are at most safety * max_dt")
    order: list[str] | None = Field(None, description="component order within a macro step")
    tolerance: float = Field(1e-6, gt=0, description="implicit: relative residual ||H(x) - x|| / ||H(x)|| per coupling field")
    max_iterations: int = Field(50, ge=1, le=10_000, description="implicit: fixed-point iterations per macro step")
    acceleration: Literal["none", "aitken", "iqn-ils"] = Field(
        "iqn-ils", description="implicit: none (plain fixed point), aitken (dynamic relaxation) or iqn-ils (quasi-Newton)")
    relaxation: float = Field(0.5, gt=0, le=1, description="implicit: relaxation of the first iteration (aitken, iqn-ils)")
    coupling_fields: list[str] | None = Field(
        None, description="implicit: fields iterated to convergence (default: every field one component writes and another reads)")
    adaptive: bool = Field(False, description="retry a failed macro step with half the step; grow it back after successes")
    dt_min: float | None = Field(None, gt=0, description="adaptive: smallest macro step [s] (default 1e-6 dt)")
    dt_max: float | None = Field(None, gt=0, description="adaptive: largest macro step [s] (default dt)")
    max_substeps: float = Field(1e6, ge=1, description="refuse a component that needs more sub-steps per macro step")

    @field_validator("scheme")
    @classmethod
    def _registered(cls, scheme):
        from cosim import registry

        known = registry.couplers()
        if scheme not in known:
            raise ValueError(f"unknown coupling scheme; allowed: {', '.join(sorted(known)) or 'none installed'}")
        return scheme

    @field_validator("coupling_fields")
    @classmethod
    def _known_fields(cls, names):
        for name in names or []:
            try:
                field_spec(name)
            except UnknownFieldError as err:
                raise ValueError(str(err)) from None
        if names is not None and not names:
            raise ValueError("give at least one field, or leave coupling_fields out for all exchanged fields")
        return names

    @model_validator(mode="after")
    def _steps(self):
        dt_max = self.dt if self.dt_max is None else self.dt_max
        dt_min = 1e-6 * self.dt if self.dt_min is None else self.dt_min
        if dt_min > dt_max:
            raise ValueError(f"coupling.dt_min = {dt_min} exceeds coupling.dt_max = {dt_max}: dt_min must not exceed dt_max")
        if self.adaptive and not dt_min <= self.dt <= dt_max:
            raise ValueError(f"coupling.dt = {self.dt} must lie in [dt_min, dt_max] = [{dt_min}, {dt_max}]")
        return self


class FluidSection(BaseModel):
    """One pore fluid: its registered equation of state ``eos`` (entry-point group ``cosim.fluids``)
    and that backend's parameters (``root``, ``transport``, ``tabular``, reference constants, ...),
    checked when the fluid is built (:func:`solvers.fluids.fluid_model`)."""

    model_config = ConfigDict(extra="allow", frozen=True)
    eos: str = Field("peng_robinson", description="equation of state, registered in cosim.fluids")

    @field_validator("eos")
    @classmethod
    def _registered(cls, eos):
        from cosim import registry

        known = sorted(registry.fluid_backends())
        if eos not in known:
            raise ValueError(f"unknown equation of state; allowed: {', '.join(known) or 'none installed'}")
        return eos

    def parameters(self) -> dict[str, Any]:
        return dict(self.model_extra or {})


class FluidsSection(_Strict):
    """``[fluids]``: the scene's pore fluids, each chosen once and used by every backend (the
    hydraulics' liquid and gas, the thermal fluid constants). Default: Peng–Robinson + Péneloux
    water on its liquid root (the paper's EOS) and Peng–Robinson air."""

    water: FluidSection = FluidSection(eos="peng_robinson", root="liquid")
    air: FluidSection = FluidSection(eos="peng_robinson")

    @model_validator(mode="before")
    @classmethod
    def _over_defaults(cls, data):
        """A table that keeps the default equation of state keeps its default parameters too
        (``fluids.water.transport = "coolprop"`` stays on the liquid root)."""
        if not isinstance(data, dict):
            return data
        data = dict(data)
        for name, given in data.items():
            default = cls.model_fields[name].default if name in cls.model_fields else None
            if isinstance(given, dict) and default is not None and given.get("eos", default.eos) == default.eos:
                data[name] = {"eos": default.eos, **default.parameters(), **given}
        return data

    def choices(self) -> dict[str, dict]:
        """``{"water": {"eos": ..., **parameters}, "air": {...}}`` (for :class:`cosim.component.BuildContext`)."""
        return {name: {"eos": f.eos, **f.parameters()} for name, f in (("water", self.water), ("air", self.air))}


class TimeSection(_Strict):
    end: float = Field(gt=0, description="end time [s]")


class OutputSection(_Strict):
    file: str | None = Field(None, description="HDF5 output file; default: <scene name>.h5 in the working folder")
    every: int = Field(1, ge=1, description="write a frame every this many macro steps")
    interval: float | None = Field(None, gt=0, allow_inf_nan=False,
                                   description="instead of every: write a frame at each multiple of this time [s]")
    checkpoint_every: int | None = Field(None, ge=1, description="write a checkpoint (for --restart) every this "
                                         "many macro steps; the run file keeps the latest")
    fields: list[str] | None = Field(None, description="fields to write (default: all published)")
    particles: bool = True
    postprocess: str | None = Field(None, description="'module:function' called with (output path, scene) after the run")

    @field_validator("fields")
    @classmethod
    def _known(cls, names):
        for name in names or []:
            try:
                field_spec(name)
            except UnknownFieldError as err:
                raise ValueError(str(err)) from None
        return names

    @model_validator(mode="after")
    def _one_cadence(self):
        if self.interval is not None and "every" in self.model_fields_set:
            raise ValueError("give every (macro steps) or interval (seconds), not both")
        return self


class Scene(_Strict):
    """A validated scene. The physics sections (``mechanics``, ``hydraulics``, ``thermal``, and one
    per further registered physics) and the material constants come from the registered backends:
    :func:`scene_model` is this model with them; :func:`scene_from_dict` validates with it."""

    specimen: SpecimenSection
    mesh: MeshSection = MeshSection()
    materials: dict[str, Material] = Field(default_factory=lambda: {"default": Material()})
    fluids: FluidsSection = FluidsSection()
    prescribed: dict[str, Any] = Field(default_factory=dict)
    coupling: CouplingSection
    time: TimeSection
    output: OutputSection = OutputSection()

    @field_validator("prescribed", mode="before")
    @classmethod
    def _prescribed_flat(cls, values):
        """``--set prescribed.cell.temperature=300`` nests tables; field names are dotted keys."""
        if not isinstance(values, dict):
            return values

        def flat(node, prefix):
            for k, v in node.items():
                name = f"{prefix}.{k}" if prefix else str(k)
                if isinstance(v, dict):
                    yield from flat(v, name)
                else:
                    yield name, v

        return dict(flat(values, ""))

    @field_validator("prescribed")
    @classmethod
    def _prescribed_known(cls, values):
        for name, value in values.items():
            try:
                field_spec(name)
            except UnknownFieldError as err:
                raise ValueError(str(err)) from None
            if not _numeric(value):
                raise ValueError(f"prescribed.{name} = {value!r}: allowed: a number or a list of numbers")
        return values

    @model_validator(mode="after")
    def _consistent(self):
        if self.mesh.structured is not None and self.specimen.has_spheres():
            raise ValueError("mesh.structured is an all-fluid box without spheres: drop specimen.radius_range / file")
        if self.mesh.structured is None and not self.specimen.has_spheres():
            raise ValueError("specimen: give radius_range = [rmin, rmax] (or file = ...), or set mesh.structured")
        if self.time.end / self.coupling.dt > MAX_MACRO_STEPS:
            raise ValueError(f"time.end / coupling.dt = {self.time.end / self.coupling.dt:.3g} macro steps; "
                             f"at most {MAX_MACRO_STEPS:.0e}: raise coupling.dt or lower time.end")
        n = round(self.time.end / self.coupling.dt)
        if not self.coupling.adaptive and abs(n * self.coupling.dt - self.time.end) > 1e-9 * self.time.end:
            raise ValueError(f"time.end = {self.time.end} is not a whole number of macro steps coupling.dt = {self.coupling.dt}")
        if not self.physics():
            raise ValueError(f"no physics: add at least one of {', '.join(f'[{p}]' for p in physics_sections())}")
        if self.coupling.order is not None:
            repeated = sorted({p for p in self.coupling.order if self.coupling.order.count(p) > 1})
            if repeated:
                raise ValueError(f"coupling.order = {self.coupling.order} names {', '.join(repeated)} more than once")
            unknown = [p for p in self.coupling.order if p not in self.physics()]
            if unknown:
                raise ValueError(f"coupling.order names {unknown}, which are not sections of this scene ({self.physics()})")
        return self

    def physics(self) -> list[str]:
        """The physics sections present, in the default order."""
        return [p for p in physics_sections() if getattr(self, p, None) is not None]

    def to_toml(self) -> str:
        data = self.model_dump(mode="json")
        if "fluids" not in self.model_fields_set:  # the defaults: read back, the scene still has not chosen its fluids
            data.pop("fluids")
        return tomli_w.dumps(_drop_none(data))


@functools.lru_cache(maxsize=None)
def _scene_model(sections: tuple[str, ...], material: type) -> type[Scene]:
    return create_model("Scene", __base__=Scene, __doc__=Scene.__doc__,
                        materials=(dict[str, material], Field(default_factory=lambda: {"default": material()})),
                        **{p: (PhysicsSection | None, None) for p in sections})


def scene_model() -> type[Scene]:
    """:class:`Scene` with a section per registered physics and the declared material constants."""
    return _scene_model(physics_sections(), material_model())


def _numeric(value) -> bool:
    if isinstance(value, bool):
        return True
    if isinstance(value, (int, float)):
        return True
    return isinstance(value, list) and all(_numeric(v) for v in value)


def _drop_none(obj):
    if isinstance(obj, dict):
        return {k: _drop_none(v) for k, v in obj.items() if v is not None}
    if isinstance(obj, list):
        return [_drop_none(v) for v in obj]
    return obj


def scene_from_dict(data: dict) -> Scene:
    """Validate a scene dictionary; :class:`SceneError` (one line) if invalid.

    Infinities and NaN are refused anywhere in the scene (also in the backends' tables, which are
    validated later by the backends), and a misspelt table is named with the closest valid one.
    """
    if not isinstance(data, dict):
        raise SceneError(f"scene: expected a table of sections, got {type(data).__name__}")
    try:  # the vocabulary of the registered backends: a field declared twice differently is refused here
        vocabulary()
    except FieldConflictError as err:
        raise SceneError(one_line(str(err), 320)) from None
    try:
        model = scene_model()
        scene = model.model_validate(data)
    except ValidationError as err:
        raise SceneError(format_validation_error(err, model)) from None
    bad = non_finite_key(data)  # in the backends' tables, which the backends validate later
    if bad is not None:
        raise SceneError(one_line(f"{bad[0]} = {bad[1]!r}: allowed: a finite number"))
    return scene


# The file side (TOML text, dotted overrides), re-exported so that ``cosim.scene`` stays the one import.
from cosim.scene_io import apply_overrides, load_scene, parse_value, read_scene_text, save_scene  # noqa: E402,F401
