"""The compiled passes of solvers/thermal/advection_kernels.py against the array forms they replaced.

Expected values: the vectorised numpy forms of capacity_inflow, _upwind_values and geometry_lag as
they were before the compiled passes (main 3db29f5, copied below). The compiled passes add the same
terms in the same order (bincount and np.add.at add theirs one by one, in input order), so the
results must be equal bit for bit: asserted with ``array_equal``, no tolerance. Inputs: a structured
box with contact channels between random pores (some parallel to face channels, so cells gather
several terms), fluxes of both signs and exact zeros, held and free boundary faces.
"""

import numpy as np

from cosim.mesh import SharedMesh
from solvers.thermal.advection_operator import AdvectionPattern, _upwind_values, phase_advection_operator
from solvers.thermal.finite_volume_operator import cell_heights, geometry_lag
from solvers.thermal.advection_kernels import same_values
from solvers.thermal.properties import AdvectedPhase, capacity_inflow, phase_capacity_inflow


def _capacity_inflow_array(mesh, specific_heat, channel_flux=None, contact_flux=None, boundary_flux=None):
    m = mesh.n_cells
    cp = np.asarray(specific_heat, dtype=np.float64)
    pairs, fluxes = [], []
    if channel_flux is not None and len(channel_flux):
        pairs.append(mesh.face_cells[mesh.channel_face])
        fluxes.append(np.asarray(channel_flux, dtype=np.float64))
    if contact_flux is not None and len(contact_flux):
        pairs.append(mesh.fluid_cells[mesh.contact_channel_vp])
        fluxes.append(np.asarray(contact_flux, dtype=np.float64))
    d = np.zeros(m)
    if pairs:
        faces, mdot = np.concatenate(pairs), np.concatenate(fluxes)
        up = np.where(mdot >= 0, faces[:, 0], faces[:, 1])
        down = np.where(mdot >= 0, faces[:, 1], faces[:, 0])
        g = np.abs(mdot) * cp[up]
        d += np.bincount(down, g, m) - np.bincount(up, g, m)
    if boundary_flux is not None and len(boundary_flux):
        cells = mesh.boundary_cell
        d -= np.bincount(cells, np.asarray(boundary_flux, dtype=np.float64) * cp[cells], m)
    return d


def _upwind_values_array(mesh, pattern, phase, held, source):
    a, b = pattern.cell_a, pattern.cell_b
    specific_heat = phase.specific_heat
    mdot = np.zeros(len(a))
    if phase.channel is not None:
        mdot[: pattern.n_face] = phase.channel
    if phase.contact is not None and len(phase.contact):
        mdot[pattern.n_face:] = phase.contact
    forward = mdot >= 0
    g = np.abs(mdot) * specific_heat[np.where(forward, a, b)]
    zero = np.zeros_like(g)
    values = [np.where(forward, zero, g), np.where(forward, zero, -g), np.where(forward, g, zero), np.where(forward, -g, zero)]
    gb = np.zeros(len(mesh.boundary_cell))
    if phase.boundary is not None and len(phase.boundary):
        bflux = np.asarray(phase.boundary, dtype=np.float64)
        inflow = np.flatnonzero((bflux < 0) & np.isfinite(held))
        cells = mesh.boundary_cell[inflow]
        gb[inflow] = -bflux[inflow] * specific_heat[cells]
        np.add.at(source, cells, gb[inflow] * held[inflow])
    values.append(gb)
    return np.concatenate(values)


def _geometry_lag_array(nodes, reference_nodes, cells, heights):
    shift = np.sqrt(np.einsum("ij,ij->i", nodes - reference_nodes, nodes - reference_nodes))
    with np.errstate(divide="ignore", invalid="ignore"):
        ratio = shift[cells].max(axis=1) / heights
    return float(np.nan_to_num(ratio, nan=np.inf).max())


