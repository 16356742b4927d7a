"""Reads resolved by the coupler: which optional reads have a source, and the one-sentence refusal.

A component's ``reads`` are the fields it needs. It may also have ``optional_reads``: fields it
uses when the run has a source for them (a component that writes them, the coupler, or the scene's
``[prescribed]``). The coupler calls :func:`resolve_reads` before the initial exchange, which calls
``component.connect(connected)`` with the optional reads that have a source; the component then
adds them to ``reads``. No component inspects another physics' scene section.

A component whose reads are switched by boolean options (True: read, False: not read, None: read
when there is a source) gets ``optional_reads`` and ``connect`` from :class:`SwitchedReads`.
"""

from __future__ import annotations

from cosim.fields import check_field_names


class WiringError(ValueError):
    """A component reads a field that no component writes and the scene does not prescribe."""


class SwitchedReads:
    """Mixin: reads switched by boolean options; see the module docstring.

    ``_set_switches({"advection": (options.advection, FLUX_FIELDS), ...}, always={"cell.volume_rate"})``
    sets the attribute ``advection`` to the option (False for None) and ``reads`` accordingly;
    :meth:`connect` switches on the None ones whose fields have a source.
    """

    def _set_switches(self, switches: dict, always=()) -> None:
        self._switches = {name: (value, tuple(fields)) for name, (value, fields) in switches.items()}
        self._always_reads = frozenset(always)
        for name, (value, _) in self._switches.items():
            setattr(self, name, bool(value))
        self._update_reads()

    def _update_reads(self) -> None:
        on = {f for name, (_, fields) in self._switches.items() if getattr(self, name) for f in fields}
        self.reads = frozenset(self._always_reads | on)

    @property
    def optional_reads(self) -> frozenset[str]:
        """The fields of the switches left unset (None), read only when connected."""
        return frozenset(f for value, fields in self._switches.values() if value is None for f in fields)

    def connect(self, connected) -> None:
        """Switch on each unset switch one of whose fields has a source (``connected``)."""
        connected = frozenset(connected)
        for name, (value, fields) in self._switches.items():
            if value is None:
                setattr(self, name, any(f in connected for f in fields))
        self._update_reads()


def resolve_reads(components, prescribed=(), provided=()) -> None:
    """Connect every component's optional reads that have a source: a field some component writes,
    one of ``prescribed`` (the scene's) or ``provided`` (the coupler's own, ``cell.volume_rate``)."""
    sources = set(prescribed) | set(provided)
    for comp in components:
        sources |= set(comp.writes)
    for comp in components:
        optional = frozenset(getattr(comp, "optional_reads", frozenset()))  # optional part of the contract
        if optional:
            check_field_names(optional, comp.name)
            comp.connect(optional & sources)


def unsourced_message(comp, name: str, declaration=None) -> str:
    """The one sentence for ``comp`` reading ``name`` with no source: the declared one if the backend
    declares it, else a generic sentence."""
    why = declaration.why(name) if declaration is not None else None
    if why:
        return why
    return (f"{comp.name} reads {name}, which no component writes and the scene does not prescribe: "
            "enable the component that writes it or set it under [prescribed]")
