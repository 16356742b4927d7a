"""Contact-channel openings through moves and remeshes (solvers.hydraulics.apertures, vpn.channels).

Expected values: a channel's aperture is h0 plus the normal opening of its pair beyond the
reference packing, w = max(0, u0 s - u) with u = ra + rb - |xb - xa|, u0 the signed overlap of
the specimen as built (DESIGN.md §1; docs/paper_comparison.md §4) and s = (ra + rb) / (r0a + r0b)
the pair's thermal strain (the DEM's expanding bond reference): a bond opens by what it separated
beyond its stress-free overlap, a pair apart by the growth of its gap, never by the gap itself,
and a uniform thermal strain opens nothing. For a motion given in closed form (a uniform stretch and a uniform shrink of the
radii) each pair's opening is known from its two spheres alone, and bounded by that motion.
"""

import numpy as np
import pytest

from cosim.build import build_specimen
from cosim.fields import FieldStore
from cosim.mesh import build_mesh
from cosim.scene import load_scene
from solvers.hydraulics import create_vpn_implicit, parse_options
from solvers.hydraulics.apertures import contact_opening, expanded_overlap, reference_overlap
from solvers.hydraulics.vpn.channels import network_channels

H0 = 5e-7
STRETCH, SHRINK = 2e-4, 1e-4  # uniform strain of the centres, relative shrink of the radii


def test_a_uniform_thermal_strain_opens_no_contact():
    """Centres and radii scaled by one s about a point (a free body heated or cooled uniformly): the
    DEM's bonds are stress-free there (mechanics.bond_reference = "expanding"), so no contact opens;
    with the reference overlap as built it would open by (1 - s) u0 (29 um on the §4 bar at -3.2%)."""
    centres0 = np.array([[0.0, 0, 0], [1.5e-3, 0, 0], [4e-3, 0, 0]])
    radii0 = np.array([1e-3, 1e-3, 1e-3])
    pairs = np.array([[0, 1], [1, 2]])
    u0 = reference_overlap(centres0, radii0, pairs)
    s = 1 - 0.032
    centres, radii = s * centres0, s * radii0
    np.testing.assert_allclose(contact_opening(centres, radii, pairs, expanded_overlap(u0, radii, radii0, pairs)),
                               0.0, atol=1e-18)  # round-off of mm coordinates
    np.testing.assert_allclose(contact_opening(centres, radii, pairs, u0), [(1 - s) * 0.5e-3, 0.0], rtol=1e-9)


def test_a_pair_apart_opens_by_the_growth_of_its_gap_only():
    centres0 = np.array([[0.0, 0, 0], [1.5e-3, 0, 0], [4e-3, 0, 0]])
    radii = np.array([1e-3, 1e-3, 1e-3])
    pairs = np.array([[0, 1], [1, 2]])  # a bond overlapping by 0.5 mm; a pair 0.5 mm apart
    u0 = reference_overlap(centres0, radii, pairs)
    np.testing.assert_allclose(u0, [0.5e-3, -0.5e-3], rtol=1e-12)  # r_a + r_b - |x_b - x_a|
    np.testing.assert_array_equal(contact_opening(centres0, radii, pairs, u0), [0.0, 0.0])  # at rest: closed
    moved = centres0.copy()
    moved[2, 0] += 2e-4  # the pair apart separates by 0.2 mm more
    np.testing.assert_allclose(contact_opening(moved, radii, pairs, u0), [0.0, 2e-4], rtol=1e-9)
    moved[1:, 0] += 1e-4  # the bond opens by 0.1 mm (the pair apart moves rigidly)
    np.testing.assert_allclose(contact_opening(moved, radii, pairs, u0), [1e-4, 2e-4], rtol=1e-9)


@pytest.fixture(scope="module")
def bar():
    """The §4 bar (its contact sheets join spheres up to 0.6 mm apart at resolution 12) at rest
    and remeshed after a uniform stretch and shrink."""
    scene = load_scene("scenarios/thermal_contraction_bar.toml")
    spec = build_specimen(scene)
    mesh0 = build_mesh(spec, scene.mesh.resolution, seed=scene.specimen.seed)
    centre = spec.box.mean(axis=0)
    x1 = centre + (1.0 + STRETCH) * (spec.positions - centre)
    r1 = (1.0 - SHRINK) * spec.radii
    mesh1 = build_mesh(spec, scene.mesh.resolution, positions=x1, radii=r1, seed=1, epoch=1)
    return spec, mesh0, mesh1


def _gap(centres, radii, pairs):
    return np.linalg.norm(centres[pairs[:, 1]] - centres[pairs[:, 0]], axis=1) - radii[pairs[:, 0]] - radii[pairs[:, 1]]


def test_at_rest_every_contact_channel_has_the_residual_aperture(bar):
    spec, mesh0, _ = bar
    pairs = mesh0.contact_channel_pair
    apart = _gap(spec.positions, spec.radii, pairs) > 1e-4
    assert apart.sum() > 10  # the sheets do join spheres that do not touch (else this checks nothing)
    ch = network_channels(mesh0, parse_options({}), (spec.positions, spec.radii))
    _, h = ch.split(ch.aperture)
    # exact up to round-off of the overlap (1e-18 m on mm coordinates)
    np.testing.assert_allclose(h, H0, rtol=0, atol=1e-15)


