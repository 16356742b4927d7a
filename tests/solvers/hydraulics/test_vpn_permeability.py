"""Apertures from the pore gap, the steady solve and the network's effective permeability.

Expected values: the gap between two spheres on their line of centres is their surface distance
(geometry); the gap search with k candidates equals the search over every sphere; on the
structured bar the steady solve gives the linear profile and the permeability the explicit
steady state measures (test_vpn_bar); on a packing the permeability from gap apertures converges
as the mesh is refined (at least at first order in the point spacing, which is
resolution^-1/2), while the one from face apertures (eq. 2) falls with the cell size squared.
"""

import numpy as np
import pytest

from cosim.fields import FieldStore
from cosim.mesh import SharedMesh, build_mesh
from cosim.mesh.geometry import pore_gap
from cosim.specimen import random_packing
from solvers.hydraulics import create_vpn, create_vpn_implicit
from solvers.hydraulics.vpn.network import gap_apertures
from solvers.hydraulics.vpn.permeability import effective_permeability

LINEAR_WATER = {"backend": "linear", "fluid": "water"}
HELD_Z = {"zmin": {"kind": "pressure", "value": 2e5}, "zmax": {"kind": "pressure", "value": 1e5}}


def test_pore_gap_between_two_spheres_is_their_surface_distance():
    centres = np.array([[0.0, 0.0, 0.0], [3.0, 0.0, 0.0], [0.0, 10.0, 0.0]])
    radii = np.array([1.0, 1.5, 1.0])
    points = [[1.2, 0, 0], [1.4, 0, 0], [0.5, 0, 0]]  # two in the gap, one inside sphere 0
    gap, _ = pore_gap(points, centres, radii)
    # 3 - 1 - 1.5 = 0.5 wherever the point lies on the line; inside a sphere d1 = 0: 3 - 0.5 - 1.5
    np.testing.assert_allclose(gap, [0.5, 0.5, 1.0], rtol=1e-14)  # exact up to round-off


def test_pore_gap_search_equals_the_search_over_every_sphere():
    # radii over a factor 10 so that a farther, larger sphere is often nearer: the search must widen
    rng = np.random.default_rng(0)
    centres, radii = rng.uniform(0.0, 0.01, (150, 3)), rng.uniform(0.0003, 0.003, 150)
    x = rng.uniform(0.0, 0.01, (2000, 3))
    gap, search = pore_gap(x, centres, radii, k=4)
    every, _ = pore_gap(x, centres, radii, k=len(radii))
    assert search.candidates.shape[1] > 4  # it did widen
    np.testing.assert_array_equal(gap, every)  # the same spheres, the same arithmetic


def test_pore_gap_follows_moved_spheres():
    s = random_packing([0.01, 0.01, 0.01], (0.001, 0.0015), porosity=0.4, overlap=0.2, seed=2)
    x = np.random.default_rng(1).uniform(0.0, 0.01, (1000, 3))
    _, search = pore_gap(x, s.positions, s.radii)
    for sd in (1e-5, 1e-3):  # small moves re-measure the same candidates; large ones search again
        moved = s.positions + np.random.default_rng(2).normal(0.0, sd, s.positions.shape)
        again, after = pore_gap(x, moved, s.radii, search)
        fresh, _ = pore_gap(x, moved, s.radii)
        np.testing.assert_array_equal(again, fresh)  # exact either way
        assert (after is search) == (sd == 1e-5)


def test_gap_apertures_keep_the_face_cross_section_and_close_at_zero_gap():
    area = np.array([2e-7, 3e-7, 1e-7])
    gap = np.array([4e-4, 1e-4, 0.0])
    h, b = gap_apertures(area, gap, gamma=0.5)
    np.testing.assert_allclose(h, 0.5 * gap)
    np.testing.assert_allclose(h[:2] * b[:2] / 0.5, area[:2])  # cross-section gap x width = the face's
    assert h[2] == 0.0 and b[2] == 0.0 and np.all(np.isfinite(h**3 * b))


def test_gap_apertures_need_a_mesh_of_spheres():
    mesh = SharedMesh.structured_box([[0, 0, 0], [1e-2, 1e-3, 1e-3]], (4, 1, 1), solid=False)
    comp = create_vpn_implicit({"liquid": LINEAR_WATER, "aperture": "gap"})
    with pytest.raises(ValueError, match="aperture = 'gap' needs a mesh built from a sphere packing"):
        comp.initialize(mesh, FieldStore())


