"""Turn a validated Scene into a specimen, a mesh (only if a component needs it) and components."""

from __future__ import annotations

import logging
from dataclasses import dataclass

import numpy as np

from cosim import registry
from cosim.component import BuildContext
from cosim.scene import Scene, SceneError
from cosim.specimen import Specimen, load_packing, random_packing

log = logging.getLogger(__name__)

#: physics that live on the shared mesh; a scene with none of these needs no mesh
MESH_PHYSICS = ("hydraulics", "thermal")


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
                                  bond_factor=s.bond_factor, seed=s.seed, cut=s.cut)
    except (ValueError, FileNotFoundError) as err:
        raise SceneError(f"specimen: {err}") from None
    n_mat = len(scene.materials)
    if spec.material.max(initial=0) >= n_mat:
        raise SceneError(f"specimen: material index {int(spec.material.max())} used but only {n_mat} [materials] tables given")
    return spec


def build_components(scene: Scene, specimen: Specimen) -> list:
    context = BuildContext(specimen, scene.materials.values(), scene, scene.prescribed)
    components = []
    for physics in scene.physics():
        section = getattr(scene, physics)
        try:
            factory = registry.get_factory(physics, section.backend)
            components.append(factory(section.options(), context))
        except (ValueError, TypeError, KeyError) as err:
            msg = str(err).strip().splitlines()[0] if str(err).strip() else type(err).__name__
            raise SceneError(msg if msg.startswith(physics) else f"{physics}: {msg}") from None
    return components


def build_run(scene: Scene) -> Run:
    """Everything a run needs, validated before any output is written."""
    specimen = build_specimen(scene)
    mesh = None
    if scene.mesh.structured is not None:
        from cosim.mesh import SharedMesh

        mesh = SharedMesh.structured_box(specimen.box, scene.mesh.structured, solid=False)
    elif any(p in scene.physics() for p in MESH_PHYSICS):
        from cosim.mesh import build_mesh

        mesh = build_mesh(specimen, scene.mesh.resolution, seed=scene.specimen.seed, pore_points=scene.mesh.pore_points)
        problems = mesh.check()
        if problems:
            raise RuntimeError(f"the mesh of this specimen is unsound: {problems[0]}")
    components = build_components(scene, specimen)
    return Run(scene, specimen, mesh, components)


def build_coupler(scene: Scene, run: Run):
    """The coupler of ``scene.coupling.scheme`` (entry-point group ``cosim.couplers``) driving ``run``.

    Wiring errors (a read field with no writer, two writers, a bad order) become a SceneError.
    """
    try:
        factory = registry.get_coupler(scene.coupling.scheme)
        return factory(run.components, scene=scene, mesh=run.mesh, prescribed=prescribed_values(scene),
                       particle_count=run.specimen.n_particles, remesher=run.remesher)
    except ValueError as err:
        raise SceneError(str(err).strip().splitlines()[0]) from None


def prescribed_values(scene: Scene) -> dict:
    return {k: np.asarray(v) for k, v in scene.prescribed.items()}
