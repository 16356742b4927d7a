"""Hydraulics backends: the virtual pore network, explicit (``hydraulics.vpn``) and implicit
single phase (``hydraulics.vpn_implicit``); see :mod:`solvers.hydraulics.vpn`.

Reads ``cell.volume_rate`` (and ``cell.temperature`` when a component writes it or the scene
prescribes it, unless ``read_temperature`` says otherwise; :mod:`cosim.wiring`); writes
``vp.pressure``, ``vp.liquid_fraction``, ``vp.liquid_density``, ``vp.gas_density``,
``channel.mass_flux``, ``channel.liquid_mass_flux``, ``channel.gas_mass_flux``, the same three of
``contact_channel`` and of ``boundary`` (positive out of the specimen), ``contact_channel.aperture``
and ``particle.fluid_force``. Channels: :func:`solvers.hydraulics.vpn.channels.network_channels`;
apertures: :mod:`solvers.hydraulics.apertures`.
"""

from __future__ import annotations

from solvers.hydraulics.declaration import DECLARATION
from solvers.hydraulics.vpn.options import VpnOptions, parse_options

__all__ = ["VpnOptions", "build_fluids", "create_vpn", "create_vpn_implicit", "parse_options", "resolve_phases"]


def build_fluids(options: VpnOptions, context=None):
    """The liquid and gas models: ``hydraulics.liquid`` / ``hydraulics.gas`` when given
    (:func:`solvers.fluids.fluid_model`), else the scene's ``[fluids]`` water and air
    (``context.fluids``; their defaults without a context). A phase chosen both here and in the
    scene's ``[fluids]``, or a bad parameter, raises ValueError naming the key."""
    from solvers.fluids import fluid_model, scene_fluids

    scene = getattr(context, "fluids", None)
    given = bool(getattr(context, "fluids_given", False))
    models = []
    for key, fluid in (("liquid", "water"), ("gas", "air")):
        choice = getattr(options, key)
        if choice is None:
            models.append((scene or scene_fluids())[fluid])
            continue
        if given:
            raise ValueError(f"hydraulics.{key}: the scene chooses its fluids once, in [fluids]; "
                             f"set fluids.{choice.fluid} there and drop hydraulics.{key}")
        try:
            models.append(fluid_model(choice.backend, choice.fluid, **choice.parameters()))
        except (ValueError, TypeError) as err:
            raise ValueError(f"hydraulics.{key}: {err}") from None
    return tuple(models)


def resolve_phases(options: VpnOptions) -> str:
    """"liquid" or "gas" when the initial state and every inflow hold only that phase, else "two_phase"
    (``options.phases`` other than "auto" is taken as given, once checked against the initial state
    and the inflows: ``ValueError`` naming the key that holds the other phase)."""
    if options.phases != "auto":
        _check_single_phase(options)
        return options.phases
    fractions = {options.initial_liquid_fraction}
    for _, bc in options.boundary.items():
        if bc.kind == "pressure" and bc.liquid_fraction is not None:
            fractions.add(bc.liquid_fraction)
        elif bc.kind == "mass_flow" and bc.value > 0:
            fractions.add(1.0 if bc.phase == "liquid" else 0.0)
    if fractions == {1.0}:
        return "liquid"
    if fractions == {0.0}:
        return "gas"
    return "two_phase"


def _check_single_phase(options: VpnOptions) -> None:
    """A single-phase network ("liquid": liquid fraction 1; "gas": 0) refuses an initial state or an
    inflow that holds the other phase, in one line naming the key."""
    if options.phases not in ("liquid", "gas"):
        return
    want = 1.0 if options.phases == "liquid" else 0.0
    allowed = f'phases = "{options.phases}" allows only {want:g} (or set phases = "two_phase" or "auto")'
    if options.initial_liquid_fraction != want:
        raise ValueError(f"hydraulics.initial_liquid_fraction = {options.initial_liquid_fraction:g}: {allowed}")
    for tag, bc in options.boundary.items():
        if bc.kind == "pressure" and bc.liquid_fraction is not None and bc.liquid_fraction != want:
            raise ValueError(f"hydraulics.boundary.{tag}.liquid_fraction = {bc.liquid_fraction:g}: {allowed}")
        if bc.kind == "mass_flow" and bc.value > 0 and bc.phase != options.phases:
            raise ValueError(f'hydraulics.boundary.{tag}.phase = "{bc.phase}": phases = "{options.phases}" '
                             f'takes in only "{options.phases}" (or set phases = "two_phase" or "auto")')


def _common(options, context, backend):
    opts = parse_options(options)
    if opts.backend is not None and opts.backend != backend:
        raise ValueError(f"hydraulics.backend = {opts.backend!r} given to the {backend!r} factory")
    liquid, gas = build_fluids(opts, context)
    specimen = getattr(context, "specimen", None)
    n_particles = getattr(specimen, "n_particles", None)
    reference = None if specimen is None else (specimen.positions, specimen.radii)  # the bonds' stress-free state
    return opts, liquid, gas, resolve_phases(opts), opts.read_temperature, n_particles, reference


def create_vpn(options: dict | None, context=None):
    """The explicit virtual pore network ``hydraulics.vpn`` from the ``[hydraulics]`` options
    (:class:`VpnOptions`) and a :class:`cosim.component.BuildContext`."""
    from solvers.hydraulics.vpn.component import VirtualPoreNetwork

    opts, liquid, gas, phases, read_t, n_particles, reference = _common(options, context, "vpn")
    _refinements_unused(opts, "the explicit backend hydraulics.vpn")
    return VirtualPoreNetwork(opts, liquid, gas, phases, read_t, n_particles, reference)


def _refinements_unused(opts, where: str) -> None:
    """Refuse ``hydraulics.max_refinements`` where it has no solve to limit (:mod:`.vpn.implicit`'s
    linear liquid only)."""
    if opts.max_refinements is not None:
        raise ValueError(f"hydraulics.max_refinements = {opts.max_refinements}: allowed with vpn_implicit and the "
                         f"linear liquid only (its step is one linear solve), not with {where}; remove it")


def create_vpn_implicit(options: dict | None, context=None):
    """The implicit VPN ``hydraulics.vpn_implicit``: single phase, backward Euler on pressure with
    Newton on the EOS and a reused sparse LU (:mod:`.vpn.implicit`); two phases, backward Euler on
    both phase masses with Newton (:mod:`.vpn.implicit_two_phase`)."""
    from solvers.hydraulics.vpn.implicit import ImplicitPoreNetwork

    opts, liquid, gas, phases, read_t, n_particles, reference = _common(options, context, "vpn_implicit")
    if phases == "two_phase":
        _refinements_unused(opts, "two phases")
        from solvers.hydraulics.vpn.implicit_two_phase import ImplicitTwoPhaseNetwork

        return ImplicitTwoPhaseNetwork(opts, liquid, gas, phases, read_t, n_particles, reference)
    return ImplicitPoreNetwork(opts, liquid, gas, phases, read_t, n_particles, reference)


create_vpn.declaration = DECLARATION
create_vpn_implicit.declaration = DECLARATION
