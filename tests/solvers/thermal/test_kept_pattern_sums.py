"""The step matrices filled into kept patterns (:class:`solvers.thermal.kept_pattern.KeptPattern`) against
scipy's sparse sums they replace: the same values bit for bit and the same pattern (scipy drops exact
zeros; the step matrices solved with keep them as stored entries), including rows without a stored diagonal and entries that cancel exactly."""

import numpy as np
import scipy.sparse as sp

from solvers.thermal.kept_pattern import KeptPattern
from solvers.thermal.time_scheme import TimeScheme


def _random(n, density, seed, holes=()):
    rng = np.random.default_rng(seed)
    m = sp.random(n, n, density=density, random_state=rng, format="lil") + sp.identity(n, format="lil")
    m = m.tolil()
    for i in holes:  # rows without a diagonal entry
        m[i, i] = 0.0
    m = m.tocsr()
    m.eliminate_zeros()
    m.data = rng.normal(size=len(m.data))
    return m


def _same(a, b):
    """The same values bit for bit and the same pattern once ``a``'s stored zeros are dropped (the step
    matrices keep them as entries: they are only solved with)."""
    a, b = sp.csr_matrix(a, copy=True), sp.csr_matrix(b)
    a.eliminate_zeros()
    a.sort_indices(), b.sort_indices()
    return (np.array_equal(a.indptr, b.indptr) and np.array_equal(a.indices, b.indices)
            and np.array_equal(a.data, b.data))


def test_diagonal_sums_equal_scipys_bit_for_bit():
    n = 60
    m = _random(n, 0.08, 1, holes=(3, 17))
    d = np.random.default_rng(2).normal(size=n)
    d[5] = m[5, 5]  # cancels exactly: scipy drops the entry
    k = KeptPattern(m)
    assert _same(k.matrix(k.add_diagonal(d, sign=-1.0)), (m - sp.diags(d)).tocsr())
    c = np.random.default_rng(3).uniform(1.0, 2.0, n)
    assert _same(k.matrix(k.add_diagonal(c * 7.3, scale=0.5)), (sp.diags(c * 7.3) + 0.5 * m).tocsr())
    # a sum of two kept patterns: p + (a - diag(d)), in the union's places
    a = _random(n, 0.05, 4, holes=(0, 9))
    p, q = KeptPattern(m), KeptPattern(a)
    union = p.union(q)
    values = np.zeros(len(union.indices))
    values[p.places_in(union)] = p.values
    places = q.places_in(union)
    values[places] = values[places] + q.add_diagonal(d, sign=-1.0)
    assert _same(union.matrix(values), (m + (a - sp.diags(d))).tocsr())


def test_a_wrong_diagonal_place_is_seen():
    """The check above fails on a plausible bug: the diagonal added at the wrong places."""
    n = 30
    m = _random(n, 0.1, 5)
    k = KeptPattern(m)
    k.diagonal = np.roll(k.diagonal, 1)
    d = np.arange(1.0, n + 1.0)
    assert not _same(k.matrix(k.add_diagonal(d, sign=-1.0)), (m - sp.diags(d)).tocsr())


class _Parts:
    def __init__(self, plain, s):
        self.plain = (plain, s)


class _Limiter:
    """The two members of a CorrectionLimiter that the scheme's inflow reads."""

    def __init__(self, plain, s, advection):
        self.parts, self.advection = _Parts(plain, s), advection

    def with_advection(self, advection):
        return _Limiter(self.parts.plain[0], self.parts.plain[1], advection)

    def low_order_matrix(self):
        k, s = self.parts.plain
        if self.advection is not None:
            return (k + self.advection[0]).tocsr(), s + self.advection[1]
        return k, s


def test_scheme_step_matrices_equal_scipys_sums():
    """The matrices the scheme solves with an inflow d against the formulas of the module docstring
    evaluated with scipy: C/dt + (K - diag(d)), and C/dt + (K_plain + (A - diag(d)))."""
    n = 50
    k, plain, adv = _random(n, 0.1, 6, holes=(4,)), _random(n, 0.1, 7), _random(n, 0.06, 8, holes=(1, 2))
    s, s_adv = np.ones(n), np.full(n, 2.0)
    cap = np.random.default_rng(9).uniform(1.0, 3.0, n)
    d = np.random.default_rng(10).normal(size=n)
    for advection in ((adv, s_adv), None):
        scheme = TimeScheme("implicit")
        scheme.set_system(cap, k, np.zeros(n), _Limiter(plain, s, advection))
        scheme.set_inflow(d)
        dt = 1e-3  # the scheme scales C by 1/dt (a product, as _lhs does), so the formulas below do too
        a_mat = advection[0] if advection is not None else sp.csr_matrix((n, n))
        assert _same(scheme._lhs("high", 1.0 / dt, 1.0), (sp.diags(cap * (1.0 / dt)) + (k - sp.diags(d))).tocsr())
        low = (plain + (a_mat - sp.diags(d))).tocsr()
        assert _same(scheme._lhs("low", 1.0 / dt, 1.0), (sp.diags(cap * (1.0 / dt)) + low).tocsr())
        assert _same(scheme.limiter.advection[0], (a_mat - sp.diags(d)).tocsr())
        assert np.array_equal(scheme._low[1], s + (s_adv if advection is not None else np.zeros(n)))
        scheme.set_inflow(None)  # back to the operator as given
        assert _same(scheme._lhs("high", 1.0 / dt, 1.0), (sp.diags(cap * (1.0 / dt)) + k).tocsr())
        assert _same(scheme._lhs("low", 2.0 / dt, 1.0), (sp.diags(cap * (2.0 / dt)) + scheme._base_low[0]).tocsr())