def _mesh_and_fluxes(seed):
    mesh = SharedMesh.structured_box([[0, 0, 0], [3e-3, 2e-3, 1e-3]], (6, 4, 2), solid=False)
    rng = np.random.default_rng(seed)
    mesh.contact_channel_vp = rng.integers(0, mesh.n_vp, (40, 2))
    mesh.contact_channel_vp[:5] = mesh.channel_vp[:5]  # parallel to face channels: several terms per entry
    mdot = rng.normal(0.0, 1e-9, mesh.n_channels)
    mdot[::7] = 0.0  # exact zeros (upwind a, -0.0 entries)
    contact = rng.normal(0.0, 1e-10, 40)
    cp = rng.uniform(1e3, 4e3, mesh.n_cells)
    bflux = rng.normal(0.0, 1e-9, len(mesh.boundary_cell))
    held = np.where(rng.random(len(bflux)) < 0.5, 293.15, np.nan)
    return mesh, mdot, contact, cp, bflux, held


def _same(a, b):
    """Equal bit for bit (the signs of zeros too)."""
    a, b = np.asarray(a), np.asarray(b)
    return a.shape == b.shape and a.tobytes() == b.tobytes()


def test_capacity_inflow_equals_the_array_form_bit_for_bit():
    for seed in range(4):
        mesh, mdot, contact, cp, bflux, held = _mesh_and_fluxes(seed)
        for args in ((mdot, contact, bflux), (mdot, None, bflux), (None, contact, None), (mdot, contact, None),
                     (None, None, bflux), (None, None, None), (mdot, np.zeros(0), bflux)):
            got, ref = capacity_inflow(mesh, cp, *args), _capacity_inflow_array(mesh, cp, *args)
            assert _same(got, ref), args
        # two phases flowing opposite ways: the sum of the phases' passes
        phases = [AdvectedPhase(cp, mdot, contact, bflux), AdvectedPhase(0.5 * cp, -mdot, 2 * contact, -bflux)]
        ref = _capacity_inflow_array(mesh, cp, mdot, contact, bflux) + _capacity_inflow_array(mesh, 0.5 * cp, -mdot, 2 * contact, -bflux)
        assert _same(phase_capacity_inflow(mesh, phases), ref)


def test_upwind_values_equal_the_array_form_bit_for_bit():
    for seed in range(4):
        mesh, mdot, contact, cp, bflux, held = _mesh_and_fluxes(seed)
        pattern = AdvectionPattern(mesh)
        for phase in (AdvectedPhase(cp, mdot, contact, bflux), AdvectedPhase(cp, mdot, None, bflux),
                      AdvectedPhase(cp, None, contact, None), AdvectedPhase(cp, mdot, contact, None)):
            s_got, s_ref = np.full(mesh.n_cells, 0.25), np.full(mesh.n_cells, 0.25)
            h = held if phase.boundary is not None else None
            got = _upwind_values(mesh, pattern, phase, h, s_got)
            ref = _upwind_values_array(mesh, pattern, phase, h, s_ref)
            assert _same(got, ref) and _same(s_got, s_ref)
            # the capacity inflow from the same pass: capacity_inflow's (the array form's) bit for bit
            d = np.zeros(mesh.n_cells)
            _upwind_values(mesh, pattern, phase, h, np.zeros(mesh.n_cells), d)
            assert _same(d, _capacity_inflow_array(mesh, cp, *phase[1:]))
        # and the assembled operator of two phases (values summed before the one assembly)
        phases = [AdvectedPhase(cp, mdot, contact, bflux), AdvectedPhase(0.5 * cp, -mdot, contact, -bflux)]
        a_mat, source, inflow = phase_advection_operator(mesh, phases, held, pattern, inflow=True)
        assert _same(inflow, phase_capacity_inflow(mesh, phases))
        assert _same(phase_advection_operator(mesh, [], held, pattern, inflow=True)[2], np.zeros(mesh.n_cells))
        s_ref = np.zeros(mesh.n_cells)
        v0 = _upwind_values_array(mesh, pattern, phases[0], held, s_ref)
        v1 = _upwind_values_array(mesh, pattern, phases[1], held, s_ref)
        values = v0 + v1
        ref = pattern.matrix(values)
        assert _same(a_mat.data, ref.data) and _same(a_mat.indices, ref.indices) and _same(source, s_ref)


