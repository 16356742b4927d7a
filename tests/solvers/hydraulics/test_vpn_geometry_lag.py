"""The pore network's channel geometry kept through small moves of the mesh (``hydraulics.geometry_tolerance``).

Expected values: with the lag off (tolerance 0) the channel set is that of
:func:`solvers.hydraulics.vpn.channels.network_channels` at the moved nodes (the reference); with it
on, the lengths and widths are those at the nodes of the last rebuild while the largest node
displacement is within the tolerance of the smallest cell altitude
(:func:`solvers.thermal.finite_volume_operator.geometry_lag`), and rebuilt beyond it. The pore
volumes follow every move, so the network's mass balance (initial mass = mass now + boundary
outflow) is exact either way (round-off only).
"""

import numpy as np
import pytest

from cosim.fields import FieldStore
from cosim.mesh import SharedMesh
from solvers.hydraulics import create_vpn_implicit
from solvers.hydraulics.vpn.channels import network_channels

BOX = [[0, 0, 0], [4e-3, 2e-3, 2e-3]]
DT = 1e-6  # [s]


def moved(tolerance: float, shift: float, steps: int = 4, restore_at: int | None = None):
    """A fluid box network stepped while its nodes drift by ``shift`` of 4 mm per step; with
    ``restore_at = k`` a second network is initialised at step k's mesh and restored from the
    first's saved state, and goes on in its place."""
    options = {"gamma": 0.2, "liquid": {"backend": "linear", "fluid": "water"}, "geometry_tolerance": tolerance,
               "boundary": {"xmin": {"kind": "pressure", "value": 3e5}, "xmax": {"kind": "pressure", "value": 1e5}}}
    mesh = SharedMesh.structured_box(BOX, (8, 4, 4), solid=False)
    comp = create_vpn_implicit(options)
    fields = FieldStore()
    comp.initialize(mesh, fields)
    m0 = float(comp.liquid_mass.sum())
    direction = np.random.default_rng(3).uniform(-1.0, 1.0, mesh.nodes.shape) * 4e-3
    for k in range(steps):
        if k == restore_at:
            state = comp.save_state()
            comp = create_vpn_implicit(options)
            comp.initialize(mesh, FieldStore())
            comp.restore_state(state)
        fields["cell.volume_rate"] = mesh.move_nodes(mesh.nodes + shift * direction, DT)
        comp.receive(fields)
        comp.step(DT)
    return comp, mesh, m0


def _directions(mesh, comp):
    """The unit vectors from pore i to pore j of the channels at ``mesh``'s nodes (the shear's direction)."""
    t = mesh.centroids[mesh.fluid_cells[comp._j]] - mesh.centroids[mesh.fluid_cells[comp._i]]
    return t / np.linalg.norm(t, axis=1)[:, None]


def test_off_the_channels_follow_every_move():
    comp, mesh, _ = moved(0.0, 1e-5)
    ref = network_channels(mesh, comp.options, comp._reference)
    np.testing.assert_array_equal(comp._L, ref.length)
    np.testing.assert_array_equal(comp._b, ref.width)
    # the wall shear's directions too (1e-15: the same formula, round-off of the normalisation)
    np.testing.assert_allclose(comp._direction, _directions(mesh, comp), rtol=0, atol=1e-15)


def test_on_the_geometry_is_kept_within_the_tolerance_and_rebuilt_beyond():
    # 1e-5 of 4 mm per step (<= 40 nm per node) against cells ~0.2 mm high: a lag of ~1e-3 after 4 steps
    comp, mesh, m0 = moved(1e-2, 1e-5)
    assert 0 < comp.geometry_lag <= 1e-2
    start = SharedMesh.structured_box(BOX, (8, 4, 4), solid=False)
    at_start = network_channels(start, comp.options, comp._reference)
    np.testing.assert_array_equal(comp._L, at_start.length)  # kept from the build
    np.testing.assert_allclose(comp._direction, _directions(start, comp), rtol=0, atol=1e-15)  # as above
    now = network_channels(mesh, comp.options, comp._reference)
    assert np.max(np.abs(comp._L - now.length) / now.length) > 1e-6  # it did move
    # the lag changes each length by about the relative displacement, within the tolerance
    assert np.max(np.abs(comp._L - now.length) / now.length) < 2e-2
    # the mass balance holds exactly (volumes follow every move): 1e-12 relative is round-off of the sums
    assert abs(m0 - comp.liquid_mass.sum() - comp.boundary_outflow) <= 1e-12 * m0
    # a move of 1e-3 of 4 mm per step (~4 um, ~2% of a cell height): rebuilt at every move
    big, mesh_big, _ = moved(1e-2, 1e-3)
    np.testing.assert_array_equal(big._L, network_channels(mesh_big, big.options, big._reference).length)


def test_the_lagged_pressures_stay_close_to_the_reference():
    lagged, _, _ = moved(1e-2, 1e-5)
    exact, _, _ = moved(0.0, 1e-5)
    # the conductances differ by ~the lag (1e-3 relative); the pressure drop is 2e5 Pa, so the pressures
    # differ by well under 1e-3 of it (a lag ignored in full would be ~1e-3 x 2e5 = 200 Pa at most)
    diff = np.max(np.abs(lagged.pressure - exact.pressure))
    assert diff < 200.0
    assert diff > 0.0  # the lag is really in effect


def test_a_restored_network_keeps_the_saved_geometry_and_steps_identically():
    straight, _, _ = moved(1e-2, 1e-5, steps=4)
    restored, _, _ = moved(1e-2, 1e-5, steps=4, restore_at=2)
    np.testing.assert_array_equal(restored._L, straight._L)
    np.testing.assert_array_equal(restored.pressure, straight.pressure)


def test_a_bad_tolerance_names_the_key():
    with pytest.raises(ValueError, match="hydraulics.geometry_tolerance"):
        create_vpn_implicit({"liquid": {"backend": "linear", "fluid": "water"}, "geometry_tolerance": -1.0})


def test_the_refresh_sees_every_change_of_the_nodes_and_none_without():
    # the refresh's check of its inputs (component._geometry_unchanged, kept copies of the nodes and spheres):
    # an unchanged mesh keeps the channel set object; nodes replaced, or changed in place, rebuild it, as the
    # digest of their bytes did (expected: the lag-off channel set at the new nodes, network_channels)
    options = {"gamma": 0.2, "liquid": {"backend": "linear", "fluid": "water"}, "geometry_tolerance": 0.0}
    mesh = SharedMesh.structured_box(BOX, (4, 2, 2), solid=False)
    comp = create_vpn_implicit(options)
    fields = FieldStore()
    comp.initialize(mesh, fields)
    kept = comp.channels
    comp.receive(fields)
    assert comp.channels is kept  # nothing moved: nothing recomputed
    mesh.move_nodes(mesh.nodes * (1.0 + 1e-3), DT)
    comp.receive(fields)
    assert comp.channels is not kept
    np.testing.assert_array_equal(comp._L, network_channels(mesh, comp.options, comp._reference).length)
    kept = comp.channels
    mesh.nodes[3, 0] += 1e-5  # in place: the same array object
    comp.receive(fields)
    assert comp.channels is not kept
