"""The repair of :func:`solvers.thermal.repair_kernels.repair_bounds` stops when a round moved nothing:
its result is that of applying single rounds one after another (each round depends only on the
current values), bit for bit, on a case that needs several productive rounds."""

import numpy as np

from solvers.thermal.repair_kernels import repair_bounds


def _chain_case(n=400, seed=3):
    """A ring of cells with neighbours at distance 1 and 2 and random bounds; a tenth of the cells
    pushed above or below them."""
    rng = np.random.default_rng(seed)
    idx = np.arange(n)
    cells_a = np.concatenate([idx, idx, idx[:5]]).astype(np.int64)
    cells_b = np.concatenate([(idx + 1) % n, (idx + 2) % n, np.full(5, -1)]).astype(np.int64)  # 5 boundary faces
    lower = rng.uniform(0.0, 0.4, n)
    upper = lower + rng.uniform(0.2, 1.0, n)
    x = lower + rng.uniform(0.0, 1.0, n) * (upper - lower)
    bad = rng.choice(n, n // 10, replace=False)
    x[bad] += np.where(rng.random(len(bad)) < 0.5, 1.0, -1.0) * rng.uniform(0.5, 3.0, len(bad))
    return x, rng.uniform(0.5, 2.0, n), lower, upper, cells_a, cells_b


def test_rounds_until_none_moves_equal_single_rounds_in_turn():
    x, w, lower, upper, a, b = _chain_case()
    one, _ = repair_bounds(x, w, lower, upper, a, b, 1)
    two, _ = repair_bounds(one, w, lower, upper, a, b, 1)
    assert not np.array_equal(one, two)  # the case needs a second productive round
    full, transfers = repair_bounds(x, w, lower, upper, a, b, 20)
    step = x
    for _ in range(20):
        step, _ = repair_bounds(step, w, lower, upper, a, b, 1)
    assert np.array_equal(full, step)
    assert transfers > 0
    # the energy (sum of w x) is moved, not made: round-off of ~1e3 transfers of O(1) values
    assert abs(float(w @ full) - float(w @ x)) < 1e-11 * float(np.abs(w * x).sum())


def _fails(x, w, lower, upper, a, b, slack):
    out, _ = repair_bounds(x, w, lower, upper, a, b, 20)
    return not np.all((out <= upper + slack) & (out >= lower - slack))


def test_a_certain_failure_is_one():
    """:func:`repair_must_fail` (the repair skipped, flux-corrected transport taken) never says so when
    the repair would succeed: 300 random rings (the repair run to compare; 55 fail, 36 of them
    predicted); and it sees the failure of the coupled benchmark's kind, a cell at the field's maximum
    overshooting by more than the slack with every neighbour at the maximum too."""
    from solvers.thermal.repair_kernels import repair_must_fail

    predicted = failed = 0
    for seed in range(300):
        x, w, lower, upper, a, b = _chain_case(n=60, seed=seed)
        inside = np.clip(x, lower, upper)
        x = inside + (x - inside) * np.random.default_rng(seed).uniform(0.0, 0.3)  # some repairable, some not
        slack = 1e-12 * float(np.abs(upper).max())
        margin = 8.0 * 20 * float(np.spacing(max(np.abs(x).max(), np.abs(upper).max())))
        fails = _fails(x, w, lower, upper, a, b, slack)
        must = repair_must_fail(x, w, lower, upper, a, b, slack, margin)
        assert fails or not must, seed  # a predicted failure is a failure
        predicted += must
        failed += fails
    assert 20 <= predicted <= failed < 300  # not vacuous: both outcomes occur, and most failures are predicted
    # the benchmark's case: all at 323.16 K (bounds included), one cell 5e-10 K above (slack 3.2e-10 K)
    n = 50
    idx = np.arange(n)
    a, b = idx.astype(np.int64), ((idx + 1) % n).astype(np.int64)
    x = np.full(n, 323.16)
    lower, upper = x - 0.01, x.copy()
    x[7] += 5e-10
    slack, margin = 1e-12 * 323.16, 8.0 * 20 * float(np.spacing(323.16))
    w = np.ones(n)
    assert _fails(x, w, lower, upper, a, b, slack) and repair_must_fail(x, w, lower, upper, a, b, slack, margin)
    upper[8] += 1e-9  # one neighbour with the room: repaired, and not predicted to fail
    assert not _fails(x, w, lower, upper, a, b, slack) and not repair_must_fail(x, w, lower, upper, a, b, slack, margin)


def _graph_case(n=300, seed=0):
    """Random faces (about four per cell, some repeated, some one-sided) and a fifth of the cells out of
    their bounds by up to three times their range: several productive rounds, neighbours shared by violators."""
    rng = np.random.default_rng(seed)
    a = rng.integers(0, n, 2 * n)
    b = rng.integers(0, n, 2 * n)
    b[rng.random(2 * n) < 0.05] = -1
    keep = a != b
    lower = rng.uniform(0.0, 1.0, n)
    upper = lower + rng.uniform(0.1, 1.0, n)
    x = lower + rng.uniform(0.0, 1.0, n) * (upper - lower)
    bad = rng.choice(n, n // 5, replace=False)
    x[bad] += np.where(rng.random(len(bad)) < 0.5, 1.0, -1.0) * rng.uniform(0.1, 3.0, len(bad)) * (upper - lower)[bad]
    return x, rng.uniform(0.5, 2.0, n), lower, upper, a[keep].astype(np.int64), b[keep].astype(np.int64)


def test_later_rounds_over_the_violators_faces_equal_full_rounds():
    """The rounds after the first run over the violators and the cells the last round moved, and the
    violators' faces only: bit for bit the rounds over every cell and face (a single round, which is
    always a full one, applied in turn), on 40 random graphs and rings that need several rounds."""
    rounds_needed = []
    for seed in range(40):
        x, w, lower, upper, a, b = (_graph_case if seed % 2 else _chain_case)(seed=seed)
        full, transfers = repair_bounds(x, w, lower, upper, a, b, 20)
        step, count = x, 0
        for _ in range(20):
            nxt, _ = repair_bounds(step, w, lower, upper, a, b, 1)
            count += not np.array_equal(nxt, step)
            step = nxt
        np.testing.assert_array_equal(full, step)
        rounds_needed.append(count)
    assert min(rounds_needed) >= 2 and max(rounds_needed) >= 4, rounds_needed  # later rounds are exercised