def test_one_phase_operator_sums_its_values_in_place_bit_for_bit():
    # one phase: upwind_data_kernel sums the values into the pattern's places in the kernel that makes them;
    # expected: np.bincount of the array form's values (the former two passes), the source and the capacity
    # inflow of the array forms, all bit for bit (the zeros of a channel's other direction, of both signs, and
    # the places that gather several channels and boundary faces included)
    for seed in range(4):
        mesh, mdot, contact, cp, bflux, held = _mesh_and_fluxes(seed)
        pattern = AdvectionPattern(mesh)
        for phase in (AdvectedPhase(cp, mdot, contact, bflux), AdvectedPhase(cp, -mdot, None, bflux),
                      AdvectedPhase(cp, None, contact, None), AdvectedPhase(0.5 * cp, mdot, contact, -bflux)):
            h = held if phase.boundary is not None else None
            a_mat, source, inflow = phase_advection_operator(mesh, [phase], h, pattern, inflow=True)
            s_ref = np.zeros(mesh.n_cells)
            values = _upwind_values_array(mesh, pattern, phase, h, s_ref)
            assert _same(a_mat.data, np.bincount(pattern.position, values, pattern.nnz))
            assert _same(a_mat.indices, pattern.indices) and _same(source, s_ref)
            assert _same(inflow, _capacity_inflow_array(mesh, cp if phase.specific_heat is cp else phase.specific_heat,
                                                        *phase[1:]))
            assert np.any(a_mat.data != 0.0)  # (not a pattern of zeros)
            a2, s2 = phase_advection_operator(mesh, [phase], h, pattern)  # without the inflow: the same matrix
            assert _same(a2.data, a_mat.data) and _same(s2, source)


def test_pattern_sum_equals_bincount_bit_for_bit():
    # AdvectionPattern.matrix sums the values into the places in a compiled pass: np.bincount's sums, in its
    # order (the diagonal places gather terms of several channels, of both blocks and of boundary faces)
    for seed in range(3):
        mesh, mdot, contact, cp, bflux, held = _mesh_and_fluxes(seed)
        pattern = AdvectionPattern(mesh)
        rng = np.random.default_rng(seed)
        values = rng.normal(0.0, 1.0, len(pattern.position)) * 10.0 ** rng.integers(-8, 8, len(pattern.position))
        values[::5] = 0.0
        values[1::11] = -0.0
        got = pattern.matrix(values)
        assert _same(got.data, np.bincount(pattern.position, values, pattern.nnz))
        assert np.bincount(pattern.position, minlength=pattern.nnz).max() > 2  # places that gather several terms


def test_same_values_is_array_equal():
    # the receive's early-exit comparison against np.array_equal: a difference first, last, a NaN (never
    # equal), another shape, -0.0 against 0.0 (equal), lists
    rng = np.random.default_rng(4)
    a = rng.normal(size=1000)
    cases = [a.copy(), a[:-1].copy(), a.reshape(10, 100).copy(), np.where(a == a[0], -0.0, a)]
    for i in (0, 499, 999):
        b = a.copy()
        b[i] = np.nextafter(b[i], np.inf)
        cases.append(b)
    nan = a.copy()
    nan[7] = np.nan
    cases.append(nan)
    zeros = np.zeros(5)
    for b in cases:
        assert same_values(a, b) == np.array_equal(a, b)
    assert not same_values(nan, nan) and same_values(zeros, -zeros) and same_values([1.0, 2.0], np.array([1.0, 2.0]))


def test_geometry_lag_equals_the_array_form():
    mesh, *_ = _mesh_and_fluxes(0)
    rng = np.random.default_rng(3)
    heights = cell_heights(mesh.nodes, mesh.cells)
    for scale in (0.0, 1e-9, 1e-5):
        moved = mesh.nodes + rng.normal(0.0, scale, mesh.nodes.shape)
        assert geometry_lag(moved, mesh.nodes, mesh.cells, heights) == _geometry_lag_array(moved, mesh.nodes, mesh.cells, heights)
    # a degenerate reference cell (h = 0): past any tolerance, moved (the largest float) or not (0 / 0: inf)
    flat = heights.copy()
    flat[3] = 0.0
    moved = mesh.nodes + rng.normal(0.0, 1e-9, mesh.nodes.shape)
    lag = geometry_lag(moved, mesh.nodes, mesh.cells, flat)
    assert lag == _geometry_lag_array(moved, mesh.nodes, mesh.cells, flat) and lag > 1e300
    assert geometry_lag(mesh.nodes, mesh.nodes, mesh.cells, flat) == np.inf == _geometry_lag_array(mesh.nodes, mesh.nodes, mesh.cells, flat)
