"""A scenario's scene run from Python exactly as ``cosim run`` runs it: its TOML, changes, the coupler.

:func:`scenario_scene` reads ``scenarios/<name>.toml``, merges nested ``changes`` (a dict shaped like
the TOML) and applies ``--set``-style ``overrides``, then validates it like the command line.
:func:`run_scene` builds the run (:func:`cosim.run.build`, or on a mesh the caller gives) and runs it
with the scene's coupler through :func:`cosim.run.execute`, writing the run file that the scene's
report reads. A scenario's Python entry point is then its scene plus its report.
"""

from __future__ import annotations

import copy
import tempfile
import tomllib
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from cosim.scene import Scene, apply_overrides, read_scene_text, scene_from_dict
from cosim.specimen import Specimen

SCENARIOS = Path(__file__).resolve().parent


def merge(base: dict, changes: dict) -> dict:
    """A copy of ``base`` with ``changes`` merged in: tables recursively, any other value replaced."""
    out = copy.deepcopy(base)
    for key, value in changes.items():
        if isinstance(value, dict) and isinstance(out.get(key), dict):
            out[key] = merge(out[key], value)
        else:
            out[key] = copy.deepcopy(value)
    return out


def scenario_scene(name: str, changes: dict | None = None, overrides: list[str] | None = None,
                   replace: dict | None = None) -> Scene:
    """The validated scene of ``scenarios/<name>.toml`` with ``changes`` merged, the sections in
    ``replace`` replaced whole (e.g. ``{"materials": {...}}``) and ``overrides`` set."""
    data = merge(tomllib.loads(read_scene_text(SCENARIOS / f"{name}.toml")), changes or {})
    data.update(copy.deepcopy(replace or {}))
    return scene_from_dict(apply_overrides(data, overrides or []))


def specimen_of_mesh(mesh) -> Specimen:
    """A stand-in packing for a mesh given without one: a particle per owner of SOLID cells, at the
    volume-weighted centroid of its cells, with the radius of a sphere of their volume [m], material 0."""
    solid = mesh.cell_particle >= 0
    owner = mesh.cell_particle[solid]
    n = int(owner.max()) + 1 if owner.size else 0
    volume = np.bincount(owner, mesh.volumes[solid], minlength=n)
    centre = np.column_stack([np.bincount(owner, mesh.volumes[solid] * mesh.centroids[solid, k], minlength=n)
                              for k in range(3)]) / np.maximum(volume, 1e-300)[:, None]
    radius = np.cbrt(3.0 * volume / (4.0 * np.pi))
    return Specimen(centre, np.maximum(radius, 1e-300), mesh.box, material=np.zeros(n, dtype=np.int64))


@dataclass
class ScenarioRun:
    """What :func:`run_scene` ran: the scene, the built run (specimen, mesh, components), its coupler,
    the run file and the run's summary (:class:`cosim.run.RunSummary`)."""

    scene: Scene
    run: object
    coupler: object
    path: Path
    summary: object

    def component(self, name: str):
        return next(c for c in self.run.components if c.name == name)

    def substeps(self, name: str) -> int:
        """Sub-steps the component ``name`` took over the whole run."""
        return int(sum(r.substeps.get(name, 0) for r in self.coupler.records))


def build_on_mesh(scene: Scene, mesh, specimen=None):
    """``(run, coupler)`` of ``scene`` on the given ``mesh`` (and packing; default :func:`specimen_of_mesh`)."""
    from cosim.build import Run, build_components, build_coupler

    specimen = specimen_of_mesh(mesh) if specimen is None else specimen
    run = Run(scene, specimen, mesh, build_components(scene, specimen))
    return run, build_coupler(scene, run)


def run_scene(scene: Scene, out, *, mesh=None, specimen=None) -> ScenarioRun:
    """Build ``scene`` (on ``mesh`` if given) and run it with its coupler into the run file ``out``."""
    from cosim.run import build, execute

    run, coupler = build(scene) if mesh is None else build_on_mesh(scene, mesh, specimen)
    summary = execute(scene, run, coupler, out)
    return ScenarioRun(scene, run, coupler, Path(out), summary)


@contextmanager
def run_file(out=None):
    """``out`` as a Path, or ``run.h5`` in a temporary folder removed on leaving the block."""
    if out is not None:
        yield Path(out)
        return
    with tempfile.TemporaryDirectory(prefix="cosim-scenario-") as folder:
        yield Path(folder) / "run.h5"
