"""Turn a validated Scene into a specimen, a mesh (only if a component needs it) and components."""

from __future__ import annotations

import importlib
import logging
import os
import re
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from cosim import registry
from cosim.component import BuildContext
from cosim.scene import MAX_SPHERES, MAX_STRUCTURED_CELLS, Scene, SceneError
from cosim.scene_errors import one_line, unknown_key_message
from cosim.specimen import Specimen, load_packing, random_packing

log = logging.getLogger(__name__)


def mesh_physics() -> tuple[str, ...]:
    """Physics that live on the shared mesh (declared ``on_mesh``); a scene with none of these needs no mesh."""
    return registry.mesh_physics()


#: cells of a packing mesh, about 2 per sphere and surface point (measured: 608 spheres at resolution
#: 24 give 28,484 cells); the same limit as a structured mesh (mesh building takes minutes beyond it)
CELLS_PER_SPHERE_POINT = 2.0


@dataclass
class Run:
    scene: Scene
    specimen: Specimen
    mesh: object
    components: list

    def remesher(self, mesh, fields):
        """A new mesh of the packing in its current state and the Remap from ``mesh`` (for the coupler)."""
        from cosim.mesh import remesh

        return remesh(mesh, self.specimen, fields["particle.position"], fields.get("particle.radius"),
                      fields.get("particle.orientation"), self.scene.mesh.resolution, seed=self.scene.specimen.seed)


def build_specimen(scene: Scene) -> Specimen:
    s = scene.specimen
    if not s.has_spheres():  # a structured all-fluid box: no spheres
        return Specimen(np.zeros((0, 3)), np.zeros(0), [[0.0, 0.0, 0.0], list(s.size)])
    try:
        if s.file is not None:
            spec = load_packing(s.file, bond_factor=s.bond_factor)
        else:
            spec = random_packing(s.size, s.radius_range, n=s.n, porosity=s.porosity, overlap=s.overlap,
                                  bond_factor=s.bond_factor, seed=s.seed, cut=s.cut, max_spheres=MAX_SPHERES)
    except (ValueError, OSError) as err:
        raise SceneError(one_line(f"specimen: {err}")) from None
    n_mat = len(scene.materials)
    if spec.material.max(initial=0) >= n_mat:
        raise SceneError(f"specimen: material index {int(spec.material.max())} used but only {n_mat} [materials] tables given")
    return spec


def check_scene_only_options(scene: Scene) -> None:
    """Options a scene must give although a program could set them later (a velocity boundary's velocity)."""
    if scene.mechanics is None:
        return
    boundaries = scene.mechanics.options().get("boundaries")
    for i, b in enumerate(boundaries if isinstance(boundaries, list) else []):
        if isinstance(b, dict) and b.get("kind") == "velocity" and "velocity" not in b:
            raise SceneError(f"mechanics.boundaries.{i}: kind = 'velocity' needs velocity = [vx, vy, vz] [m/s]")


def build_fluids(scene: Scene) -> dict:
    """The scene's pore fluids, each built once from its registered equation of state (entry-point
    group ``cosim.fluids``, called as ``factory(fluid, **parameters)``); SceneError on a bad parameter."""
    models = {}
    for fluid, choice in scene.fluids.choices().items():
        params = dict(choice)
        eos = params.pop("eos")
        try:
            models[fluid] = registry.fluid_backends()[eos].load()(fluid, **params)
        except (ValueError, TypeError) as err:
            raise SceneError(one_line(f"fluids.{fluid}: equation of state {eos!r}: {err}")) from None
    return models


def build_components(scene: Scene, specimen: Specimen) -> list:
    check_scene_only_options(scene)
    context = BuildContext(specimen, scene.materials.values(), scene, scene.prescribed, fluids=build_fluids(scene),
                           fluids_given="fluids" in scene.model_fields_set)
    components = []
    for physics in scene.physics():
        section = getattr(scene, physics)
        try:
            factory = registry.get_factory(physics, section.backend)
            components.append(factory(section.options(), context))
        except (ValueError, TypeError, KeyError) as err:
            msg = str(err).strip().splitlines()[0] if str(err).strip() else type(err).__name__
            raise SceneError(backend_message(physics, msg)) from None
    return components