def test_patterns_taken_again_for_a_new_system_with_new_values():
    """A second system on the same patterns with other values (a kept operator whose capacities and
    values moved) reuses the kept patterns and still gives scipy's sums; a third with another pattern
    builds new ones."""
    n = 40
    k, plain, adv = _random(n, 0.1, 11), _random(n, 0.1, 12), _random(n, 0.06, 13, holes=(5,))
    scheme = TimeScheme("implicit")
    d = np.random.default_rng(14).normal(size=n)
    for factor, k_mat in ((1.0, k), (1.7, k), (1.0, _random(n, 0.2, 15))):
        cap = np.linspace(1.0, 2.0, n) * factor
        kk, pp, aa = k_mat * factor, plain * factor, adv * (2.0 - factor)
        scheme.set_system(cap, kk, np.zeros(n), _Limiter(pp, np.ones(n), (aa, np.zeros(n))))
        scheme.set_inflow(d)
        assert _same(scheme._lhs("high", 10.0, 1.0), (sp.diags(cap * 10.0) + (kk - sp.diags(d))).tocsr())
        assert _same(scheme._lhs("low", 10.0, 1.0), (sp.diags(cap * 10.0) + (pp + (aa - sp.diags(d)))).tocsr())


def test_k_given_as_a_sum_equals_scipys_sum_and_keeps_its_pattern():
    """K given as the pair (conduction, advection), as the finite-volume backend gives it: the step
    matrices equal scipy's sums of the module docstring bit for bit (values and pattern), and the
    pair's kept pattern is taken again when the advection's values put exact zeros elsewhere (a flux
    that changed direction: scipy's sum then has another pattern, which made K's places be found
    again at every step)."""
    n = 40
    k, plain, adv = _random(n, 0.1, 16), _random(n, 0.1, 17), _random(n, 0.08, 18, holes=(3,))
    cap = np.linspace(1.0, 2.0, n)
    d = np.random.default_rng(19).normal(size=n)
    scheme = TimeScheme("implicit")
    patterns = []
    for flip in (False, True):
        a = adv.copy()
        if flip:  # half the advection entries exactly zero (stored), as the fixed upwind pattern has them
            a.data[::2] = 0.0
        scheme.set_system(cap, (k, a), np.zeros(n), _Limiter(plain, np.ones(n), (a, np.zeros(n))))
        total = (k + a).tocsr()
        assert _same(scheme._lhs("high", 10.0, 1.0), (sp.diags(cap * 10.0) + total).tocsr())
        assert _same(scheme.k_mat, total)
        scheme.set_inflow(d)
        assert _same(scheme._lhs("high", 10.0, 1.0), (sp.diags(cap * 10.0) + (total - sp.diags(d))).tocsr())
        assert _same(scheme.k_mat, (total - sp.diags(d)).tocsr())
        patterns.append(scheme._pattern("k"))
    assert patterns[0] is patterns[1]


def test_sum_in_places_gives_scipys_sum_bit_for_bit():
    """A sum of two matrices in their union's pattern (the kept K = conduction + advection and the
    low-order sum): equal to scipy's sum, entries that cancel exactly included."""
    from solvers.thermal.kept_pattern import sum_in_places

    a, b = _random(60, 0.08, 11), _random(60, 0.05, 12)
    b = sp.csr_matrix(b + sp.csr_matrix((-a.data[:5], a.indices[:5], np.minimum(a.indptr, 5)), shape=a.shape))  # some cancel
    b.sum_duplicates()
    pa, pb = KeptPattern(a), KeptPattern(b)
    union = pa.union(pb)
    values = sum_in_places(len(union.indices), pa.places_in(union), pa.values, pb.places_in(union), pb.values)
    assert _same(union.matrix(values, zeros=True), a + b)
