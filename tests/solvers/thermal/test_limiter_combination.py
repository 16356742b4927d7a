"""The fused monotone combination (:func:`solvers.thermal.limiter_kernels.limited_combination`) against the
straightforward form it replaces in :meth:`CorrectionLimiter.combine`: the faces and increments formed as
arrays (:func:`face_increments`, itself pinned to numpy's ``tocoo``/``bincount`` forms in
test_advected_limiter_fallback.py), then Zalesak's passes as whole-array numpy formulas
(:func:`iterative_zalesak_arrays`). Every result bit for bit: the same products, sums in the same order."""

import numpy as np
import pytest
import scipy.sparse as sp

from solvers.thermal.limited_correction import iterative_zalesak_arrays
from solvers.thermal.limiter_kernels import face_increments, iterative_zalesak, limited_combination


def random_case(seed, advection=True, n=60, n_interior=150, n_held=12):
    rng = np.random.default_rng(seed)
    faces_a = rng.integers(0, n, n_interior + n_held)
    faces_b = np.concatenate([rng.integers(0, n, n_interior), np.full(n_held, -1)])
    conduction = rng.normal(size=n_interior + n_held)
    conduction[:10] = 0.0  # zero conduction fluxes: faces without increments
    if advection:
        a = sp.random(n, n, density=0.1, random_state=rng, format="csr")
        a.data[:8] = 0.0  # stored zeros (a channel's other direction): pair faces without increments
        a = (a + sp.diags(rng.uniform(1, 2, n))).tocsr()
        a.data[a.indices == 3] = 0.0  # column 3 sums to zero: no one-sided face there
        rows = (a.indptr, a.indices, a.data)
        v = rng.normal(size=n)
    else:
        rows = (np.zeros(1, dtype=np.int64), np.zeros(0, dtype=np.int64), np.zeros(0))
        v = np.zeros(n)
    factor = rng.uniform(0.5, 2.0, n)
    x = rng.uniform(290, 330, n)
    lower, upper = x - rng.uniform(0, 0.5, n), x + rng.uniform(0, 0.5, n)
    return faces_a, faces_b, conduction, n_interior, rows, v, factor, x, lower, upper


def reference(faces_a, faces_b, conduction, n_interior, rows, v, factor, x, lower, upper, passes):
    cells_a, cells_b, flux, d_a, d_b = face_increments(faces_a, faces_b, conduction, *rows, v, factor)
    x_new, taken, run = iterative_zalesak_arrays(cells_a, cells_b, d_a, d_b, x, lower, upper, passes)
    nc = len(faces_a)
    held = np.r_[n_interior:nc, nc + np.flatnonzero(cells_b[nc:] < 0)]  # the one-sided faces, in order
    return x_new, run, taken.min(), np.count_nonzero(taken < 1.0 - 1e-12), taken[held], flux[held], (d_a, d_b, cells_b)


@pytest.mark.parametrize("seed,advection", [(0, True), (1, True), (2, True), (3, False)])
def test_the_fused_combination_equals_faces_then_passes_bit_for_bit(seed, advection):
    case = random_case(seed, advection)
    faces_a, faces_b, conduction, n_interior, rows, v, factor, x, lower, upper = case
    ref = reference(*case, 20)
    work = (np.full((len(x), 8), np.nan), np.full(len(x), np.nan))  # the work arrays' values are not read
    got = limited_combination(faces_a, faces_b, conduction, n_interior, *rows, v, factor, x, lower, upper, 20, *work)
    names = ("x", "passes", "weights_min", "limited faces", "boundary weights", "boundary fluxes")
    for name, value, expected in zip(names, got, ref):
        assert np.array_equal(value, expected), name
    x_new, run, weights_min, limited, taken_b, flux_b = got
    d_a, d_b, cells_b = ref[6]
    zero = (d_a == 0.0) & ((cells_b < 0) | (d_b == 0.0))
    assert run > 1 and 0 < weights_min < 1  # the passes after the first ran, over a case that limits
    assert np.count_nonzero(zero) >= 10  # faces without increments occur (and take the others' steps)
    assert len(flux_b) == 12 + (np.count_nonzero(cells_b[len(faces_a):] < 0) if advection else 0)
    assert np.array_equal(got[0], limited_combination(faces_a, faces_b, conduction, n_interior, *rows, v, factor,
                                                      x, lower, upper, 20, *work)[0])  # the kept work arrays reused


@pytest.mark.parametrize("passes", [1, 2, 3])
def test_the_fused_combination_stops_after_as_many_passes(passes):
    case = random_case(5)
    faces_a, faces_b, conduction, n_interior, rows, v, factor, x, lower, upper = case
    ref = reference(*case, passes)
    got = limited_combination(faces_a, faces_b, conduction, n_interior, *rows, v, factor, x, lower, upper, passes,
                              np.zeros((len(x), 8)), np.zeros(len(x)))
    assert got[1] == passes  # each pass limits some face here: the cap is what stops
    for value, expected in zip(got, ref):
        assert np.array_equal(value, expected)


def test_the_compiled_passes_equal_the_array_formulas_with_zero_faces():
    # iterative_zalesak's lists of the faces with something left, zero faces among them, against the
    # whole-array formulas of every pass over every face
    for seed in (11, 12, 13):
        faces_a, faces_b, conduction, n_interior, rows, v, factor, x, lower, upper = random_case(seed)
        cells_a, cells_b, flux, d_a, d_b = face_increments(faces_a, faces_b, conduction, *rows, v, factor)
        x_ref, taken_ref, run_ref = iterative_zalesak_arrays(cells_a, cells_b, d_a, d_b, x, lower, upper, 20)
        x_new, taken, run = iterative_zalesak(cells_a, cells_b, d_a, d_b, x, lower, upper, 20)
        assert np.array_equal(x_new, x_ref) and np.array_equal(taken, taken_ref) and run == run_ref > 1
        zero = (d_a == 0.0) & ((cells_b < 0) | (d_b == 0.0))
        assert np.count_nonzero(taken[zero] < 1.0) > 0  # zero faces limited: their weights are pinned too


def test_the_bounds_of_both_fields_are_each_fields_bounds_combined():
    # the reference: vertex_bounds of each field, the held values put in with numpy's minimum.at and
    # maximum.at, then the elementwise min and max (what CorrectionLimiter.combine did); min and max exact
    from solvers.thermal.limiter_kernels import vertex_bounds, vertex_bounds_of_both

    rng = np.random.default_rng(9)
    cells = rng.integers(0, 70, (200, 4))
    x, y = rng.uniform(290, 330, 200), rng.uniform(290, 330, 200)
    held_cells, held = rng.integers(0, 200, 15), rng.uniform(280, 340, 15)
    expected = []
    for field in (x, y):
        lower, upper = vertex_bounds(cells, field, 70)
        np.minimum.at(lower, held_cells, held)
        np.maximum.at(upper, held_cells, held)
        expected.append((lower, upper))
    lower, upper = vertex_bounds_of_both(cells, x, y, 70, held_cells, held)
    assert np.array_equal(lower, np.minimum(expected[0][0], expected[1][0]))
    assert np.array_equal(upper, np.maximum(expected[0][1], expected[1][1]))
    assert np.count_nonzero(lower < np.minimum(*[vertex_bounds(cells, f, 70)[0] for f in (x, y)])) > 0  # held values count
