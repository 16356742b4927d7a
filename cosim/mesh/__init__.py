"""The shared tetrahedral mesh of solid and fluid: build from a packing, geometry, motion, remesh."""

from cosim.mesh.geometry import BOUNDARY_TAGS
from cosim.mesh.shared_mesh import FLUID, SOLID, MeshQuality, SharedMesh
from cosim.mesh.builder import DEFAULT_RESOLUTION, build_mesh
from cosim.mesh.remap import Remap, remesh

__all__ = ["DEFAULT_RESOLUTION", "build_mesh", "Remap", "remesh", "BOUNDARY_TAGS", "FLUID", "SOLID", "MeshQuality", "SharedMesh"]
