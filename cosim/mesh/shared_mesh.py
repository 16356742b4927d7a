"""SharedMesh: the one tetrahedral mesh of solid and fluid on which all components exchange data."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.spatial.transform import Rotation

from cosim.mesh import geometry as geo
from cosim.mesh.node_motion import riding_nodes

FLUID, SOLID = 0, 1


def quaternion_to_matrix(q):
    """Rotation matrices (P, 3, 3) of unit quaternions (P, 4) ordered (w, x, y, z), scalar first
    (:class:`scipy.spatial.transform.Rotation`; a quaternion and its negative give the same matrix)."""
    q = np.asarray(q, dtype=np.float64).reshape(-1, 4)
    if len(q) == 0:
        return np.zeros((0, 3, 3))
    return Rotation.from_quat(q, scalar_first=True).as_matrix()


@dataclass
class MeshQuality:
    """Worst cell of the moving mesh against its shape at build time."""

    min_volume_ratio: float  #: smallest V / V_built over cells (<= 0: inverted)
    inverted: int  #: cells of non-positive volume

    def needs_remesh(self, threshold: float = 0.2) -> bool:
        return self.inverted > 0 or self.min_volume_ratio < threshold


class _Lazy:
    """A geometry array of :class:`SharedMesh` at its current nodes, computed with its ``group`` when
    first read after a move (read only: a move replaces it)."""

    def __set_name__(self, owner, name):
        self.name = name

    def __init__(self, group: str):
        self.group = group

    def __get__(self, mesh, owner=None):
        if mesh is None:
            return self
        g = mesh._geometry
        if self.name not in g:
            mesh._compute_geometry(self.group)
        return g[self.name]


class SharedMesh:
    """A conforming tetrahedral mesh of the specimen box; every cell SOLID (owned by a particle) or FLUID.

    Arrays (all numpy; N nodes, M cells, F interior faces, G boundary faces, V fluid cells, C channels):

    - ``nodes`` (N, 3) [m], ``cells`` (M, 4), positively oriented; ``cell_kind`` (M,) int8 (0 fluid,
      1 solid); ``cell_particle`` (M,) owning sphere or −1;
    - ``volumes`` (M,) [m^3], ``centroids`` (M, 3) [m];
    - interior faces: ``face_nodes`` (F, 3), ``face_cells`` (F, 2), ``face_area`` (F,) [m^2],
      ``face_normal`` (F, 3) unit, from the first to the second cell, ``face_centroid`` (F, 3);
    - boundary faces: ``boundary_nodes`` (G, 3), ``boundary_cell`` (G,), ``boundary_area`` (G,),
      ``boundary_normal`` (G, 3) outward, ``boundary_tag`` (G,) index into
      :data:`~cosim.mesh.geometry.BOUNDARY_TAGS` (``xmin`` … ``zmax``);
    - ``fluid_cells`` (V,) cell index of each virtual pore, ``cell_vp`` (M,) its inverse (−1 for solid);
    - channels (interior faces between two fluid cells): ``channel_face`` (C,), ``channel_vp`` (C, 2),
      ``channel_length``, ``channel_aperture`` (geometric, before the reduction factor γ) and
      ``channel_width`` (C,) [m], see :func:`~cosim.mesh.geometry.channel_geometry`;
    - motion: ``node_particle`` (N,) sphere a node rides on (−1: fixed on the box) and
      ``node_offset`` (N, 3), its offset from the sphere centre in the sphere's body frame at unit
      radius scale;
    - the packing: ``sphere_centres`` (P, 3) and ``sphere_radii`` (P,) [m] where they are now
      (None on a mesh not built from spheres), for :meth:`channel_gap` and :meth:`boundary_gap`;
    - contact channels (channels through the contact disc of two spheres, joining two fluid cells;
      geometry only, apertures are the pore network's): ``contact_channel_vp`` (K, 2) the two
      virtual pores, ``contact_channel_pair`` (K, 2) the two spheres, ``contact_channel_length`` (K,)
      [m] between the pores' centroids, ``contact_channel_shape`` (K,) [-] the contact sheet's
      dimensionless conductance S and ``contact_channel_width`` = S L (K,) [m], at build time
      (:func:`cosim.mesh.contacts.contact_channel_geometry` gives them at the current nodes from
      ``contact_sheets``); empty (K = 0) until built (:func:`cosim.mesh.contacts.attach_contact_channels`);
    - how it was built (set by :func:`cosim.mesh.build_mesh`; the defaults are those of a mesh not
      built from a packing): ``particle_radii_built`` (P,) [m] the sphere radii the node offsets are
      scaled to (None: the offsets are absolute), ``resolution`` the surface points per sphere (None)
      and ``pore_points`` whether points were placed in the pore space (True, the builder's default),
      which a remesh repeats.
    """

    def __init__(self, nodes, cells, cell_kind, cell_particle, box, node_particle=None, node_offset=None, epoch=0):
        self.box = np.asarray(box, dtype=np.float64).reshape(2, 3)
        self.nodes = np.ascontiguousarray(nodes, dtype=np.float64)
        self.cells = geo.orient_positive(self.nodes, cells)
        self.cell_kind = np.asarray(cell_kind, dtype=np.int8)
        self.cell_particle = np.asarray(cell_particle, dtype=np.int64)
        m = len(self.cells)
        if self.cell_kind.shape != (m,) or self.cell_particle.shape != (m,):
            raise ValueError(f"cell_kind and cell_particle must have shape ({m},)")
        if np.any((self.cell_kind == SOLID) != (self.cell_particle >= 0)):
            raise ValueError("a cell is SOLID exactly when it has an owning particle")
        n = len(self.nodes)
        self.node_particle = np.full(n, -1, np.int64) if node_particle is None else np.asarray(node_particle, np.int64)
        self.node_offset = np.zeros((n, 3)) if node_offset is None else np.asarray(node_offset, np.float64)
        self.epoch = int(epoch)
        self.sphere_centres = self.sphere_radii = None
        self.contact_channel_vp = np.zeros((0, 2), dtype=np.int64)
        self.contact_channel_pair = np.zeros((0, 2), dtype=np.int64)
        self.contact_channel_length = self.contact_channel_shape = self.contact_channel_width = np.zeros(0)
        self.contact_sheets = None
        self.particle_radii_built: np.ndarray | None = None
        self.resolution: int | None = None
        self.pore_points: bool = True
        self._gap_searches = {}
        self._build_topology()
        self._update_geometry()
        self.built_volumes = self.volumes.copy()

    # --- construction ---------------------------------------------------------------------

    @classmethod
    def structured_box(cls, box, shape, solid: bool = True):
        """A box of ``shape`` hexahedra, each split in six tetrahedra, all SOLID (particle 0) or all FLUID.

        For verification against continuum solutions (homogeneous bars) and for tests.
        """
        box = np.asarray(box, dtype=np.float64).reshape(2, 3)
        axes = [np.linspace(box[0, a], box[1, a], shape[a] + 1) for a in range(3)]
        nodes = np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1).reshape(-1, 3)
        cells = geo.structured_box_cells(shape)
        kind = np.full(len(cells), SOLID if solid else FLUID, dtype=np.int8)
        particle = np.zeros(len(cells), dtype=np.int64) if solid else np.full(len(cells), -1, dtype=np.int64)
        return cls(nodes, cells, kind, particle, box)

    def _build_topology(self):
        faces, face_cells, self.cell_face = geo.cell_faces(self.cells)
        interior = face_cells[:, 1] >= 0
        self.face_index = np.full(len(faces), -1, dtype=np.int64)  # global face -> interior / boundary index
        self.face_index[interior] = np.arange(int(interior.sum()))
        self.face_index[~interior] = np.arange(int((~interior).sum()))
        self.face_interior = interior
        self.face_nodes = faces[interior]
        self.face_cells = face_cells[interior]
        self.boundary_nodes = faces[~interior]
        self.boundary_cell = face_cells[~interior, 0]
        self.boundary_tag = geo.tag_boundary_faces(self.nodes, self.boundary_nodes, self.box)
        self.fluid_cells = np.flatnonzero(self.cell_kind == FLUID)
        self.cell_vp = np.full(len(self.cells), -1, dtype=np.int64)
        self.cell_vp[self.fluid_cells] = np.arange(len(self.fluid_cells))
        both_fluid = (self.cell_kind[self.face_cells[:, 0]] == FLUID) & (self.cell_kind[self.face_cells[:, 1]] == FLUID)
        self.channel_face = np.flatnonzero(both_fluid)
        self.channel_vp = self.cell_vp[self.face_cells[self.channel_face]]

    def _update_geometry(self):
        """The cell volumes at the current nodes; the rest of the geometry (centroids, faces, boundary
        faces, channels) when first read after a move (:class:`_Lazy`: a component that keeps its
        operator through small moves reads no face geometry then). A move replaces the store, so a
        shallow copy of the mesh keeps the geometry of its own nodes."""
        self._geometry = {}
        self.volumes = geo.tet_signed_volumes(self.nodes, self.cells)

    def _compute_geometry(self, group: str) -> None:
        g, x = self._geometry, self.nodes
        if group == "centroids":
            g["centroids"] = geo.tet_centroids(x, self.cells)
        elif group == "faces":
            av = geo.triangle_area_vectors(x, self.face_nodes)
            g["face_area"] = np.linalg.norm(av, axis=1)
            g["face_normal"] = av / np.maximum(g["face_area"], 1e-300)[:, None]
        elif group == "face_centroid":
            g["face_centroid"] = x[self.face_nodes].mean(axis=1)
        elif group == "boundary":
            bv = geo.triangle_area_vectors(x, self.boundary_nodes)
            g["boundary_area"] = np.linalg.norm(bv, axis=1)
            g["boundary_normal"] = bv / np.maximum(g["boundary_area"], 1e-300)[:, None]
            g["boundary_centroid"] = x[self.boundary_nodes].mean(axis=1)
        else:
            ca = self.centroids[self.face_cells[self.channel_face, 0]]
            cb = self.centroids[self.face_cells[self.channel_face, 1]]
            g["channel_length"], g["channel_aperture"], g["channel_width"] = geo.channel_geometry(
                x, self.face_nodes[self.channel_face], ca, cb)

    centroids = _Lazy("centroids")
    face_area = _Lazy("faces")
    face_normal = _Lazy("faces")
    face_centroid = _Lazy("face_centroid")
    boundary_area = _Lazy("boundary")
    boundary_normal = _Lazy("boundary")
    boundary_centroid = _Lazy("boundary")
    channel_length = _Lazy("channels")
    channel_aperture = _Lazy("channels")
    channel_width = _Lazy("channels")

    # --- sizes and views -------------------------------------------------------------------

    @property
    def n_cells(self) -> int:
        return len(self.cells)

    @property
    def n_vp(self) -> int:
        return len(self.fluid_cells)

    @property
    def n_channels(self) -> int:
        return len(self.channel_face)

    def entity_sizes(self) -> dict[str, int]:
        return {"cell": self.n_cells, "vp": self.n_vp, "channel": self.n_channels,
                "contact_channel": len(self.contact_channel_vp), "boundary": len(self.boundary_cell)}

    def boundary_faces(self, tag: str) -> np.ndarray:
        """Indices of the boundary faces tagged ``tag`` (``xmin`` … ``zmax``)."""
        if tag not in geo.BOUNDARY_TAGS:
            raise ValueError(f"unknown boundary {tag!r}; allowed: {', '.join(geo.BOUNDARY_TAGS)}")
        return np.flatnonzero(self.boundary_tag == geo.BOUNDARY_TAGS.index(tag))

    def solid_volume(self) -> float:
        return float(self.volumes[self.cell_kind == SOLID].sum())

    def particle_volumes(self, n_particles: int) -> np.ndarray:
        """Solid volume of each particle's cells (P,) [m^3]."""
        solid = self.cell_kind == SOLID
        return np.bincount(self.cell_particle[solid], weights=self.volumes[solid], minlength=n_particles)

    def cell_to_particle_mean(self, cell_values, n_particles: int) -> np.ndarray:
        """Volume mean of a cell field over each particle's solid cells (P,); NaN for a particle with no cells."""
        solid = self.cell_kind == SOLID
        w = self.volumes[solid]
        num = np.bincount(self.cell_particle[solid], weights=w * np.asarray(cell_values)[solid], minlength=n_particles)
        den = np.bincount(self.cell_particle[solid], weights=w, minlength=n_particles)
        with np.errstate(invalid="ignore", divide="ignore"):
            return num / den

    # --- the pore space -------------------------------------------------------------------

    def set_spheres(self, centres, radii) -> None:
        """Where the packing's spheres are now: centres (P, 3) [m] and radii (P,) [m]."""
        centres = np.array(centres, dtype=np.float64).reshape(-1, 3)
        radii = np.array(radii, dtype=np.float64).ravel()
        if len(centres) != len(radii):
            raise ValueError(f"{len(centres)} sphere centres but {len(radii)} radii")
        self.sphere_centres, self.sphere_radii = centres, radii

    def _gap(self, key: str, points) -> np.ndarray:
        if self.sphere_centres is None:
            raise ValueError("this mesh was not built from a sphere packing, so it has no pore gaps "
                             "(use apertures from the cell faces)")
        gap, self._gap_searches[key] = geo.pore_gap(points, self.sphere_centres, self.sphere_radii,
                                                    self._gap_searches.get(key))
        return gap

    def channel_gap(self) -> np.ndarray:
        """Local gap of the pore space at each channel's face centroid (C,) [m]
        (:func:`~cosim.mesh.geometry.pore_gap`: mesh-independent; the nearest spheres are searched
        once and re-measured as the spheres move, searched again when they have moved too far)."""
        return self._gap("channel", self.face_centroid[self.channel_face])

    def boundary_gap(self) -> np.ndarray:
        """Local gap of the pore space at each boundary face centroid (G,) [m], as :meth:`channel_gap`."""
        return self._gap("boundary", self.boundary_centroid)

    # --- motion ---------------------------------------------------------------------------

    def node_positions(self, positions, orientations=None, radii=None, radii0=None) -> np.ndarray:
        """Where the nodes are when their particles are at ``positions`` (P, 3) with ``orientations``
        (P, 4) quaternions and ``radii`` (P,) (offsets scale with ``radii / radii0``). Box nodes stay.
        One compiled pass (:func:`cosim.mesh.node_motion.riding_nodes`)."""
        return riding_nodes(self.nodes, self.node_particle, self.node_offset, positions, orientations, radii, radii0)

    def move_nodes(self, new_nodes, dt: float, spheres=None) -> np.ndarray:
        """Move the nodes to ``new_nodes`` over ``dt`` [s] (and the packing to ``spheres = (centres,
        radii)``); return each cell's volume rate (M,) [m^3/s]."""
        if dt <= 0:
            raise ValueError(f"dt must be positive, got {dt}")
        if spheres is not None:
            self.set_spheres(*spheres)
        self.nodes = np.ascontiguousarray(new_nodes, dtype=np.float64)
        # what _update_geometry does, the volume rates formed in the same pass
        self._geometry = {}
        self.volumes, rates = geo.tet_volumes_and_rates(self.nodes, self.cells, self.volumes, dt)
        return rates

    def quality(self) -> MeshQuality:
        ratio = self.volumes / np.maximum(self.built_volumes, 1e-300)
        return MeshQuality(float(ratio.min()) if len(ratio) else 1.0, int(np.count_nonzero(self.volumes <= 0)))

    # --- checks ---------------------------------------------------------------------------

    def check(self) -> list[str]:
        """Problems with the mesh as sentences; empty if it is sound."""
        problems = []
        if np.any(self.volumes <= 0):
            problems.append(f"{int(np.sum(self.volumes <= 0))} cells have non-positive volume")
        box_volume = float(np.prod(self.box[1] - self.box[0]))
        if abs(self.volumes.sum() - box_volume) > 1e-9 * box_volume:
            problems.append(f"cell volumes sum to {self.volumes.sum():.12g}, the box is {box_volume:.12g} m^3")
        if np.any(self.boundary_tag < 0):
            problems.append(f"{int(np.sum(self.boundary_tag < 0))} boundary faces lie on no box face")
        return problems
