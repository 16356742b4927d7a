"""The implicit single-phase VPN keeps one LU over steps whose Newton matrices change only a little.

A sealed water-filled network stepped at 1 s (far beyond its pores' relaxation times, so that its
Newton matrix J = diag(V / (dP/drho)) + dt L is a Laplacian barely regularised by the pores'
compressibility: cond ~1e10) and cooled by 0.15-0.45 K per step along its length (about the
advection scene's 30 K in 100 s; unevenly, so that water flows within it): the compressibility
term, and with it J's diagonal, changes by ~1e-3 per step. Expected values:
one factorisation for the whole run, its factors refined in their own Jacobi scaling
(solvers/hydraulics/vpn/newton_lu.py; rescaling each matrix by its own diagonal made the refinement
diverge and every step factorise afresh); the same pressures as a run that factorises every
step's own Newton matrix; each sealed part's mass kept exactly (the per-part correction of
solvers/hydraulics/vpn/implicit.py).
"""

import numpy as np

from cosim.fields import FieldStore
from cosim.mesh import SharedMesh
from solvers.hydraulics import create_vpn_implicit

BOX = [[0, 0, 0], [3e-3, 1.5e-3, 1.5e-3]]
OPTIONS = {"gamma": 0.2, "liquid": {"backend": "linear", "fluid": "water"}, "read_temperature": True,
           "initial_temperature": 323.16}
STEPS = 10
DT = 1.0  # [s]
COOLING = 0.3  # [K] per step, at mid-length


def cooled_network(fresh_every_step: bool = False, steps: int = STEPS, restart_at: int | None = None, options=OPTIONS):
    """The sealed box network, random initial pressures, cooled by COOLING per step; with
    ``fresh_every_step`` its kept factors are dropped before every step (each step factorises its
    own Newton matrix); with ``restart_at = k`` the state after step k goes on in a new component;
    ``options`` those of the component (default OPTIONS: sealed)."""
    mesh = SharedMesh.structured_box(BOX, (6, 3, 3), solid=False)
    fields = FieldStore()
    comp = create_vpn_implicit(options)
    comp.initialize(mesh, fields)
    fields["cell.temperature"] = np.full(mesh.n_cells, 323.16)
    comp.receive(fields)
    comp.impose(pressure=np.random.default_rng(7).uniform(2e5, 2e6, mesh.n_vp))
    factorisations = 0
    x = mesh.centroids[:, 0] / BOX[1][0]
    for k in range(steps):
        # cooled faster at xmax: the water contracts unevenly and flows within the sealed box
        fields["cell.temperature"] = 323.16 - COOLING * (k + 1) * (0.5 + x)
        comp.receive(fields)
        if fresh_every_step:
            comp._solver.restore(None)
        comp.step(DT)
        if k == restart_at:
            state, factorisations = comp.save_state(), comp.factorisations
            comp = create_vpn_implicit(options)
            comp.initialize(mesh, fields)
            comp.restore_state(state)
    return comp, factorisations


def test_one_factorisation_serves_a_cooled_sealed_network():
    comp, _ = cooled_network()
    # the compressibility changes by ~1e-3 per step; the kept factors refine it (5-6 steps to 1e-13):
    # the first step's LU is the only one (the former solver, rescaling every matrix, made 10)
    assert comp.factorisations == 1
    assert comp._solver.reuses >= STEPS - 1


def test_the_kept_factors_give_the_fresh_factorisations_pressures():
    kept, _ = cooled_network()
    fresh, _ = cooled_network(fresh_every_step=True)
    assert fresh.factorisations >= STEPS
    # linear water: the refined solve stops once its estimated error is below Newton's pressure tolerance
    # and that update ends the step (12 iterations, 27 refinement steps; before, refined to 1e-13: 29
    # iterations, 85 steps); the fresh LU's solves leave more and Newton iterates them away (28). Never
    # more iterations than the fresh run's, give or take the one update whose size lands within
    # round-off of the 1e-10 stop
    assert kept.newton_iterations <= fresh.newton_iterations + 1
    # Newton stops at a pressure update below newton_tolerance (1e-10) of the largest pressure (2e6 Pa at
    # the start; the cooled sealed water ends in tension, -0.24 MPa): both runs are converged to ~2e-4 Pa
    # (measured: they differ by 5e-12 relative); 1e-9 relative (2e-4 Pa) allows that and no wrong solve
    np.testing.assert_allclose(kept.pressure, fresh.pressure, rtol=1e-9, atol=0)
    # a sealed network keeps its mass exactly (the per-part correction): round-off of the sum
    np.testing.assert_allclose(kept.total_masses()[0], fresh.total_masses()[0], rtol=1e-13, atol=0)


def test_a_restored_network_steps_bit_identically_with_the_restored_factors():
    whole, _ = cooled_network()
    restarted, before = cooled_network(restart_at=4)
    # the restored component rebuilt the kept factors from the saved matrix and scaling (not counted)
    # and refined with them as the uninterrupted run did: no factorisation after the restart
    assert before == 1 and restarted.factorisations == 0
    np.testing.assert_array_equal(restarted.pressure, whole.pressure)
    np.testing.assert_array_equal(restarted.liquid_mass, whole.liquid_mass)


