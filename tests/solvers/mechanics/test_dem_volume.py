"""The volume the DEM divides its Love-Weber stress by (solvers/mechanics/dem/gauge_volume.py).

V = V_box prod_a g_a / g_a0, g_a the distance between the mean centres of the spheres that reach the
two faces normal to axis a as built. Expected values come from that formula worked by hand for the
motion applied: a homogeneous stretch multiplies every g_a by its stretch, one sphere of n in a layer
moved by d moves g_a by d / n, plates moved by +-d move g_z by 2 d. On the earlier volume (the box
stretched by the change of the centres' extent) the first two fail: the extent adds (s - 1) ptp to
an edge, and follows the one outermost sphere (the §4 dynamic bar's loose sphere: +20%).
"""

import numpy as np
import pytest

from cosim.specimen import bar_specimen
from solvers.mechanics.dem import DemMechanics
from solvers.mechanics.dem.gauge_volume import face_layers, gauge_volume, layer_gaps

WIDTH, HEIGHT = 5e-3, 10e-3  # [m] the tension bar of tests/solvers/mechanics/test_dem_bar.py
EXACT = 1e-12  # the formulas are a few products and means of the same numbers: round-off only (abs=0: V ~ 2.5e-7 m^3)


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


def test_the_volume_as_built_is_the_box(dem):
    assert dem.volume() == pytest.approx(box_volume(dem), rel=EXACT, abs=0)


def test_a_homogeneous_stretch_scales_the_volume_by_the_product_of_the_stretches(moved):
    dem = moved
    stretch, shift = np.array([1.002, 0.999, 1.0025]), np.array([1e-4, -2e-4, 3e-5])
    centre = dem._x.mean(axis=0)
    dem._x[:] = centre + (dem._x - centre) * stretch + shift
    assert dem.volume() == pytest.approx(box_volume(dem) * np.prod(stretch), rel=EXACT, abs=0)


def test_one_surface_sphere_moved_by_its_radius_moves_the_volume_by_one_over_its_layer(moved):
    """A sphere that reaches the x = 0 face and no other, moved out of the bar by its radius (a loose sphere
    rolling out of the surface): g_x grows by r / n, n the spheres of that layer; the other gauges do not move."""
    dem = moved
    layers = face_layers(dem._x, dem._r0, dem._box)
    (low_x, _), others = layers[0], np.concatenate([np.concatenate(layers[1]), np.concatenate(layers[2]), layers[0][1]])
    only_x = np.setdiff1d(low_x, others)
    k = int(only_x[np.argmin(dem._x[only_x, 0])])  # the outermost: it sets the centres' extent
    before, gap = dem.volume(), layer_gaps(dem._x, layers)[0]
    dem._x[k, 0] -= dem._r0[k]
    expected = before * (gap + dem._r0[k] / len(low_x)) / gap
    assert dem.volume() == pytest.approx(expected, rel=EXACT, abs=0)
    # the extent grows the x edge by r (0.4-0.6 mm of 5 mm: ~10%); the layer mean by r / n, n = 25 here: < 1/10 of it
    assert dem.volume() / before - 1 < 0.1 * dem._r0[k] / WIDTH


def test_a_sphere_in_no_face_layer_does_not_move_the_volume(moved):
    dem = moved
    inner = np.setdiff1d(np.arange(len(dem._r0)), np.concatenate([np.concatenate(p) for p in dem._face_layers]))
    before = dem.volume()
    dem._x[inner[0]] += 5 * dem._r0[inner[0]]
    assert dem.volume() == before


def test_the_gauge_follows_the_plates(moved):
    """The velocity-driven end layers (the spheres within the largest radius of a face) hold the spheres that
    reach it: plates moved apart by 2 d stretch g_z by 2 d, whatever the spheres between them do."""
    dem = moved
    d = 2e-5
    dem._x[dem.groups["zmin"], 2] -= d
    dem._x[dem.groups["zmax"], 2] += d
    gaps0 = layer_gaps(dem._x0, dem._face_layers)
    assert dem.volume() == pytest.approx(box_volume(dem) * (gaps0[2] + 2 * d) / gaps0[2], rel=EXACT, abs=0)


def test_an_axis_without_a_gauge_keeps_its_edge():
    """One sphere reaches both faces of every axis (its layers coincide, g_0 = 0): the box as built."""
    box = np.array([[0.0, 0.0, 0.0], [1.0, 2.0, 3.0]])
    layers = face_layers(np.array([[0.5, 1.0, 1.5]]), np.array([2.0]), box)
    gaps0 = layer_gaps(np.array([[0.5, 1.0, 1.5]]), layers)
    assert np.all(gaps0 == 0)
    assert gauge_volume(box, layer_gaps(np.array([[0.7, 1.0, 1.5]]), layers), gaps0) == 6.0
    assert gauge_volume(box, np.zeros(3), gaps0) == 6.0  # an empty layer's gap (layer_gaps gives 0)
