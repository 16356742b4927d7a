"""The compiled node motion (:func:`cosim.mesh.node_motion.riding_nodes`) against the numpy form it replaced
(scipy's rotation matrices and einsum, the second method) and against a rotation known by hand."""

import numpy as np
import pytest

from cosim.mesh.node_motion import riding_nodes
from cosim.mesh.shared_mesh import quaternion_to_matrix


def _numpy_form(nodes, owner_of, offsets, positions, orientations=None, radii=None, radii0=None):
    x = nodes.copy()
    ride = owner_of >= 0
    owner = owner_of[ride]
    offset = offsets[ride]
    if radii is not None and radii0 is not None:
        offset = offset * (radii[owner] / radii0[owner])[:, None]
    if orientations is not None:
        offset = np.einsum("nij,nj->ni", quaternion_to_matrix(orientations[owner]), offset)
    x[ride] = positions[owner] + offset
    return x


@pytest.fixture
def packing():
    rng = np.random.default_rng(7)
    p, n = 500, 3000
    q = rng.normal(size=(p, 4))  # not unit: both forms normalise first
    r0 = rng.uniform(5e-4, 8e-4, p)
    return dict(nodes=rng.uniform(0.0, 0.015, (n, 3)), owner_of=rng.integers(-1, p, n),
                offsets=rng.normal(size=(n, 3)) * 7e-4, positions=rng.uniform(0.0, 0.015, (p, 3)),
                orientations=q, radii=r0 * (1 + 1e-3 * rng.normal(size=p)), radii0=r0)


@pytest.mark.parametrize("given", [(), ("radii", "radii0"), ("orientations",), ("orientations", "radii", "radii0")])
def test_the_nodes_are_the_numpy_forms(packing, given):
    base = {k: packing[k] for k in ("nodes", "owner_of", "offsets", "positions")}
    extra = {k: packing[k] for k in given}
    ours = riding_nodes(*base.values(), **extra)
    theirs = _numpy_form(*base.values(), **extra)
    # the same operations; only the order of the three products' sum could differ from numpy's einsum on
    # another build (on this one it is the same to the bit): a few ulp of the 1.5e-2 m coordinates
    assert np.allclose(ours, theirs, rtol=0, atol=1e-17)
    box = packing["owner_of"] < 0
    assert np.array_equal(ours[box], packing["nodes"][box])  # box nodes stay


def test_a_quarter_turn_about_z_and_a_grown_sphere():
    nodes = np.zeros((2, 3))
    owner_of = np.array([0, -1])
    offsets = np.array([[1e-3, 0.0, 0.0], [0.0, 0.0, 0.0]])
    half = np.pi / 4
    q = np.array([[np.cos(half), 0.0, 0.0, np.sin(half)]])  # x -> y
    x = riding_nodes(nodes, owner_of, offsets, np.array([[1.0, 2.0, 3.0]]), q, np.array([2e-3]), np.array([1e-3]))
    assert np.allclose(x[0], [1.0, 2.0 + 2e-3, 3.0], rtol=0, atol=1e-15)  # offset doubled and turned onto +y
    assert np.array_equal(x[1], [0.0, 0.0, 0.0])


def test_bad_particle_arrays_are_refused():
    nodes, owner_of, offsets = np.zeros((1, 3)), np.array([3]), np.zeros((1, 3))
    with pytest.raises(IndexError, match="rides on particle 3 but the particle arrays have 2 rows"):
        riding_nodes(nodes, owner_of, offsets, np.zeros((2, 3)))
    with pytest.raises(ValueError, match="zero norm quaternions"):
        riding_nodes(nodes, np.array([0]), offsets, np.zeros((1, 3)), np.zeros((1, 4)))


def test_the_volume_rates_of_a_move_are_the_volume_differences():
    """SharedMesh.move_nodes forms the rates in the volume pass (geometry.tet_volumes_and_rates): equal to the
    bit to (tet_signed_volumes(new) - tet_signed_volumes(old)) / dt, the form it replaced."""
    from cosim.mesh import geometry as geo
    from cosim.mesh.shared_mesh import SharedMesh

    mesh = SharedMesh.structured_box([[0, 0, 0], [1, 1, 1]], (3, 3, 3))
    old = mesh.volumes.copy()
    moved = mesh.nodes + np.random.default_rng(1).normal(0.0, 0.02, mesh.nodes.shape)
    rates = mesh.move_nodes(moved, 0.25)
    new = geo.tet_signed_volumes(moved, mesh.cells)
    assert np.array_equal(mesh.volumes, new) and np.array_equal(rates, (new - old) / 0.25)
    assert np.any(rates != 0.0)
