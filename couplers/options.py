"""The coupler's keyword arguments from a scene's ``[coupling]`` and ``[mesh.remesh]`` tables."""

from __future__ import annotations

from cosim import registry

from couplers.remesh_policy import RemeshPolicy


def implicit_alternatives(scene) -> dict[str, str]:
    """Per physics, the advice for a backend that needs too many sub-steps: its registered
    ``<backend>_implicit`` variant where there is one (``hydraulics.vpn`` -> ``vpn_implicit``)."""
    found = registry.available()
    advice = {}
    for physics in scene.physics():
        backend = getattr(scene, physics).backend
        if f"{physics}.{backend}_implicit" in found:
            advice[physics] = f'{physics}.backend = "{backend}_implicit"'
    return advice


def coupler_options(scene, components=()) -> dict:
    """Keyword arguments of :class:`couplers.base.Coupler` from ``scene`` (None: the defaults)."""
    if scene is None:
        return {"dt": 1.0}
    c = scene.coupling
    r = scene.mesh.remesh
    return {
        "dt": c.dt, "safety": c.safety, "order": c.order, "adaptive": c.adaptive, "dt_min": c.dt_min,
        "dt_max": c.dt_max, "max_substeps": c.max_substeps,
        "backends": {p: f"{p}.{getattr(scene, p).backend}" for p in scene.physics()},
        "alternatives": implicit_alternatives(scene),
        "remesh_policy": RemeshPolicy(quality=r.quality, on_bond_break=r.on_bond_break, min_interval=r.min_interval),
    }