def test_a_remesh_keeps_each_opening_the_pair_s_own_separation(bar):
    spec, mesh0, mesh1 = bar
    old = {tuple(p) for p in mesh0.contact_channel_pair}
    pairs = mesh1.contact_channel_pair
    assert sum(tuple(p) not in old for p in pairs) > 10  # the new mesh has contacts the old one had not
    # the component as in a run: reference = the specimen, the network rebuilt on the new mesh
    comp = create_vpn_implicit({"phases": "liquid", "liquid": {"backend": "linear", "fluid": "water"}})
    comp._reference = (spec.positions, spec.radii)
    comp.initialize(mesh0, FieldStore())
    comp._bind(mesh1)
    _, h = comp.channels.split(comp._h)
    # each pair's opening from its two spheres: w = u0 s - u = |xb - xa| - s |xb0 - xa0| with the
    # pair's thermal strain s = (ra + rb) / (ra0 + rb0) (uniform here: 1 - SHRINK)
    x1, r1 = mesh1.sphere_centres, mesh1.sphere_radii
    d0 = np.linalg.norm(spec.positions[pairs[:, 1]] - spec.positions[pairs[:, 0]], axis=1)
    d1 = np.linalg.norm(x1[pairs[:, 1]] - x1[pairs[:, 0]], axis=1)
    strain = (r1[pairs[:, 0]] + r1[pairs[:, 1]]) / (spec.radii[pairs[:, 0]] + spec.radii[pairs[:, 1]])
    np.testing.assert_allclose(h, H0 + np.maximum(0.0, d1 - strain * d0), rtol=1e-9, atol=1e-15)  # round-off of the gaps
    # the motion gives every opening in closed form: (1 + STRETCH) d0 - (1 - SHRINK) d0
    np.testing.assert_allclose(h - H0, (STRETCH + SHRINK) * d0, rtol=1e-6, atol=1e-15)  # round-off of h - h0 (1e-9 m of 1e-7)
    assert h.max() < 5e-6  # every aperture within 10 h0 here (the old whole-gap opening gave 0.6 mm)


def test_the_one_pass_contact_aperture_is_the_composed_functions_bit_identically():
    # expanded_contact_aperture (the network's per-move path) against contact_aperture(h0, contact_opening(...,
    # expanded_overlap(...))) it replaces, to the last bit: pairs overlapping, touching and apart, radii expanded
    from solvers.hydraulics.apertures import (contact_aperture, contact_opening, expanded_contact_aperture,
                                              expanded_overlap, reference_overlap)

    rng = np.random.default_rng(3)
    n = 60
    r0 = rng.uniform(0.5e-3, 0.8e-3, n)
    x0 = rng.uniform(0.0, 5e-3, (n, 3))
    pairs = rng.integers(0, n, (400, 2))
    pairs = pairs[pairs[:, 0] != pairs[:, 1]]
    u0 = reference_overlap(x0, r0, pairs)
    radii = r0 * (1.0 + rng.uniform(-1e-3, 1e-3, n))
    x = x0 + rng.normal(0.0, 2e-5, (n, 3))
    expected = contact_aperture(5e-7, contact_opening(x, radii, pairs, expanded_overlap(u0, radii, r0, pairs)))
    assert np.count_nonzero(expected > 5e-7) > 10  # some contacts opened: the opening is exercised
    np.testing.assert_array_equal(expanded_contact_aperture(5e-7, x, radii, r0, pairs, u0), expected)


def test_the_one_pass_contact_aperture_in_rows_of_one_pair_is_the_composed_functions_bit_identically():
    # the network's channels come in rows of one sphere pair (a contact sheet's channels): a channel whose
    # pair and reference overlap are its predecessor's takes that aperture; expected: contact_aperture(h0,
    # contact_opening(..., expanded_overlap(...))) channel by channel, to the last bit. The rows include a
    # pair repeated with another reference overlap (it must be evaluated, not copied) and a pair that
    # comes back after another one (a new row)
    from solvers.hydraulics.apertures import contact_aperture, expanded_contact_aperture

    rng = np.random.default_rng(5)
    n = 40
    r0 = rng.uniform(0.5e-3, 0.8e-3, n)
    x0 = rng.uniform(0.0, 4e-3, (n, 3))
    pairs = rng.integers(0, n, (60, 2))
    pairs = pairs[pairs[:, 0] != pairs[:, 1]]
    counts = rng.integers(1, 12, len(pairs))
    counts[0] = 10  # the first pair's row holds channels 0-9
    rows = np.repeat(pairs, counts, axis=0)
    rows = np.concatenate([rows, rows[:5], rows[:3]])  # a row of pair 0 again after others
    u0 = reference_overlap(x0, r0, rows)
    u0[7:10] = u0[6] * (1.0 + 1e-3)  # the same pair as channel 6, another overlap
    u0[-3:] = u0[-3:] - 2e-6  # the repeated row of pair 0 at another overlap: not its first row's aperture
    radii = r0 * (1.0 + rng.uniform(-1e-3, 1e-3, n))
    x = x0 + rng.normal(0.0, 2e-5, (n, 3))
    expected = contact_aperture(5e-7, contact_opening(x, radii, rows, expanded_overlap(u0, radii, r0, rows)))
    assert np.count_nonzero(expected > 5e-7) > 10  # some contacts opened: the opening is exercised
    assert expected[7] != expected[6] and expected[-1] != expected[2]  # the moved overlaps give other apertures
    np.testing.assert_array_equal(expanded_contact_aperture(5e-7, x, radii, r0, rows, u0), expected)
    out = np.full(len(rows) + 3, -1.0)  # written in place into a part of a longer array (the network's channels)
    assert expanded_contact_aperture(5e-7, x, radii, r0, rows, u0, out[3:]) is not None
    np.testing.assert_array_equal(out[3:], expected)
    assert np.all(out[:3] == -1.0)  # nothing written before the part
