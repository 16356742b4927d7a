"""Sphere centres near a box face (cosim/mesh/builder.py ``mesh_points``): a cut specimen has sphere
centres ON its box faces; once the motion has moved them a few um off a face, the mesh builder must
not make them nodes a few um from the face (cells that thin invert at a um of motion, and their
pores are squeezed to tens of MPa: docs/paper_comparison.md §4), nor nodes outside the box (the mesh
would no longer fill the box). A centre closer to a face than the box margin that every other
interior point keeps (0.1 of the sample spacing) is placed on the face, as a fixed face-grid point.
The specimen: the §4 bar's packing rule (scenarios/thermal_contraction_bar.toml: radii 1.2-1.8 mm,
porosity 0.10, overlap 0.6, cut) on the shrunk bar of tests/scenarios/test_thermal_contraction_bar.py.
"""

import numpy as np
import pytest

from cosim.mesh import build_mesh, remesh
from cosim.mesh.builder import surface_radius_factor
from cosim.specimen import random_packing

RESOLUTION = 8  # the shrunk scene's mesh.resolution


@pytest.fixture(scope="module")
def cut_bar():
    return random_packing([0.008, 0.008, 0.016], (0.0012, 0.0018), porosity=0.10, overlap=0.6, cut=True, seed=1)


def margin_of(specimen, resolution):
    """The builder's box margin: 0.1 of the mean distance of the surface samples."""
    r = specimen.radii * surface_radius_factor(resolution)
    return 0.1 * float(np.mean(r)) * np.sqrt(4 * np.pi / resolution)


def on_face(x, box):
    """Which coordinates of the points ``x`` (n, 3) lie exactly on a box face, (n, 3) bool."""
    return (x == box[0]) | (x == box[1])


def off_faces(x, box, d):
    """``x`` with every coordinate that lies on a box face moved by ``d`` [m] into the box (d < 0: out)."""
    return x + np.where(x == box[0], d, 0.0) - np.where(x == box[1], d, 0.0)


def face_distance(x, box):
    """Signed distance of each point to the nearest box face [m] (negative: outside)."""
    return np.minimum(x - box[0], box[1] - x).min(axis=1)


def altitudes(mesh):
    """Each cell's smallest altitude, 3 V / its largest face's area [m]."""
    p = mesh.nodes[mesh.cells]
    area = [0.5 * np.linalg.norm(np.cross(p[:, b] - p[:, a], p[:, c] - p[:, a]), axis=1)
            for a, b, c in ((1, 2, 3), (0, 2, 3), (0, 1, 3), (0, 1, 2))]
    return 3.0 * mesh.volumes / np.max(area, axis=0)


def test_the_specimen_has_centres_on_its_faces(cut_bar):
    # the case: a cut packing relaxes its centres into the box, many onto a face exactly
    assert np.count_nonzero(on_face(cut_bar.positions, cut_bar.box).any(axis=1)) >= 30


@pytest.mark.parametrize("d", [10e-6, -10e-6])
def test_centres_moved_off_a_face_make_no_thin_cells(cut_bar, d):
    """The cut spheres' centres moved 10 um into the box (or out of it), as a cracked bar moves them:
    no node lies between a face and the margin, the mesh still fills the box exactly, and the cells at
    those centres are as thick as the layer the margin keeps (today's builder: nodes 10 um from the face
    and cells 7 um thick at them, or nodes outside the box and a mesh larger than the box)."""
    s = cut_bar
    cut = np.flatnonzero(on_face(s.positions, s.box).any(axis=1))
    moved = off_faces(s.positions, s.box, d)
    m = build_mesh(s, RESOLUTION, positions=moved, seed=1)
    margin = margin_of(s, RESOLUTION)
    assert m.check() == []  # volumes sum to the box to 1e-9 (round-off), boundary faces on the box faces
    dist = face_distance(m.nodes, s.box)
    on = dist == 0.0
    assert dist[~on].min() >= margin  # the builder's own rule, now for the centres too
    # each cut sphere's centre node: the node within the merge distance (a quarter of the spacing) of
    # its centre (no two kept points are closer; its surface samples lie a radius, >= 1.2 mm, away).
    # A centre within the merge distance of an earlier point (face grid, contact circle) has none.
    merge = 2.5 * margin
    centre_node = []
    for i in cut:
        centre_node.extend(np.flatnonzero(np.linalg.norm(m.nodes - moved[i], axis=1) < merge))
    assert len(centre_node) > 0.5 * len(cut)
    at_centres = np.isin(m.cells, centre_node).any(axis=1)
    # cells of points no closer than the margin to a face are of the margin's thickness up to the
    # Delaunay cells' shape (measured 96-123 um = 0.4-0.5 of the margin; today's builder 0.003-6.9 um):
    # 0.2 of the margin, below the measured by a factor 2, above today's by 7
    assert altitudes(m)[at_centres].min() >= 0.2 * margin, altitudes(m)[at_centres].min()


