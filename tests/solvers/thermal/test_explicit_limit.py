"""The explicit heat step at a DEM step (solvers.thermal.time_scheme, solvers.thermal.stability_kernels):
Gershgorin's limit in compiled passes against scipy's form, the limit after a move of the mesh without a
build against the built one, and the coupler's sub-cycled explicit steps, which reuse the first one's
operators, against sub-steps that each build their system afresh."""

import numpy as np
import pytest
import scipy.sparse as sp

from cosim.build import build_coupler, build_run
from solvers.thermal.stability_kernels import absolute_row_sums, gershgorin_limit
from solvers.thermal.time_scheme import gershgorin_explicit_limit
from tests.couplers.yade_like_scene import yade_like_scene

#: the YADE-like coupled step of benchmarks/bench_coupled.py (one DEM step per macro step, flow and heat at
#: every step) on a small packing: a pressure drop over z, the zmin face held at 293.16 K
EDGE = 6e-3  # [m]: ~140 spheres


def _scene(thermal):
    return yade_like_scene(EDGE, thermal)


def _coupled(thermal):
    """(coupler, thermal component) of the small YADE-like scene, its macro step one DEM step."""
    run = build_run(_scene(thermal))
    coupler = build_coupler(_scene(thermal), run)
    comps = {c.name: c for c in run.components}
    coupler.initialize()
    coupler.dt = coupler.safety * comps["mechanics"].max_dt() * (1.0 - 1e-9)
    return coupler, comps["thermal"]


FLUXES = {"two-point": {"scheme": "explicit", "nonorthogonal_correction": False},
          "corrected, monotone": {"scheme": "explicit"}}


def test_compiled_row_sums_are_scipys_on_long_rows():
    """Rows of 1 to 300 entries (numpy's pairwise sum: sequential below 8 values after the first, eight
    accumulators up to 128, halves above) with exact zeros, stored (counted) or skipped (the pattern's
    values of a matrix that drops them). Expected: scipy's abs(K).sum(axis=1), bit for bit."""
    rng = np.random.default_rng(7)
    lengths = np.repeat(np.concatenate([np.arange(0, 40), [63, 64, 65, 127, 128, 129, 130, 200, 257, 300]]), 20)
    rows = np.repeat(np.arange(len(lengths)), lengths)
    values = rng.uniform(0.5, 2.0, len(rows)) * rng.choice([-1.0, 1.0], len(rows))  # one scale: every bit counts
    values[rng.random(len(rows)) < 0.2] = 0.0
    stored = sp.csr_matrix((values, (rows, rng.permutation(len(rows)))), shape=(len(lengths), len(rows)))
    assert np.array_equal(absolute_row_sums(stored.indptr, stored.data), np.asarray(abs(stored).sum(axis=1)).ravel())
    dropped = stored.copy()
    dropped.eliminate_zeros()
    assert np.array_equal(absolute_row_sums(stored.indptr, stored.data, skip_zeros=True),
                          np.asarray(abs(dropped).sum(axis=1)).ravel())


@pytest.mark.parametrize("flux", FLUXES)
def test_the_compiled_limit_is_scipys_gershgorin_on_the_coupled_operator(flux):
    """After a sub-cycled macro step the scheme holds the conservative operator K - diag(d) in a kept
    pattern (its exact zeros where a channel's other direction would be) and the limiter's two-point one.
    Expected: gershgorin_explicit_limit (scipy's abs, sum, min) of the matrices they make, bit for bit,
    with the inflow and without it (the system's K and the limiter's low_order_matrix)."""
    coupler, thermal = _coupled(FLUXES[flux])
    for _ in range(3):
        coupler.advance()
    scheme = thermal._scheme
    assert scheme.inflow is not None and coupler.records[-1].substeps["thermal"] > 1  # sub-cycled, conservative
    capacity = scheme.capacity
    expected = gershgorin_explicit_limit(capacity, scheme.k_mat)
    if scheme.limiter is not None:
        expected = min(expected, gershgorin_explicit_limit(capacity, scheme._low[0]))
    assert scheme.explicit_limit() == expected
    pattern, values = scheme._pattern(scheme._current["high"]), scheme._values["high"]
    assert gershgorin_limit(capacity, absolute_row_sums(pattern.indptr, values, True)) \
        == gershgorin_explicit_limit(capacity, pattern.matrix(values))
    without = gershgorin_explicit_limit(capacity, scheme._base_k)
    if scheme.limiter is not None:
        without = min(without, gershgorin_explicit_limit(capacity, scheme._base_limiter.low_order_matrix()[0]))
    assert scheme.explicit_limit(inflow=False) == without
    # the bound the step's check takes first is below the limit with the inflow
    assert scheme.allows(0.999 * expected) and not scheme.allows(1.001 * expected)


