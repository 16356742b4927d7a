"""The compiled pore-state pass and the work per millisecond step of the implicit two-phase network
(solvers/hydraulics/vpn/implicit_two_phase_kernels.py ``pore_state_pass``,
implicit_two_phase_newton.py ``_pore_state`` / ``_starting_state``).

Expected values: the pass must give bit for bit what the array formulas of
:func:`solvers.hydraulics.vpn.implicit_two_phase_algebra.pore_masses` and the ``np.where`` /
``np.nan_to_num`` clean-up it replaced give (m_q = alpha V rho_q, m_p = (1 - alpha) V rho_p, their
slopes; absent phases 0, non-finite slopes 0); and a step started from the predictor evaluates the
pores' state twice (the predicted start and the new iterate, one Newton iteration at 1e-3 s), not
also the unpredicted start it does not use. The network: an all-fluid closed 1,296-pore box
(6^3 Kuhn-split 1 mm cubes), 80% water, 20% air (PR + Péneloux water, PR air) at 0.1 MPa, its
ends cooled as in benchmarks/bench_vpn_two_phase.py but 40 K per second, so the pores push fluid
along the channels from the first step.
"""

import numpy as np

from cosim.fields import FieldStore
from cosim.mesh import SharedMesh
from solvers.hydraulics import create_vpn_implicit
from solvers.hydraulics.vpn.implicit_two_phase_algebra import pore_masses
from solvers.hydraulics.vpn.implicit_two_phase_kernels import pore_state_pass

T0 = 323.16


def _array_state(V, a, rq, rp, c2q, c2p):
    """The array formulas the compiled pass replaced (the base code of ``_pore_state``)."""
    c2 = np.stack([c2q, c2p])
    m, dm = pore_masses(V, a, rq, rp, c2[0], c2[1])
    rho = np.stack([np.where(a > 0.0, rq, 0.0), np.where(a < 1.0, rp, 0.0)])
    ok = ((a == 0.0) | (np.isfinite(rq) & (rq > 0.0))) & ((a == 1.0) | (np.isfinite(rp) & (rp > 0.0)))
    return int((~ok).sum()), rho, np.where(np.isfinite(c2), c2, np.inf), m, np.nan_to_num(dm, nan=0.0, posinf=0.0,
                                                                                          neginf=0.0)


def test_pore_state_pass_is_the_array_formulas_bit_for_bit():
    rng = np.random.default_rng(3)
    n = 5000
    a = rng.random(n)
    a[:200], a[200:400] = 0.0, 1.0  # one phase only
    V = 1e-9 * (0.5 + rng.random(n))
    rq, rp = 900.0 + 200.0 * rng.random(n), 0.5 + rng.random(n)
    c2q, c2p = 1e6 * (1.0 + rng.random(n)), 1e5 * (0.5 + rng.random(n))
    rq[50:60], c2q[50:60] = np.nan, np.nan  # an absent liquid without a density (alpha = 0 there)
    rp[250:260], c2p[250:260] = np.nan, np.nan  # an absent gas at P <= 0 (alpha = 1 there)
    c2q[600:610], c2p[610:620] = np.inf, np.nan  # undefined slopes of present phases
    rp[700], rq[701], rp[702] = np.nan, -1.0, 0.0  # present phases without a density: no state
    bad, *arrays = _array_state(V, a, rq, rp, c2q, c2p)
    out = [np.empty((2, n)), np.empty((2, n)), np.empty((2, n)), np.empty((2, 2, n))]
    assert pore_state_pass(V, a, rq, rp, c2q, c2p, *out) == bad == 3
    for expected, got in zip(arrays, out):
        assert np.array_equal(expected, got, equal_nan=True)  # the same operations: exact


def _box():
    mesh = SharedMesh.structured_box([[0.0, 0.0, 0.0], [6e-3] * 3], (6, 6, 6), solid=False)
    comp = create_vpn_implicit({"initial_liquid_fraction": 0.8, "initial_pressure": 1e5, "initial_temperature": T0,
                                "read_temperature": True})
    fields = FieldStore(mesh.entity_sizes())
    fields.set_size("particle", max(int(mesh.cell_particle.max()) + 1, 0))
    fields["cell.temperature"] = np.full(mesh.n_cells, T0)
    comp.initialize(mesh, fields)
    return mesh, comp, fields


def _cool(mesh, fields, t):
    z = (mesh.centroids[:, 2] - mesh.box[0][2]) / (mesh.box[1][2] - mesh.box[0][2])
    fields["cell.temperature"] = T0 - 40.0 * t * (2.0 * z - 1.0) ** 2  # 40 K/s at the ends


def _steps(mesh, comp, fields, n, dt=1e-3):
    for _ in range(n):
        _cool(mesh, fields, comp.time + dt)
        comp.receive(fields)
        comp.step(dt)


