"""Contact channels (cosim.mesh.contacts, solvers.hydraulics.apertures, vpn.channels).

Expected values: the heat bar's fluid cells percolate through the contact channels (issue 11: a
through-path on the face channels alone appears only at porosity 0.25); with the face channels
~1e6 times more conductive than the contacts, the intact specimen's permeability is the contact
network's, which is h0^3 times geometry (cubic law, eq. 1); a bar split by one planar crack of
opening w carries the parallel-plate (plane Poiseuille) flux rho w^3 W dP / (12 mu L); openings
follow the DEM's stress-free reference overlap (DESIGN.md §1).
"""

import numpy as np
import pytest

from cosim.fields import FieldStore
from cosim.mesh import FLUID, SOLID, SharedMesh, build_mesh
from cosim.mesh.contacts import attach_contact_channels
from cosim.scene import load_scene
from solvers.hydraulics import create_vpn_implicit, parse_options
from solvers.hydraulics.apertures import contact_aperture, contact_opening, reference_overlap
from solvers.hydraulics.vpn.permeability import effective_permeability, flow_through_plane

LINEAR_WATER = {"backend": "linear", "fluid": "water"}
HELD_Z = {"zmin": {"kind": "pressure", "value": 2e5}, "zmax": {"kind": "pressure", "value": 1e5}}


@pytest.fixture(scope="module")
def heat_bar_mesh():
    from cosim.build import build_specimen

    scene = load_scene("scenarios/heat_diffusion_bar.toml")
    spec = build_specimen(scene)
    return build_mesh(spec, scene.mesh.resolution, seed=scene.specimen.seed)


def _parts_touching(mesh, comp):
    label, _ = comp._parts()
    fb = mesh.cell_vp[mesh.boundary_cell]
    ends = [set(label[fb[(mesh.boundary_tag == t) & (fb >= 0)]]) for t in (4, 5)]  # zmin, zmax
    return ends[0] & ends[1]


def test_heat_bar_percolates_through_the_contacts(heat_bar_mesh):
    m = heat_bar_mesh
    assert len(m.contact_channel_vp) == m.entity_sizes()["contact_channel"] > 0
    opts = {"liquid": LINEAR_WATER, "boundary": HELD_Z}
    with_contacts = create_vpn_implicit(opts)
    with_contacts.initialize(m, FieldStore())
    without = create_vpn_implicit(opts | {"contact_channels": False})
    without.initialize(m, FieldStore())
    assert len(_parts_touching(m, without)) == 0  # the face channels alone: no through-path (issue 11)
    joined = _parts_touching(m, with_contacts)
    assert len(joined) == 1
    label, _ = with_contacts._parts()
    volume = m.volumes[m.fluid_cells]
    assert volume[label == joined.pop()].sum() > 0.99 * volume.sum()  # nearly all the pore space


def test_intact_permeability_scales_as_h0_cubed(heat_bar_mesh):
    k = {h0: effective_permeability(heat_bar_mesh, "z", contact_aperture=h0) for h0 in (1e-7, 5e-7, 1e-6)}
    ratio = np.array([k[h0].permeability / h0**3 for h0 in k])
    # 1e-3: the face channels' finite conductance (h0^3 / h_face^3 ~ 1e-6) and the steady solve's
    # precision in the contact-limited regime (sections agree to 3e-4 at h0 = 1e-7)
    np.testing.assert_allclose(ratio, ratio[1], rtol=1e-3)
    # the default h0 gives a concrete-like permeability (1e-18 to 1e-16 m^2)
    assert 1e-18 < k[5e-7].permeability < 1e-16
    for r in k.values():  # steady: the same flow through every section
        np.testing.assert_allclose(r.sections, r.permeability, rtol=1e-3)  # same reason as above


def _split_bar(shape=(2, 4, 20), ends=2, size=(2e-3, 2e-3, 1e-2)):
    """A bar of two solid halves (particles 0 | 1 across x = size/2) between fluid end layers;
    their contact sheet is the plane x = size/2."""
    box = np.array([[0, 0, 0], size], float)
    base = SharedMesh.structured_box(box, shape, solid=False)
    c = base.centroids
    dz = size[2] / shape[2]
    fluid = (c[:, 2] < ends * dz) | (c[:, 2] > size[2] - ends * dz)
    particle = np.where(fluid, -1, (c[:, 0] > 0.5 * size[0]).astype(np.int64))
    m = SharedMesh(base.nodes, base.cells, np.where(fluid, FLUID, SOLID).astype(np.int8), particle, box)
    attach_contact_channels(m)
    return m, size[2] - 2 * ends * dz