def test_steady_solve_on_the_structured_bar():
    from scenarios.pressure_diffusion_bar import bar_mesh

    p_high, p_low, length = 2e5, 1e5, 1e-2
    mesh = bar_mesh(length, 20)
    result = effective_permeability(mesh, "x", p_high=p_high, p_low=p_low)
    # the same bar stepped explicitly until the pressure stops changing (1e-10 of the drop per 1000 steps)
    comp = create_vpn({"liquid": LINEAR_WATER, "initial_pressure": 0.5 * (p_high + p_low),
                       "boundary": {"xmin": {"kind": "pressure", "value": p_high}, "xmax": {"kind": "pressure", "value": p_low}}})
    comp.initialize(mesh, FieldStore())
    while True:
        before = comp.pressure.copy()
        for _ in range(1000):
            comp.step(comp.max_dt())
        if np.max(np.abs(comp.pressure - before)) < 1e-10 * (p_high - p_low):
            break
    # what is left of the transient when the explicit run stops: ~1e-9 of the drop
    np.testing.assert_allclose(result.component.pressure, comp.pressure, rtol=0, atol=1e-7 * (p_high - p_low))
    x = mesh.centroids[mesh.fluid_cells, 0]
    # the linear profile to the O(dx) boundary layer of test_vpn_bar (0.57 % at 20 cells)
    assert np.max(np.abs(result.component.pressure - (p_high - (p_high - p_low) * x / length))) < 0.01 * (p_high - p_low)
    # at steady state the flow through every section is the same; the direct solve is exact to round-off
    assert np.ptp(result.sections) < 1e-9 * result.permeability
    # the regression value of this mesh in test_vpn_bar (k/dx^2 = 0.0369, from the explicit steady state)
    assert result.permeability / (length / 20) ** 2 == pytest.approx(0.0369, rel=0.01)


def test_steady_solve_needs_a_held_pressure(small_mesh):
    comp = create_vpn_implicit({"liquid": LINEAR_WATER})
    comp.initialize(small_mesh, FieldStore())
    with pytest.raises(ValueError, match="needs a face with prescribed pressure"):
        comp.solve_steady()


def test_large_implicit_steps_reach_the_steady_state_without_overshoot(small_mesh):
    # steps of 1 s are ~1e7 diffusion times of this liquid-filled bar and ~1e13 relaxation times of
    # its stiffest pore: the pressures must still stay between the held ones (backward Euler on
    # an M-matrix) and agree with the steady solve
    # the face channels only: pores joined through contact channels relax in ~100 s, not in 1 s
    comp = create_vpn_implicit({"liquid": LINEAR_WATER, "aperture": "gap", "initial_pressure": 1e5, "boundary": HELD_Z,
                                "contact_channels": False})
    comp.initialize(small_mesh, FieldStore())
    m0 = comp.total_masses()[0]
    label, _ = comp._parts()
    live = np.isin(label, label[comp._held_vp])  # the parts of the network the held faces reach
    assert 0 < live.sum() < len(live)  # this mesh has sealed pores too
    for _ in range(3):
        comp.step(1.0)
    # 1 Pa = 1e-5 of the drop: the mass correction of each part shifts its pores by ~0.5 Pa here
    # (the summed Newton residual over the part's compliance)
    assert comp.pressure.min() > 1e5 - 1.0 and comp.pressure.max() < 2e5 + 1.0
    # the total changes by what left through the held faces (net), to the round-off of the gross
    # flow through them (in and out, each ~the flow through the mid-plane; ~30x the content here)
    from solvers.hydraulics.vpn.permeability import flow_through_plane

    gross = 2 * 3.0 * abs(flow_through_plane(small_mesh, comp._i, comp._j, comp.channel_fluxes()[0], 2, 0.01))
    assert gross > 10 * m0
    assert abs(comp.total_masses()[0] - (m0 - comp.boundary_outflow)) < 1e-12 * gross
    # sealed pores neither gain nor lose: their pressure stays the initial one to round-off
    np.testing.assert_allclose(comp.pressure[~live], 1e5, rtol=1e-9)
    stepped = comp.pressure.copy()
    comp.solve_steady()
    assert np.max(np.abs(stepped - comp.pressure)[live]) < 1.0


