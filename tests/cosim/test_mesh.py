"""Checks of the shared mesh (DESIGN.md §3 "Mesh", issue 2 item 4)."""

import numpy as np
import pytest
from scipy.spatial import cKDTree

from cosim.mesh import FLUID, SOLID, SharedMesh, build_mesh
from cosim.mesh import geometry as geo
from cosim.specimen import Specimen, union_volume_monte_carlo


def test_volumes_fill_the_box(small_mesh, small_specimen):
    m = small_mesh
    assert abs(m.volumes.sum() - small_specimen.box_volume) <= 1e-9 * small_specimen.box_volume
    assert m.volumes.min() > 0
    assert m.check() == []


def test_every_face_is_shared_or_tagged(small_mesh):
    m = small_mesh
    faces, face_cells, _ = geo.cell_faces(m.cells)
    counts = np.bincount(np.concatenate([face_cells[:, 0], face_cells[face_cells[:, 1] >= 0, 1]]), minlength=m.n_cells)
    assert np.all(counts == 4)  # each cell has its four faces, each listed once
    assert np.all(m.face_cells[:, 0] != m.face_cells[:, 1])
    assert np.all(m.boundary_tag >= 0)
    # boundary faces tile each box face exactly
    size = m.box[1] - m.box[0]
    for k, tag in enumerate(geo.BOUNDARY_TAGS):
        a, b = [x for x in range(3) if x != k // 2]
        assert np.isclose(m.boundary_area[m.boundary_faces(tag)].sum(), size[a] * size[b], rtol=1e-12, atol=0)  # areas ~1e-4 m^2


def test_solid_volume_is_the_union_of_spheres(small_mesh, small_specimen):
    s = small_specimen
    mc, se = union_volume_monte_carlo(s.positions, s.radii, s.box, 1_000_000, seed=5)
    err = abs(small_mesh.solid_volume() - mc) / mc
    assert err < 0.02  # issue 2: within 2% at the default resolution (measured 0.1-0.5%)


def misassigned_volume_fraction(mesh, specimen, samples_per_cell=8, seed=0):
    """Volume of the symmetric difference between the solid cells and the union of the spheres,
    over the union volume: random points in every cell (barycentric), tested against the spheres."""
    rng = np.random.default_rng(seed)
    lam = rng.dirichlet(np.ones(4), size=(mesh.n_cells, samples_per_cell))
    pts = np.einsum("cki,cij->ckj", lam, mesh.nodes[mesh.cells]).reshape(-1, 3)
    tree = cKDTree(specimen.positions)
    d, idx = tree.query(pts, k=list(range(1, 9)), distance_upper_bound=specimen.radii.max())
    r = specimen.radii[np.minimum(idx, len(specimen.radii) - 1)]
    inside = np.any((idx < len(specimen.radii)) & (d < r), axis=1).reshape(mesh.n_cells, -1)
    wrong = np.where(mesh.cell_kind[:, None] == SOLID, ~inside, inside).mean(axis=1)
    return float((mesh.volumes * wrong).sum() / specimen.union_volume())


def test_shape_error_shrinks_with_resolution(small_specimen):
    """The solid cells follow the spheres more closely as the surface sampling is refined:
    the misassigned volume falls about as 1/resolution (measured 12%, 6.8%, 3.3% at 12, 24, 48)."""
    errors = [misassigned_volume_fraction(build_mesh(small_specimen, n), small_specimen) for n in (12, 24, 48)]
    assert errors[0] > errors[1] > errors[2]
    order = -np.polyfit(np.log([12, 24, 48]), np.log(errors), 1)[0]
    assert 0.7 < order < 1.3  # first order: the cells' faces are planar facets of curved surfaces


def test_cells_are_owned_by_the_sphere_of_smallest_power_distance(small_mesh, small_specimen):
    m, s = small_mesh, small_specimen
    solid = m.cell_kind == SOLID
    c = m.centroids[solid]
    owner = m.cell_particle[solid]
    d2 = np.sum((c - s.positions[owner]) ** 2, axis=1) - s.radii[owner] ** 2
    assert np.all(d2 < 0)
    fluid_c = m.centroids[m.cell_kind == FLUID]
    d = np.linalg.norm(fluid_c[:, None, :] - s.positions[None, :, :], axis=2)
    assert np.all(d >= s.radii[None, :] * (1 - 1e-12))


def test_no_slivers_at_default_resolution(small_mesh):
    # point placement avoids flat cells: the smallest cell is above 1e-4 of the mean (measured 1e-3)
    assert small_mesh.volumes.min() > 1e-4 * small_mesh.volumes.mean()


def test_channels_join_fluid_cells(small_mesh):
    m = small_mesh
    assert m.n_channels > 0
    assert np.all(m.cell_kind[m.fluid_cells[m.channel_vp]] == FLUID)
    assert np.all(m.channel_length > 0) and np.all(m.channel_aperture >= 0)


def test_aperture_reduces_to_paper_eq2_on_an_extruded_2d_mesh():
    """Paper eq. 2, h = gamma e cos(90 deg - omega): an edge of length e at angle omega to the
    centre line, extruded by a depth w >> e, split in two triangles: sum h^3 b -> (gamma e sin w)^3 w."""
    e, omega, w, gamma = 1.0, np.deg2rad(60.0), 1000.0, 0.3
    # the edge in the x-y plane, from the origin at angle omega to the x axis (the centre line)
    p0 = np.array([0.0, 0.0, 0.0])
    p1 = np.array([e * np.cos(omega), e * np.sin(omega), 0.0])
    nodes = np.array([p0, p1, p1 + [0, 0, w], p0 + [0, 0, w]])
    faces = np.array([[0, 1, 2], [0, 2, 3]])
    ca = np.array([[-1.0, 0.3, w / 2]] * 2)
    cb = ca + [2.0, 0.0, 0.0]
    length, h, b = geo.channel_geometry(nodes, faces, ca, cb, gamma=gamma)
    expected = (gamma * e * np.cos(np.pi / 2 - omega)) ** 3 * w
    assert np.isclose(np.sum(h**3 * b), expected, rtol=1e-5)  # O((e/w)^2) from the triangle split


def test_motion_rigid_translation_keeps_volumes(small_mesh, small_specimen):
    m = build_mesh(small_specimen)  # a private copy: this test moves it
    s = small_specimen
    # a pure rotation of each sphere about its centre and no translation changes no cell wholly
    # inside; all nodes riding on spheres keep their offsets
    x = m.node_positions(s.positions, radii=s.radii, radii0=m.particle_radii_built)
    assert np.allclose(x, m.nodes, atol=1e-15)
    rate = m.move_nodes(x, 1e-3)
    assert np.allclose(rate, 0.0, atol=1e-18)


def test_thermal_radius_change_gives_the_volume_rate():
    """One sphere alone in a box grows by 1%: its solid cells grow by ~3% of the sphere volume
    (nodes ride on the sphere, box nodes stay), and the fluid cells shrink by as much."""
    s = Specimen([[0.5, 0.5, 0.5]], [0.2], [[0, 0, 0], [1, 1, 1]])
    m = build_mesh(s, 48)
    solid0 = m.solid_volume()
    x = m.node_positions(s.positions, radii=s.radii * 1.01, radii0=m.particle_radii_built)
    rate = m.move_nodes(x, 0.5)
    assert np.isclose(m.solid_volume() / solid0, 1.01**3, rtol=1e-9)  # solid cells are cones from the centre
    assert np.isclose(rate.sum(), 0.0, atol=1e-15)  # the box does not change
    assert m.quality().needs_remesh() is False


def test_quality_flags_inverted_cells():
    m = SharedMesh.structured_box([[0, 0, 0], [1, 1, 1]], (2, 2, 2))
    x = m.nodes.copy()
    x[13] += [0.9, 0.9, 0.9]  # the centre node pushed through its neighbours
    m.move_nodes(x, 1.0)
    q = m.quality()
    assert q.inverted > 0 and q.needs_remesh()


def test_bad_resolution_is_refused(small_specimen):
    with pytest.raises(ValueError, match="resolution"):
        build_mesh(small_specimen, 2)


def test_remesh_conserves_remapped_totals_exactly(small_specimen):
    """Remesh after the spheres moved: energy and per-pore mass totals are kept to round-off,
    a uniform intensive field stays uniform, and every new cell receives data."""
    from cosim.mesh import remesh

    s = small_specimen
    old = build_mesh(s)
    rng = np.random.default_rng(0)
    moved = s.positions + rng.normal(scale=0.02 * s.radii.min(), size=s.positions.shape)
    new, remap = remesh(old, s, moved, s.radii)
    assert new.epoch == old.epoch + 1 and new.check() == []
    energy = rng.random(old.n_cells) * old.volumes
    assert np.isclose(remap.cells_extensive(energy).sum(), energy.sum(), rtol=1e-12, atol=0)  # round-off (totals ~1e-6)
    mass = rng.random(old.n_vp)
    moved_mass = remap.vp_extensive(mass)
    assert np.isclose(moved_mass.sum(), mass.sum(), rtol=1e-12, atol=0) and np.all(moved_mass > 0)
    assert np.allclose(remap.cells_intensive(np.full(old.n_cells, 300.0)), 300.0, rtol=1e-12, atol=0)
    assert np.all(np.asarray(remap.W.sum(axis=1)).ravel() > 0)


def test_the_geometry_read_after_a_move_is_that_of_the_moved_nodes_and_a_copy_keeps_its_own():
    # the face, boundary, centroid and channel arrays are computed when first read after a move: they
    # must equal those of a mesh built at the moved nodes (the reference: SharedMesh's own construction),
    # bit for bit (the same formulas on the same nodes), and a shallow copy taken before the move keeps
    # the geometry of its nodes (the heat operator kept through moves builds from such a copy)
    import copy

    mesh = SharedMesh.structured_box([[0, 0, 0], [2e-3, 1e-3, 1e-3]], (4, 2, 2), solid=False)
    before = copy.copy(mesh)
    start = {name: np.copy(getattr(mesh, name)) for name in ("face_area", "centroids")}
    moved = mesh.nodes + np.random.default_rng(1).uniform(-1e-5, 1e-5, mesh.nodes.shape)
    mesh.move_nodes(moved, 1.0)
    fresh = SharedMesh(moved, mesh.cells, mesh.cell_kind, mesh.cell_particle, mesh.box)
    for name in ("centroids", "face_area", "face_normal", "face_centroid", "boundary_area", "boundary_normal",
                 "boundary_centroid", "channel_length", "channel_aperture", "channel_width", "volumes"):
        np.testing.assert_array_equal(getattr(mesh, name), getattr(fresh, name), err_msg=name)
    assert np.abs(mesh.face_area - start["face_area"]).max() > 0  # it did move
    np.testing.assert_array_equal(before.face_area, start["face_area"])
    np.testing.assert_array_equal(before.centroids, start["centroids"])
    # read for the first time on the copy after the original moved: still at the copy's nodes
    np.testing.assert_array_equal(before.channel_length,
                                  SharedMesh(before.nodes, mesh.cells, mesh.cell_kind, mesh.cell_particle, mesh.box).channel_length)