def backend_message(physics: str, msg: str) -> str:
    """A backend's refusal as one short line: prefixed by the physics, an unknown key with the closest valid one."""
    msg = msg if msg.startswith(physics) else f"{physics}: {msg}"
    first = re.split(rf"; (?={re.escape(physics)}\.)", msg)[0]  # a backend may join several errors with "; "
    first = re.sub(r" = \{.*\}: ", ": ", first).replace("Value error, ", "")  # never dump a whole table
    first = re.sub(r" \(got \{.*\}\)$", "", first)
    match = re.match(r"^(\S+): unknown option; allowed: (.*)$", first)
    if match:
        key, allowed = match.groups()
        return unknown_key_message(key, key.rsplit(".", 1)[-1], [a.strip() for a in allowed.split(",")])
    return one_line(first)


def check_prescribed(scene: Scene, components, mesh=None) -> None:
    """Refuse a field set under [prescribed] that a component writes (the component would overwrite
    it), or that lives on the mesh of a scene that has none."""
    from cosim.fields import field_spec

    sized = {"particle", "global"} | (set(mesh.entity_sizes()) if mesh is not None else set())
    for name in scene.prescribed:
        entity = field_spec(name).entity
        if entity not in sized:
            why = ("this scene has no mesh (only [thermal] or [hydraulics] build one)" if mesh is None and entity != "bond"
                   else "their number is only known to the component that writes them")
            raise SceneError(f"prescribed.{name}: {entity} fields cannot be prescribed here: {why}")
    for comp in components:
        for name in sorted(set(scene.prescribed) & set(comp.writes)):
            raise SceneError(f"prescribed.{name}: {comp.name} writes this field; remove it from [prescribed]")


def check_postprocess(scene: Scene) -> None:
    """Refuse an ``output.postprocess`` whose module or function does not exist (before the run, not after)."""
    spec = scene.output.postprocess
    if not spec:
        return
    module, _, func = spec.partition(":")
    try:
        target = getattr(importlib.import_module(module), func or "postprocess", None)
    except Exception as err:  # an import of user code can fail in any way; the message says which
        raise SceneError(one_line(f"output.postprocess = {spec!r}: cannot import {module!r} ({type(err).__name__}: {err})")) from None
    if not callable(target):
        raise SceneError(f"output.postprocess = {spec!r}: {module} has no function {func or 'postprocess'!r}")


def check_output_folder(out: Path) -> None:
    """Refuse an output path whose folder is missing or read-only, or that is a folder."""
    folder = out.parent if str(out.parent) else Path(".")
    if out.is_dir():
        raise SceneError(f"output {str(out)!r} is a folder; give a file name such as {str(out / 'run.h5')!r}")
    if not folder.is_dir():
        raise SceneError(f"output folder {str(folder)!r} does not exist (make it, or give another -o)")
    if not os.access(folder, os.W_OK | os.X_OK):
        raise SceneError(f"output folder {str(folder)!r} is not writable (give another -o)")


def build_run(scene: Scene) -> Run:
    """Everything a run needs, validated before any output is written."""
    specimen = build_specimen(scene)
    mesh = None
    if scene.mesh.structured is not None:
        from cosim.mesh import SharedMesh

        mesh = SharedMesh.structured_box(specimen.box, scene.mesh.structured, solid=False)
    elif any(p in scene.physics() for p in mesh_physics()):
        from cosim.mesh import build_mesh

        cells = CELLS_PER_SPHERE_POINT * specimen.n_particles * scene.mesh.resolution
        if cells > MAX_STRUCTURED_CELLS:
            raise SceneError(f"mesh: about {cells:.3g} cells ({specimen.n_particles} spheres x mesh.resolution = "
                             f"{scene.mesh.resolution}); at most {MAX_STRUCTURED_CELLS:.0e}: a smaller specimen or resolution")

        mesh = build_mesh(specimen, scene.mesh.resolution, seed=scene.specimen.seed, pore_points=scene.mesh.pore_points)
        problems = mesh.check()
        if problems:
            raise SceneError(one_line(f"mesh: the mesh of this specimen is unsound: {problems[0]}"))
    components = build_components(scene, specimen)
    return Run(scene, specimen, mesh, components)


def build_coupler(scene: Scene, run: Run):
    """The coupler of ``scene.coupling.scheme`` (entry-point group ``cosim.couplers``) driving ``run``.

    Wiring errors (a read field with no writer, two writers, a bad order) become a SceneError.
    """
    check_prescribed(scene, run.components, run.mesh)
    try:
        factory = registry.get_coupler(scene.coupling.scheme)
        return factory(run.components, scene=scene, mesh=run.mesh, prescribed=prescribed_values(scene),
                       particle_count=run.specimen.n_particles, remesher=run.remesher)
    except ValueError as err:
        raise SceneError(one_line(str(err).strip().splitlines()[0])) from None


def prescribed_values(scene: Scene) -> dict:
    return {k: np.asarray(v) for k, v in scene.prescribed.items()}