@pytest.fixture(scope="module")
def permeabilities(small_specimen):
    out = {}
    for res in (24, 48, 96):
        mesh = build_mesh(small_specimen, res)
        # the face network's own convergence (contact channels closed; they add 5e-8 of k here)
        out[res] = {a: effective_permeability(mesh, "z", aperture=a, contact_channels=False).permeability
                    for a in ("gap", "face")}
    return out


def test_gap_permeability_converges_as_the_mesh_is_refined(permeabilities):
    k = [permeabilities[r]["gap"] for r in (24, 48, 96)]
    d1, d2 = k[1] - k[0], k[2] - k[1]
    # first order in the point spacing (~ resolution^-1/2) shrinks the change by 1/sqrt(2) per
    # doubling; measured 9.95, 11.65, 12.40 e-9 m^2 (ratio 0.44)
    assert abs(d2) < abs(d1) / np.sqrt(2)
    # the change from 48 to 96 points is 6 % (12.61e-9 at 192: slow study below)
    assert abs(d2) < 0.1 * k[2]


def test_face_permeability_falls_with_the_cell_size_squared(permeabilities):
    # eq. 2 apertures scale with the cells, so k ~ spacing^2 ~ 1/resolution: 0.5 per doubling;
    # measured 2.43, 1.70, 0.94 e-9 m^2 (0.70, 0.55: the coarsest mesh is not yet in that regime)
    ratio = permeabilities[96]["face"] / permeabilities[48]["face"]
    assert 0.4 < ratio < 0.65  # 0.5 +- the pore-scale scatter of one mesh (0.02-0.08 over mesh seeds)


@pytest.mark.slow
def test_gap_permeability_converges_over_mesh_seeds(small_specimen):
    # four doublings, three mesh seeds each (the random orientation of the surface lattices):
    # means measured 9.04, 11.94, 12.51, 12.62 e-9 m^2 at 24, 48, 96, 192 points per sphere
    means = []
    for res in (24, 48, 96, 192):
        ks = [effective_permeability(build_mesh(small_specimen, res, seed=seed), "z", aperture="gap").permeability
              for seed in range(3)]
        means.append(np.mean(ks))
    changes = np.abs(np.diff(means))
    assert np.all(changes[1:] < changes[:-1] / np.sqrt(2))  # at least first order at every doubling
    assert changes[-1] < 0.02 * means[-1]  # within 2 % from 96 to 192 (measured 0.9 %)


def test_gamma_scales_interior_and_boundary_channels_alike(small_mesh):
    # gap apertures: conductance gamma^3 H^2 A_perp / (12 mu L) through every face, a held face's
    # half-channel included (its A_perp from the gamma-free slot of channel_geometry)
    from cosim.mesh.geometry import channel_geometry

    gamma = 0.5
    comp = create_vpn_implicit({"liquid": LINEAR_WATER, "aperture": "gap", "gamma": gamma, "boundary": HELD_Z})
    comp.initialize(small_mesh, FieldStore())
    m = small_mesh
    area = m.channel_aperture * m.channel_width
    gap = m.channel_gap()
    open_ = gap > 0
    face = slice(0, comp.channels.n_face)  # the face channels (the contact channels follow them)
    np.testing.assert_allclose((comp._h[face]**3 * comp._b[face])[open_] / (gap**2 * area)[open_], gamma**3, rtol=1e-12)
    faces = comp._held_faces
    c = m.centroids[m.boundary_cell[faces]]
    f = m.boundary_centroid[faces]
    _, h0, b0 = channel_geometry(m.nodes, m.boundary_nodes[faces], c, 2 * f - c, 1.0)
    bgap = m.boundary_gap()[faces]
    held = bgap > 0
    np.testing.assert_allclose((comp._held_h**3 * comp._held_b)[held] / (bgap**2 * h0 * b0)[held], gamma**3, rtol=1e-12)


def test_steady_solve_refuses_inflow_with_no_way_out():
    # every channel closed (h^3 underflows to 0): the mass fed at xmin cannot reach the held xmax
    mesh = SharedMesh.structured_box([[0, 0, 0], [4e-3, 1e-3, 1e-3]], (4, 1, 1), solid=False)
    comp = create_vpn_implicit({"liquid": LINEAR_WATER, "gamma": 1e-120,
                                "boundary": {"xmin": {"kind": "mass_flow", "value": 1e-6},
                                             "xmax": {"kind": "pressure", "value": 1e5}}})
    comp.initialize(mesh, FieldStore())
    with pytest.raises(ValueError, match="no path to a pressure-held face"):
        comp.solve_steady()