def test_centres_exactly_on_a_face_stay_there(cut_bar):
    """The first mesh of a cut packing: a centre on a face lies on the hull and is a node where it is,
    riding its sphere at a zero offset, unless an earlier point (face grid, contact circle) lies within
    the merge distance (a quarter of the spacing, the builder's rule)."""
    s = cut_bar
    m = build_mesh(s, RESOLUTION, seed=1)
    spacing = 10.0 * margin_of(s, RESOLUTION)
    for i in np.flatnonzero(on_face(s.positions, s.box).any(axis=1)):
        k = np.flatnonzero(m.node_particle == i)
        is_node = np.any(np.all(m.nodes[k] == s.positions[i], axis=1) & np.all(m.node_offset[k] == 0.0, axis=1))
        merged = np.linalg.norm(m.nodes - s.positions[i], axis=1).min() < 0.25 * spacing
        assert is_node or merged, i


def cracked(specimen, rng):
    """The packing as a cracked bar moves it: the upper half lifted 20 um off the lower (the crack
    opening across the bar), and every centre on a face moved -13 to +10 um normal to it (into the
    box positive), the range measured on the 50 mm bar at 0.443 s (docs/paper_comparison.md §4)."""
    x, (lo, hi) = specimen.positions, specimen.box
    moved = x.copy()
    moved[x[:, 2] > 0.5 * (lo[2] + hi[2]), 2] += 20e-6
    dn = rng.uniform(-13e-6, 10e-6, x.shape)
    return moved + np.where(x == lo, dn, 0.0) - np.where(x == hi, dn, 0.0)


def test_a_remesh_of_the_cracked_bar_is_as_sound_as_its_first_mesh(cut_bar):
    """The first mesh moved with the cracked bar, then remeshed (cosim.mesh.remesh, as the coupler
    does): the new mesh fills the box, keeps the margin, its smallest pore and its largest contact
    sheet are of the first mesh's sizes, and the remap keeps totals. Today's builder: a mesh larger
    than the box (27 nodes outside it), a smallest pore 0.0066 of the median (first mesh 0.14) and
    contact sheets of conductance factor S up to 365 (first mesh 2.5)."""
    s = cut_bar
    rng = np.random.default_rng(4)
    old = build_mesh(s, RESOLUTION, seed=1)
    pore_first = old.volumes[old.fluid_cells]
    first_ratio, first_shape = pore_first.min() / np.median(pore_first), old.contact_channel_shape.max()
    moved = cracked(s, rng)
    old.move_nodes(old.node_positions(moved), 1e-3, spheres=(moved, s.radii))
    new, remap = remesh(old, s, moved, s.radii)
    assert new.check() == []  # volumes sum to the box to 1e-9 (round-off), boundary faces on the box faces
    dist = face_distance(new.nodes, s.box)
    assert dist[dist != 0.0].min() >= margin_of(s, RESOLUTION)
    pores = new.volumes[new.fluid_cells]
    # a remesh of the same packing moved by um makes pores and sheets like the first mesh's: within a
    # factor 2 of its smallest pore (relative to the median) and of its largest S (measured 0.21 vs 0.14
    # and 1.9 vs 2.5 here; today's builder 0.0066 and 365)
    assert pores.min() / np.median(pores) >= 0.5 * first_ratio, (pores.min() / np.median(pores), first_ratio)
    assert new.contact_channel_shape.max() <= 2.0 * first_shape, (new.contact_channel_shape.max(), first_shape)
    energy = rng.random(old.n_cells) * old.volumes
    assert np.isclose(remap.cells_extensive(energy).sum(), energy.sum(), rtol=1e-12, atol=0)  # round-off (totals ~1e-6)
    mass = rng.random(old.n_vp)
    assert np.isclose(remap.vp_extensive(mass).sum(), mass.sum(), rtol=1e-12, atol=0)  # round-off of ~200 terms