def _chain(seed, n=400):
    """A chain of ``n`` pores with random conductances: ``(n, rng, pattern, g, diagonal)`` of its Newton
    matrix (off-diagonal -g, unit capacity on the diagonal)."""
    from solvers.hydraulics.vpn.newton_pattern import NewtonPattern

    rng = np.random.default_rng(seed)
    i = np.arange(n - 1)
    g = rng.uniform(1.0, 10.0, n - 1)
    return n, rng, NewtonPattern(n, i, i + 1), g, 1.0 + np.bincount(i, g, n) + np.bincount(i + 1, g, n)


def test_a_refined_solve_stops_within_its_tolerance():
    """NewtonLU.solve with a tolerance: the kept factors of J0 solve J = J0 + 0.1% noise on the diagonal
    (contraction below 1e-2 per refinement step); the returned update is within the tolerance of
    scipy's direct solve of J (the second solver), with fewer refinement steps than to 1e-13."""
    from scipy import sparse
    from scipy.sparse.linalg import spsolve

    from solvers.hydraulics.vpn.newton_lu import NewtonLU

    n, rng, pattern, g, diag = _chain(3)
    R = rng.uniform(-1e5, 1e5, n)
    counts = []
    for tolerance in (None, 1e-3):
        lu = NewtonLU()
        lu.solve(pattern.matrix(-g, diag), R, pattern)  # factorises J0
        J = pattern.matrix(-g, diag * (1.0 + 1e-3 * rng.uniform(-1.0, 1.0, n)))
        before = lu.refinements
        delta = lu.solve(J, R, pattern, tolerance)
        counts.append(lu.refinements - before)
        exact = spsolve(sparse.csc_matrix(J), R)
        if tolerance is not None:
            assert lu.within_tolerance
            # the stop's error estimate q/(1-q) x the last correction bounds the error: at most the tolerance
            assert np.max(np.abs(delta - exact)) <= tolerance
    assert counts[1] < counts[0]


def test_the_early_stop_holds_with_pressure_held_faces_at_long_steps():
    """The cooled network of cooled_network with pressures held at xmin (0.3 MPa) and xmax (0.1 MPa),
    stepped at 1 s (far beyond the pores' relaxation times): kept factors against a fresh
    factorisation every step (the second solver). The refined solve's stop at the Newton's pressure
    tolerance is not the step's end here: the held faces' dt * g_b turn its pressure error into a
    large summed residual of the parts (implicit.py, "Linear liquid"), and Newton goes on."""
    options = dict(OPTIONS, boundary={"xmin": {"kind": "pressure", "value": 3e5, "liquid_fraction": 1.0},
                                      "xmax": {"kind": "pressure", "value": 1e5, "liquid_fraction": 1.0}})
    runs = [cooled_network(fresh_every_step, options=options)[0].pressure for fresh_every_step in (False, True)]
    # measured: 2.0e-6 relative, as with the refinement to 1e-13 before the early stop (1.97e-6); the
    # early stop taken as the step's end without the parts' check gives 7.5e-2
    np.testing.assert_allclose(runs[0], runs[1], rtol=1e-5, atol=0)


def test_a_recycled_start_cuts_the_refinement_within_its_tolerance():
    """NewtonLU.solve with ``recycle``: a chain of Newton systems as a moving mesh gives them (the
    diagonal drifting by 1e-3 per step, as the pores' volumes, the right-hand side smooth in the step,
    as the DEM's volume changes); each update against scipy's direct solve of its own J (the second
    solver), and the refinement steps against the same chain solved from a zero start."""
    from scipy import sparse
    from scipy.sparse.linalg import spsolve

    from solvers.hydraulics.vpn.newton_lu import NewtonLU

    n, rng, pattern, g, diag = _chain(5)
    drift = rng.uniform(-1.0, 1.0, n)
    R0, R1, R2 = (rng.uniform(-1e5, 1e5, n) for _ in range(3))
    # [units of delta, ~1e4]: 8 orders below the update (the benchmark's network: 10); at 1e-6 the
    # refinement reaches the relative residual 1e-13 first, whose error on this chain is above it
    tolerance = 1e-4
    counts = []
    for recycle in (False, True):
        lu = NewtonLU()
        lu.solve(pattern.matrix(-g, diag), R0, pattern, recycle=recycle)  # factorises J0
        before = lu.refinements
        for k in range(1, 16):
            J = pattern.matrix(-g, diag * (1.0 + 1e-3 * k * drift))
            R = R0 + k * R1 + k * k * R2
            factorised = lu.factorizations
            delta = lu.solve(J, R, pattern, tolerance, recycle=recycle)
            assert lu.within_tolerance or lu.factorizations > factorised  # (aged factors: a fresh LU's solve)
            # the stop's error estimate bounds the error: at most the tolerance
            assert np.max(np.abs(delta - spsolve(sparse.csc_matrix(J), R))) <= tolerance
        counts.append(lu.refinements - before)
    # measured: 95 refinement steps (and one factorisation more) from zero, 42 from the recycled
    # start (a quadratic R: the span of three solutions holds the next one but for the drift of J)
    assert counts[1] < 0.6 * counts[0], counts
