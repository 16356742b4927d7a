"""union_volume_quasi_random against exact volumes (sphere volume, a lens, a sphere cut by a box face)."""

import numpy as np

from cosim.sphere_volumes import lens_volume, sphere_volume, union_volume_quasi_random

BOX = np.array([[0.0, 0.0, 0.0], [0.01, 0.01, 0.01]])
#: a scrambled Sobol estimate with 2^17 points: relative error ~1e-3 for a volume of a few % of the box
RTOL = 5e-3


def test_overlapping_pair_is_two_spheres_minus_their_lens():
    x = np.array([[0.004, 0.005, 0.005], [0.006, 0.005, 0.005]])
    r = np.array([0.0015, 0.0012])
    exact = float(sphere_volume(r).sum() - lens_volume(r[0], r[1], 0.002))  # inclusion-exclusion, exact for two
    assert abs(union_volume_quasi_random(x, r, BOX) - exact) <= RTOL * exact


def test_sphere_cut_by_the_box_counts_its_inside_half():
    x = np.array([[0.0, 0.005, 0.005]])  # centre on the face x = 0: half of it inside
    r = np.array([0.002])
    exact = 0.5 * float(sphere_volume(r)[0])
    assert abs(union_volume_quasi_random(x, r, BOX) - exact) <= RTOL * exact


def test_repeated_calls_and_no_spheres():
    x = np.array([[0.005, 0.005, 0.005]])
    r = np.array([0.002])
    first = union_volume_quasi_random(x, r, BOX, 2**12)
    assert union_volume_quasi_random(x, r, BOX, 2**12) == first  # the same points each call (deterministic)
    assert union_volume_quasi_random(np.zeros((0, 3)), np.zeros(0), BOX) == 0.0