@pytest.mark.parametrize("flux, tolerance", [(f, 1e-2) for f in FLUXES] + [("two-point", 0.0)])
def test_max_dt_after_a_move_is_the_built_systems_limit(flux, tolerance):
    """max_dt before the receive that follows the DEM's move takes the kept operators' row sums at the
    moved capacities, without a build, while the conduction operator is kept through the move
    (thermal.geometry_tolerance; 0: rebuilt at every move, so a build). Expected: the limit of the system
    built at that moment (as the step before this change built it), bit for bit, at every macro step."""
    coupler, thermal = _coupled({**FLUXES[flux], "geometry_tolerance": tolerance})
    inner = thermal.max_dt
    seen = []

    def checked():
        value = inner()
        kept = thermal._dirty  # no build: the step builds after its receive
        thermal._refresh()  # the build the limit stands for
        seen.append((kept, value, thermal.options.safety * thermal._scheme.explicit_limit()))
        return value

    thermal.max_dt = checked
    for _ in range(4):
        coupler.advance()
    assert [kept for kept, _, _ in seen[1:]] == [tolerance > 0] * (len(seen) - 1)  # after the first: kept or built
    assert all(value == built for _, value, built in seen)


@pytest.mark.parametrize("flux", FLUXES)
def test_sub_cycled_explicit_steps_equal_steps_that_each_build_their_system(flux):
    """The coupler's sub-steps 2..n reuse the first one's operators, products, row sums, limits and
    inflow. Expected: the temperatures of the same run whose every sub-step builds its system afresh (a
    new assembly: no kept products, row sums or limits), bit for bit; and every forward-Euler step
    :math:`x = (C^n u + \\Delta t (s - K' u)) / C^{n+1}` with K' the matrix the scheme's current values make
    (``k_mat``: exact zeros dropped, as scipy's sums), the low-order step's product with ``_low``'s, bit for bit."""
    runs = []
    for fresh in (False, True):
        coupler, thermal = _coupled(FLUXES[flux])
        inner, scheme = thermal.step, thermal._scheme
        high_step, checked = scheme._high_order_step, []

        def high(u, dt, c0, guess=None, scheme=scheme, high_step=high_step, checked=checked):
            x, states = high_step(u, dt, c0, guess)
            assert np.array_equal(x, (c0 * u + dt * (scheme.source - scheme.k_mat @ u)) / scheme.capacity)
            if scheme.limiter is not None:  # the low-order step's product: with the low-order operator of now
                assert np.array_equal(scheme._product("low") @ u, scheme._low[0] @ u)
            checked.append(dt)
            return x, states

        scheme._high_order_step = high

        def step(dt, thermal=thermal, inner=inner, fresh=fresh):
            if fresh:
                thermal._dirty = True  # built again by the step, from what it holds
            inner(dt)

        thermal.step = step
        for _ in range(4):
            coupler.advance()
        substeps = [r.substeps["thermal"] for r in coupler.records]
        assert max(substeps[1:]) > 1 and len(checked) == sum(substeps)  # sub-cycled, every step checked
        runs.append(thermal.cell_temperature())
    assert np.array_equal(runs[0], runs[1])
    assert not np.array_equal(runs[0], np.full(len(runs[0]), 323.16))  # the heat moved
