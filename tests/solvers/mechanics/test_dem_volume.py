"""The volume the DEM divides its Love-Weber stress by (solvers/mechanics/dem/gauge_volume.py).

V = V_box prod_a (1 + e_a / g_a): g_a the distance between the median coordinates of the spheres that
reach the two faces normal to axis a as built, e_a the change of the two layers' median displacements.
Expected values come from that formula worked by hand for the motion applied: a homogeneous stretch
multiplies every gauge by its stretch, a sphere moved alone leaves its layer's median at the others'
displacement, plates moved by +-d stretch the z gauge by 2 d. On the earlier volume (the box stretched
by the change of the centres' extent) all but the first and last fail: the extent adds (s - 1) ptp to
an edge, and follows the one outermost sphere (the §4 dynamic bar's loose sphere: +16-20%).
"""

import numpy as np
import pytest

from cosim.specimen import bar_specimen
from solvers.mechanics.dem import DemMechanics
from solvers.mechanics.dem.gauge_volume import built_gaps, face_layers, gauge_elongations, gauge_volume

WIDTH, HEIGHT = 5e-3, 10e-3  # [m] the tension bar of tests/solvers/mechanics/test_dem_bar.py
EXACT = 1e-12  # the formulas are a few products and medians of the same numbers: round-off (abs=0: V ~ 2.5e-7 m^3)
STRETCH, SHIFT = np.array([1.002, 0.999, 1.0025]), np.array([1e-4, -2e-4, 3e-5])  # [-], [m]


@pytest.fixture(scope="module")
def dem():
    specimen = bar_specimen(WIDTH, HEIGHT, (0.4e-3, 0.6e-3), porosity=0.3, overlap=0.4, seed=2)
    return DemMechanics(specimen, options={"boundaries": [
        {"region": "zmin", "kind": "velocity", "velocity": [0, 0, -1.0]},
        {"region": "zmax", "kind": "velocity", "velocity": [0, 0, 1.0]}]})


@pytest.fixture
def moved(dem):
    """The component with its positions restored after the test (the tests move spheres by hand)."""
    x = dem._x.copy()
    yield dem
    dem._x[:] = x


def box_volume(dem):
    return float(np.prod(dem._box[1] - dem._box[0]))


def stretch_all(dem):
    centre = dem._x0.mean(axis=0)
    dem._x[:] = centre + (dem._x0 - centre) * STRETCH + SHIFT


def outermost_of_one_layer(dem, axis=0):
    """The sphere of the low face layer of ``axis`` with the lowest coordinate that is in no other face layer
    (it sets the centres' extent)."""
    layers = face_layers(dem._x0, dem._r0, dem._box)
    low = layers[axis][0]
    others = np.concatenate([idx for a, pair in enumerate(layers) for side, idx in enumerate(pair) if (a, side) != (axis, 0)])
    only = np.setdiff1d(low, others)
    return int(only[np.argmin(dem._x0[only, axis])])


def test_the_volume_as_built_is_the_box(dem):
    assert dem.volume() == pytest.approx(box_volume(dem), rel=EXACT, abs=0)


def test_a_homogeneous_stretch_scales_the_volume_by_the_product_of_the_stretches(moved):
    stretch_all(moved)
    assert moved.volume() == pytest.approx(box_volume(moved) * np.prod(STRETCH), rel=EXACT, abs=0)


def test_one_surface_sphere_moved_by_its_radius_does_not_move_the_volume(moved):
    """A sphere that reaches the x = 0 face and no other, moved out of the bar by its radius (a loose sphere
    rolling off the surface): its layer's median displacement stays the others' (0), the volume the box's;
    the extent would have grown the x edge by r (0.4-0.6 mm of 5 mm, ~10%)."""
    dem = moved
    k = outermost_of_one_layer(dem)
    dem._x[k, 0] -= dem._r0[k]
    assert dem.volume() == box_volume(dem)
    dem._x[k] += 5 * dem._r0[k]  # rolled across the face and inwards: still not the layer's median
    assert dem.volume() == box_volume(dem)


def test_a_loose_sphere_on_a_stretched_bar_leaves_the_stretch(moved):
    """The bar stretched homogeneously and its outermost x = 0 sphere then rolled out by a radius: it stays the
    layer's lowest displacement, the median is the stretch's, the volume is multiplied by prod s."""
    dem = moved
    stretch_all(dem)
    k = outermost_of_one_layer(dem)
    dem._x[k, 0] -= dem._r0[k]
    assert dem.volume() == pytest.approx(box_volume(dem) * np.prod(STRETCH), rel=EXACT, abs=0)


def test_the_gauge_follows_the_plates(moved):
    """The velocity-driven end layers (the spheres within the largest radius of a face) hold the spheres that
    reach it: plates moved apart by 2 d stretch the z gauge by 2 d, whatever the spheres between them do."""
    dem = moved
    d = 2e-5
    dem._x[dem.groups["zmin"], 2] -= d
    dem._x[dem.groups["zmax"], 2] += d
    dem._x[np.setdiff1d(np.arange(len(dem._r0)), np.concatenate([dem.groups["zmin"], dem.groups["zmax"]])), 2] += 3e-5
    gaps = built_gaps(dem._x0, dem._face_layers)
    assert dem.volume() == pytest.approx(box_volume(dem) * (gaps[2] + 2 * d) / gaps[2], rel=EXACT, abs=0)


def test_an_axis_without_a_gauge_keeps_its_edge():
    """One sphere reaches both faces of every axis (its layers coincide, g = 0): the box as built, and an empty
    layer likewise."""
    box = np.array([[0.0, 0.0, 0.0], [1.0, 2.0, 3.0]])
    x0 = np.array([[0.5, 1.0, 1.5]])
    layers = face_layers(x0, np.array([2.0]), box)
    gaps = built_gaps(x0, layers)
    assert np.all(gaps == 0)
    assert gauge_volume(box, gauge_elongations(x0 + 0.2, x0, layers), gaps) == 6.0
    empty = [(np.array([], int), np.array([0]))] * 3
    assert np.all(built_gaps(x0, empty) == 0) and np.all(gauge_elongations(x0 + 0.2, x0, empty) == 0)


def test_the_compiled_layer_medians_are_numpys():
    """gauge_elongations' compiled medians against np.median of ``positions - built`` over each layer (the
    numpy form it replaced, _median_differences): the same selection and the same (a + b) / 2 of an even
    count, so equal to the bit; layers of odd and even counts, one empty, one of a single sphere."""
    from solvers.mechanics.dem.gauge_volume import _median_differences, flat_layers

    rng = np.random.default_rng(11)
    x0 = rng.uniform(0.0, 1e-2, (300, 3))
    x = x0 + rng.normal(0.0, 1e-6, (300, 3))
    layers = [(rng.choice(300, 47, replace=False), rng.choice(300, 50, replace=False)),
              (rng.choice(300, 1, replace=False), rng.choice(300, 8, replace=False)),
              (np.zeros(0, np.int64), rng.choice(300, 5, replace=False))]
    expected = _median_differences(x - x0, layers)
    assert expected[2] == 0.0 and expected[0] != 0.0
    assert np.array_equal(gauge_elongations(x, x0, layers), expected)
    assert np.array_equal(gauge_elongations(x, x0, layers, flat_layers(layers)), expected)
