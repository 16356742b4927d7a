"""The extremes matrix, a bond at exactly its strength (solvers/mechanics/dem/kernels.py ``pair_forces``).

Definition: a bond **holds** when its force equals its strength exactly and breaks when the force
exceeds it, however little — the strict comparisons ``-Fn > T Rmin^2`` (tension) and
``|Fs|^2 > (C Rmin^2 + mu Fn)^2`` (shear) of YADE's cohesive law. Tested on both sides by one
unit in the last place (ulp) of the strength.

Exactness: the radii are a power of two (2^-11 m), so ``T Rmin^2`` scales T by a power of two and
carries no rounding; the strength is set from the force the kernel itself computes, so "exactly"
is exact in float64. In shear the force is 1/16 N (a power of two) and the normal force is zero.
"""

import numpy as np

from solvers.mechanics.dem.kernels import pair_forces

R = 2.0**-11  # [m] both spheres; Rmin^2 = 2^-22 exactly
YOUNG = 11.0e9  # [Pa]
HUGE = 1e30  # [Pa] a strength that never breaks


def _one_bond(gap: float, tensile_strength: float, cohesion: float, shear0=(0.0, 0.0, 0.0)):
    """One pass of pair_forces over one intact bond at rest, sphere centres 2R + gap apart along x.

    Returns (state after the pass, normal force [N], shear force [N])."""
    pi, pj = np.array([0]), np.array([1])
    state = np.zeros(1, np.int8)
    u0 = np.zeros(1)
    props = np.array([[0.2, 0.5, cohesion, tensile_strength]])  # ks/kn, tan(phi), C [Pa], T [Pa]
    shear = np.array([shear0], float)
    fn, break_time = np.zeros(1), np.full(1, np.nan)
    x = np.array([[0.0, 0.0, 0.0], [2 * R + gap, 0.0, 0.0]])
    v, w = np.zeros((2, 3)), np.zeros((2, 3))
    r, young = np.full(2, R), np.full(2, YOUNG)
    force, torque = np.zeros((2, 3)), np.zeros((2, 3))
    pair_forces(pi, pj, state, u0, props, shear, fn, break_time, x, v, w, r, young, force, torque, 1e-9, 0.0)
    return int(state[0]), float(fn[0]), shear[0].copy()


def test_tension_holds_at_exactly_its_strength_and_breaks_one_ulp_below():
    _, f, _ = _one_bond(1e-7, HUGE, HUGE)  # a bond stretched by 0.1 um: Fn < 0 (tension)
    assert f < 0
    exact = -f / R**2  # T with T Rmin^2 == -Fn exactly (division by a power of two)
    assert exact * R * R == -f
    assert _one_bond(1e-7, exact, HUGE)[0] == 0  # force == strength: holds
    assert _one_bond(1e-7, np.nextafter(exact, np.inf), HUGE)[0] == 0  # strength one ulp above: holds
    assert _one_bond(1e-7, np.nextafter(exact, 0.0), HUGE)[0] == 1  # strength one ulp below: breaks in tension


def test_shear_holds_at_exactly_its_strength_and_breaks_one_ulp_below():
    s0 = (0.0, 2.0**-4, 0.0)  # [N] a shear force along y, normal to the bond (x); at rest it is kept as is
    state, f, s = _one_bond(0.0, HUGE, HUGE, s0)
    assert state == 0 and f == 0.0 and np.array_equal(s, s0)
    exact = 2.0**-4 / R**2  # C with C Rmin^2 + mu * 0 == |Fs| exactly
    assert _one_bond(0.0, HUGE, exact, s0)[0] == 0  # |Fs| == strength: holds
    assert _one_bond(0.0, HUGE, np.nextafter(exact, np.inf), s0)[0] == 0  # one ulp stronger: holds
    assert _one_bond(0.0, HUGE, np.nextafter(exact, 0.0), s0)[0] == 2  # one ulp weaker: breaks in shear