def test_predicted_step_evaluates_only_the_states_it_uses():
    mesh, comp, fields = _box()
    _steps(mesh, comp, fields, 3)  # the predictor has a last step to scale from the second on
    calls = []
    state = comp._pore_state
    comp._pore_state = lambda *args, **kwargs: calls.append(1) or state(*args, **kwargs)
    masses = np.array(comp.total_masses())
    _steps(mesh, comp, fields, 5)
    assert comp.last_newton_iterations == 1
    assert len(calls) == 2 * 5  # predicted start + iterate per step (main: also the unused start)
    assert np.all(np.abs(np.array(comp.total_masses()) - masses) <= 1e-12 * masses)  # flux form, closed box


def test_step_without_prediction_starts_from_the_unpredicted_state():
    """The unpredicted start's state, now made only when needed, is made when there is no predicted
    start (as when a phase has no density at the predicted one); the step then matches the
    predicted run's to the Newton tolerance."""
    mesh, comp, fields = _box()
    _steps(mesh, comp, fields, 3)
    reference = [np.copy(comp.pressure)]
    saved = comp.save_state()
    _steps(mesh, comp, fields, 2)
    reference.append(np.copy(comp.pressure))
    comp.restore_state(saved)
    comp._predicted_state = lambda *args: None  # no predicted start: Newton from the old masses' state
    _steps(mesh, comp, fields, 2)
    assert comp.predictor_fallbacks == 0
    # both within the Newton tolerance of the same step's solution: residuals below 1e-10 of the pore
    # mass, i.e. ~1e-10 rho c^2 ~ 0.7 Pa for the liquid (bulk modulus ~7 GPa, PR + Péneloux water)
    assert np.max(np.abs(comp.pressure - reference[1])) <= 1.0
    assert not np.array_equal(comp.pressure, reference[0])


def _array_pressure_matrix(dt, n, w, dmass, i, j, g, hv, gb, pattern):
    """The array assembly the compiled one replaced (the base code of ``pressure_matrix``)."""
    diag = w[0] * dmass[0, 0] + w[1] * dmass[1, 0]
    vals = []
    for k in (0, 1):
        gk = dt * g[k]
        diag = diag + w[k] * (np.bincount(i, gk, n) + np.bincount(j, gk, n) + np.bincount(hv, dt * gb[k], n))
        vals += [-w[k][i] * gk, -w[k][j] * gk]
    return pattern.matrix(np.concatenate(vals + [diag])), diag


def test_pressure_matrix_assembly_is_the_array_formulas_bit_for_bit():
    from solvers.hydraulics.vpn.implicit_two_phase_algebra import pressure_matrix
    from solvers.hydraulics.vpn.implicit_two_phase_pressure import PressurePattern

    rng = np.random.default_rng(5)
    n, C = 400, 1500
    i, j = rng.integers(0, n, C), rng.integers(0, n, C)
    keep = i != j
    i, j = i[keep], j[keep]  # parallel channels (duplicate pairs) kept: their entries are summed
    w = np.stack([1.0 / (900 + 200 * rng.random(n)), 1.0 / (0.5 + rng.random(n))])
    dmass = rng.random((2, 2, n)) * 1e-12
    g = rng.random((2, len(i))) * 1e-9
    hv, gb = np.array([0, 7, 7, 399]), rng.random((2, 4)) * 1e-9  # two held faces on pore 7
    pattern = PressurePattern(n, i, j)
    A, diag = pressure_matrix(0.3, n, w, dmass, i, j, g, hv, gb, pattern, with_diagonal=True)
    A0, diag0 = _array_pressure_matrix(0.3, n, w, dmass, i, j, g, hv, gb, pattern)
    assert np.array_equal(diag, diag0) and np.array_equal(A.indptr, A0.indptr)
    assert np.array_equal(A.indices, A0.indices) and np.array_equal(A.data, A0.data)  # exact


def test_expanded_update_is_the_array_formulas_bit_for_bit():
    from solvers.hydraulics.vpn.implicit_two_phase_algebra import _expanded

    rng = np.random.default_rng(8)
    n, C, dt = 300, 1000, 0.7
    i, j = rng.integers(0, n, C), rng.integers(0, n, C)
    g, gb = rng.random((2, C)) * 1e-9, rng.random((2, 3)) * 1e-9
    hv = np.array([4, 4, 250])
    dP, R, dmass = rng.standard_normal(n), rng.standard_normal(2 * n) * 1e-12, rng.random((2, 2, n)) * 1e-9
    gas_ok = rng.random(n) > 0.1  # a liquid alone at P <= 0 keeps its fraction
    got = _expanded(dt, n, dP, R, dmass, {"i": i, "j": j, "g": g}, {"vp": hv, "g": gb}, gas_ok)
    # the array version (the base code of _expanded)
    gq = dt * g[0]
    flow_q = (np.bincount(i, gq * (dP[i] - dP[j]), n) - np.bincount(j, gq * (dP[i] - dP[j]), n)
              + np.bincount(hv, dt * gb[0] * dP[hv], n))
    expected = np.empty(2 * n)
    expected[0::2] = dP
    expected[1::2] = np.where(gas_ok, (R[0::2] - dmass[0, 0] * dP - flow_q) / dmass[0, 1], 0.0)
    assert np.array_equal(got, expected)  # the same operations: exact
