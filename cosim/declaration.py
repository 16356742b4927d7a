"""What a backend adds to the framework, declared beside its factory.

A backend registered in the entry-point group ``cosim.components`` attaches a :class:`Declaration`
to its factory (``factory.declaration = Declaration(...)``). From the registered declarations the
framework assembles the field vocabulary (:func:`cosim.fields.vocabulary`), the physics sections
of the scene schema (:mod:`cosim.scene`), the material constants a ``[materials.*]`` table accepts
(:mod:`cosim.materials`), which physics need the shared mesh (:mod:`cosim.build`), ``cosim list``
and the wiring messages of the coupler (:mod:`cosim.wiring`)::

    create.declaration = Declaration(
        physics="chemistry",                              # the scene section [chemistry]
        options=ChemistryOptions,                         # a cosim.options.StrictOptions model
        fields=(field("cell.concentration", np.float64, (), "mol/m^3", "solute concentration"),),
        materials=(MaterialConstant("diffusivity", "m^2/s", 0.0, 1.0, 1e-9, "solute diffusivity"),),
        reads=(Read("cell.temperature", required=False, reader="chemistry",
                    fix="enable [thermal] or set chemistry.isothermal = true"),),
        writes=("cell.concentration",),
        on_mesh=True,
    )

A required read must have a source (a component writing it, the coupler, or ``[prescribed]``); an
optional read is connected by the coupler when it has one (:func:`cosim.wiring.resolve_reads`).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from cosim.fields import FieldSpec, field  # noqa: F401  (field is re-exported for declarations)


@dataclass(frozen=True)
class MaterialConstant:
    """A solid material constant a backend needs: ``name`` (the key of ``[materials.*]``), SI
    ``unit``, the allowed closed interval [``low``, ``high``], a ``default`` (None: no default; the
    backend refuses a material that lacks it) and a one-line ``description``."""

    name: str
    unit: str
    low: float
    high: float
    default: float | None = None
    description: str = ""

    def __post_init__(self):
        if not (np.isfinite(self.low) and np.isfinite(self.high) and self.low <= self.high):
            raise ValueError(f"material constant {self.name!r}: bounds [{self.low}, {self.high}] must be finite, low <= high")
        if self.default is not None and not self.low <= self.default <= self.high:
            raise ValueError(f"material constant {self.name!r}: default {self.default} outside [{self.low}, {self.high}]")


@dataclass(frozen=True)
class Read:
    """A field a backend reads. ``required``: it must have a source; otherwise the coupler connects it
    when some component writes it or the scene prescribes it. ``reader`` (what reads it, e.g.
    "thermal advection") and ``fix`` (how to give it or switch it off, e.g. "enable [hydraulics] or
    set thermal.advection = false") make the one sentence of the wiring check (:meth:`sentence`)."""

    field: str
    required: bool = True
    reader: str = ""
    fix: str = ""

    def sentence(self) -> str:
        return (f"{self.reader} reads {self.field}, which no component writes and the scene does not prescribe: "
                f"{self.fix}")


@dataclass(frozen=True)
class Declaration:
    """What one backend adds: its scene section ``physics``, its ``options`` model (None: the
    backend validates its own table), the ``fields`` it introduces, the ``materials`` constants it
    needs, its ``reads`` (required and optional) and ``writes``; ``on_mesh``: it lives on the shared
    mesh (a scene with it builds one); ``order``: its place in the default component order
    (lower first; the built-in mechanics, hydraulics, thermal are 0, 1, 2)."""

    physics: str
    options: type | None = None
    fields: tuple[FieldSpec, ...] = ()
    materials: tuple[MaterialConstant, ...] = ()
    reads: tuple[Read, ...] = ()
    writes: tuple[str, ...] = ()
    on_mesh: bool = False
    order: int = 100
    description: str = ""

    @property
    def required_reads(self) -> frozenset[str]:
        return frozenset(r.field for r in self.reads if r.required)

    @property
    def optional_reads(self) -> frozenset[str]:
        return frozenset(r.field for r in self.reads if not r.required)

    def why(self, name: str) -> str | None:
        """The declared wiring sentence for the read ``name`` (:meth:`Read.sentence`), or None."""
        return next((r.sentence() for r in self.reads if r.field == name and r.reader and r.fix), None)