@pytest.mark.parametrize("shape", [(2, 4, 20), (2, 8, 40)])
def test_planar_crack_carries_the_parallel_plate_flux(shape):
    m, length = _split_bar(shape)
    R, d = 5e-3, 1e-4  # two large spheres whose radical plane is x = 1 mm, overlapping by 2d
    ref = (np.array([[1e-3 - R + d, 1e-3, 5e-3], [1e-3 + R - d, 1e-3, 5e-3]]), np.array([R, R]))
    h0 = 1e-8
    for w in (1e-5, 4e-5):  # w >> h0
        now = ref[0].copy()
        now[1, 0] += w
        m.set_spheres(now, ref[1])
        comp = create_vpn_implicit({"liquid": LINEAR_WATER, "contact_aperture": h0, "initial_pressure": 1.5e5,
                                    "boundary": HELD_Z})
        comp._reference = ref
        comp.initialize(m, FieldStore())
        np.testing.assert_allclose(comp.channels.split(comp._h)[1], h0 + w, rtol=1e-9)  # h = h0 + opening
        comp.solve_steady()
        q = flow_through_plane(m, comp._i, comp._j, comp.channel_fluxes()[0], 2, 5e-3)
        rho = float(comp.liquid.density(1.5e5, 293.15))
        mu = float(comp.liquid.dynamic_viscosity(1.5e5, 293.15))
        plate = rho * w**3 * 2e-3 * 1e5 / (12 * mu * length)
        # 5% (the bound); measured 1.003 = (1 + h0/w)^3 at w = 1e-5: linear finite
        # elements on the sheet are exact for the linear pressure of a plate
        assert abs(q / plate - 1.0) < 0.05


def test_opening_against_the_stress_free_reference():
    centres0 = np.array([[0.0, 0, 0], [1.5e-3, 0, 0], [4e-3, 0, 0]])
    radii = np.array([1e-3, 1e-3, 1e-3])
    pairs = np.array([[0, 1], [1, 2]])
    u0 = reference_overlap(centres0, radii, pairs)
    np.testing.assert_allclose(u0, [0.5e-3, -0.5e-3], rtol=1e-12)  # overlapping bond; a pair apart: minus its gap
    moved = centres0.copy()
    moved[1:, 0] += 2e-4  # the bond opens by 0.2 mm; the second pair keeps its gap of 0.5 mm: no opening
    np.testing.assert_allclose(contact_opening(moved, radii, pairs, u0), [2e-4, 0.0], rtol=1e-12, atol=1e-18)
    pressed = centres0.copy()
    pressed[1, 0] -= 1e-4  # pressed beyond the reference: no opening
    np.testing.assert_array_equal(contact_opening(pressed, radii, pairs, u0)[0], 0.0)
    np.testing.assert_allclose(contact_aperture(1e-6, [2e-4, 0.0]), [2.01e-4, 1e-6], rtol=1e-12)


def test_negative_residual_aperture_is_refused_naming_the_key():
    with pytest.raises(ValueError, match=r"^hydraulics\.contact_aperture = -1e-06: allowed: a finite number >= 0$"):
        parse_options({"contact_aperture": -1e-6})
    with pytest.raises(ValueError, match="hydraulics.contact_aperture"):
        contact_aperture(-1.0, [0.0])


def test_one_channel_set_gamma_on_the_faces_only():
    from solvers.hydraulics.vpn.channels import CONTACT, FACE, network_channels

    m, _ = _split_bar()
    one = network_channels(m, parse_options({"gamma": 1.0, "contact_aperture": 1e-6}))
    half = network_channels(m, parse_options({"gamma": 0.5, "contact_aperture": 1e-6}))
    assert one.n_face == m.n_channels and one.n_contact == len(m.contact_channel_vp) > 0
    np.testing.assert_array_equal(one.kind, np.r_[np.full(m.n_channels, FACE), np.full(one.n_contact, CONTACT)])
    np.testing.assert_array_equal(np.c_[one.i, one.j], np.r_[m.channel_vp, m.contact_channel_vp])
    f1, c1 = one.split(one.aperture)
    f2, c2 = half.split(half.aperture)
    np.testing.assert_array_equal(f2, 0.5 * f1)  # gamma scales the face apertures (eq. 2) ...
    np.testing.assert_array_equal(c2, c1)  # ... and not h0, itself the calibrated value
    closed = network_channels(m, parse_options({"contact_channels": False}))
    assert closed.n_contact == one.n_contact and np.all(closed.split(closed.aperture)[1] == 0.0)
