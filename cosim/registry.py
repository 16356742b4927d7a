"""Component backends and coupling schemes found by name through entry points.

Components: group ``cosim.components``. Coupling schemes: group ``cosim.couplers``, registered as
``"<scheme>" = "package.module:factory"``, called as
``factory(components, *, scene, mesh, prescribed, particle_count, remesher) -> coupler`` (a coupler
has ``initialize()``, ``run(end, on_step)``, ``records``, ``time``, ``fields`` and ``mesh``).


A backend is registered as ``"<physics>.<name>" = "package.module:factory"`` (e.g.
``"thermal.fvm" = "solvers.thermal:create_fvm"``), so a third-party package adds one in its own
pyproject.toml without touching this repository. A factory is called as
``factory(options: dict, context: cosim.component.BuildContext) -> Component``.

A factory carries what its backend adds as ``factory.declaration`` (a
:class:`cosim.declaration.Declaration`): from those the vocabulary (:func:`vocabulary`), the
scene's physics sections (:func:`physics_sections`), the accepted material constants
(:func:`material_constants`) and the physics that need the shared mesh (:func:`mesh_physics`) are
assembled. A backend without one adds no field, constant or option model of its own.
"""

from __future__ import annotations

import functools
import logging
from importlib.metadata import entry_points

log = logging.getLogger(__name__)

GROUP = "cosim.components"
COUPLER_GROUP = "cosim.couplers"
FLUID_GROUP = "cosim.fluids"


def available() -> dict[str, object]:
    """Registered backends: ``{"thermal.fvm": EntryPoint, ...}`` (not imported)."""
    return {ep.name: ep for ep in entry_points(group=GROUP)}


def get_factory(physics: str, backend: str):
    """The factory of ``backend`` for ``physics``; a one-line ``KeyError``-free ValueError if unknown."""
    found = available()
    name = f"{physics}.{backend}"
    if name not in found:
        allowed = sorted(n.split(".", 1)[1] for n in found if n.startswith(physics + "."))
        raise ValueError(f"{physics}.backend = {backend!r}: unknown backend; allowed: {', '.join(allowed) or 'none installed'}")
    return found[name].load()


def describe() -> list[tuple[str, str]]:
    """``(name, one-line description)`` of every registered backend, sorted by name."""
    rows = []
    for name, ep in sorted(available().items()):
        try:
            doc = (ep.load().__doc__ or "").strip().splitlines()
            rows.append((name, doc[0] if doc else ep.value))
        except Exception as err:  # a broken third-party backend must not hide the others
            rows.append((name, f"(fails to load: {err})"))
    return rows


def fluid_backends() -> dict[str, object]:
    """Registered equations of state (group ``cosim.fluids``): ``{"peng_robinson": EntryPoint, ...}`` (not imported)."""
    return {ep.name: ep for ep in entry_points(group=FLUID_GROUP)}


def couplers() -> dict[str, object]:
    """Registered coupling schemes: ``{"lie": EntryPoint, ...}`` (not imported)."""
    return {ep.name: ep for ep in entry_points(group=COUPLER_GROUP)}


def get_coupler(scheme: str):
    """The factory of coupling ``scheme``; a one-line ValueError naming the allowed ones if unknown."""
    found = couplers()
    if scheme not in found:
        raise ValueError(f"coupling.scheme = {scheme!r}: unknown scheme; allowed: {', '.join(sorted(found)) or 'none installed'}")
    return found[scheme].load()


def _package(ep) -> str:
    """The distribution that registered ``ep`` (its module when not installed as a distribution)."""
    dist = getattr(ep, "dist", None)
    return dist.name if dist is not None else ep.value.split(":")[0]


@functools.lru_cache(maxsize=None)
def declarations() -> dict[str, tuple[str, object]]:
    """``{"thermal.fvm": (package, Declaration or None), ...}`` of every registered backend that loads;
    one that fails to load is left out with a warning (``cosim list`` shows why)."""
    found = {}
    for name, ep in sorted(available().items()):
        try:
            factory = ep.load()
        except Exception as err:  # a broken third-party backend must not stop the others
            log.warning("backend %s fails to load (%s: %s); its declaration is ignored", name, type(err).__name__, err)
            continue
        declaration = getattr(factory, "declaration", None)
        if declaration is not None and declaration.physics != name.split(".", 1)[0]:
            raise ValueError(f"backend {name} of {_package(ep)} declares physics {declaration.physics!r}; "
                             f"its entry-point name must start with {declaration.physics}.")
        found[name] = (_package(ep), declaration)
    return found


def declaration(backend: str):
    """The :class:`~cosim.declaration.Declaration` of ``backend`` (``"thermal.fvm"``), or None."""
    entry = declarations().get(backend)
    return None if entry is None else entry[1]


@functools.lru_cache(maxsize=None)
def vocabulary() -> dict:
    """The field vocabulary: the framework's fields and every registered backend's
    (:func:`cosim.fields.assemble`; a field declared twice with different specs names both packages)."""
    from cosim.fields import assemble

    return assemble((package, spec) for package, decl in declarations().values() if decl is not None
                    for spec in decl.fields)


def physics_sections() -> tuple[str, ...]:
    """The scene's physics sections: the ``<physics>`` of every registered ``<physics>.<name>``, in
    the declared order (mechanics, hydraulics, thermal first), then by name."""
    order: dict[str, int] = {}
    for name in available():
        order.setdefault(name.split(".", 1)[0], 100)
    for name, (_, decl) in declarations().items():
        if decl is not None:
            order[decl.physics] = min(order.get(decl.physics, 100), decl.order)
    return tuple(sorted(order, key=lambda p: (order[p], p)))


def mesh_physics() -> tuple[str, ...]:
    """Physics with a backend that lives on the shared mesh (a scene with one of them builds it)."""
    return tuple(p for p in physics_sections()
                 if any(d is not None and d.on_mesh and d.physics == p for _, d in declarations().values()))


@functools.lru_cache(maxsize=None)
def material_constants() -> dict:
    """``{name: MaterialConstant}`` declared by the registered backends (the first declaration of a
    name wins; the same name with another unit is an error naming both packages)."""
    found, owner = {}, {}
    for package, decl in declarations().values():
        for const in (decl.materials if decl is not None else ()):
            old = found.get(const.name)
            if old is not None and old.unit != const.unit:
                raise ValueError(f"material constant {const.name!r} is declared in {old.unit} by {owner[const.name]} "
                                 f"and in {const.unit} by {package}")
            if old is None:
                found[const.name], owner[const.name] = const, package
    return found


def refresh() -> None:
    """Forget what was assembled (after a package was installed in this process)."""
    from cosim.fields import forget_vocabulary

    for cached in (declarations, vocabulary, material_constants):
        cached.cache_clear()
    forget_vocabulary()
