"""Component backends and coupling schemes found by name through entry points.

Components: group ``cosim.components``. Coupling schemes: group ``cosim.couplers``, registered as
``"<scheme>" = "package.module:factory"``, called as
``factory(components, *, scene, mesh, prescribed, particle_count, remesher) -> coupler`` (a coupler
has ``initialize()``, ``run(end, on_step)``, ``records``, ``time``, ``fields`` and ``mesh``).


A backend is registered as ``"<physics>.<name>" = "package.module:factory"`` (e.g.
``"thermal.fvm" = "solvers.thermal:create_fvm"``), so a third-party package adds one in its own
pyproject.toml without touching this repository. A factory is called as
``factory(options: dict, context: cosim.component.BuildContext) -> Component``.
"""

from __future__ import annotations

from importlib.metadata import entry_points

GROUP = "cosim.components"
COUPLER_GROUP = "cosim.couplers"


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


def couplers() -> dict[str, object]:
    """Registered coupling schemes: ``{"lie": EntryPoint, ...}`` (not imported)."""
    return {ep.name: ep for ep in entry_points(group=COUPLER_GROUP)}


def get_coupler(scheme: str):
    """The factory of coupling ``scheme``; a one-line ValueError naming the allowed ones if unknown."""
    found = couplers()
    if scheme not in found:
        raise ValueError(f"coupling.scheme = {scheme!r}: unknown scheme; allowed: {', '.join(sorted(found)) or 'none installed'}")
    return found[scheme].load()
