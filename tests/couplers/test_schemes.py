"""Verification of the coupling schemes on dX/dt = M X split over linear components
(couplers.linear_toys), whose monolithic solutions are expm(M t) X0 and backward Euler."""

import math

import numpy as np
import pytest

from couplers import ImplicitCoupler, JacobiCoupler, SequentialCoupler, StrangCoupler
from couplers.linear_toys import gather, monolithic_backward_euler, monolithic_exact, toy_components, toy_store, toy_system

N, END = 3, 1.0
STEPS = (8, 16, 32, 64)


def run_scheme(cls, count, steps, method="exact", coupling=1.0, **kw):
    m, x0 = toy_system(N, count, coupling=coupling, seed=count)
    comps = toy_components(m, x0, N, count, method)
    c = cls(comps, dt=END / steps, fields=toy_store(N), **kw)
    c.run(END)
    return c, m, x0


def fitted_order(cls, count):
    errors = []
    for steps in STEPS:
        c, m, x0 = run_scheme(cls, count, steps)
        errors.append(np.linalg.norm(gather(c.fields, count) - monolithic_exact(m, x0, END)))
    return np.polyfit(np.log(END / np.array(STEPS)), np.log(errors), 1)[0], errors


@pytest.mark.parametrize("count", [2, 3])
@pytest.mark.parametrize("cls, order", [(SequentialCoupler, 1.0), (StrangCoupler, 2.0), (JacobiCoupler, 1.0)],
                         ids=["lie", "strang", "jacobi"])
def test_fitted_order_of_the_splitting(cls, order, count):
    """Each component's sub-flow is exact (matrix exponential), so the error against expm(M t) X0
    is the splitting error alone: Lie O(dt), Strang O(dt^2), Jacobi O(dt) (DESIGN.md §3)."""
    p, errors = fitted_order(cls, count)
    assert abs(p - order) < 0.1, f"fitted order {p:.3f}, errors {errors}"  # the 0.1 on the fitted slope
    assert errors[-1] < errors[0]


def test_strang_sub_steps_are_half_steps_around_the_last():
    c, _, _ = run_scheme(StrangCoupler, 3, 4)
    # block0 and block1 take two half steps per macro step, the last one full step
    assert all(r.substeps == {"block0": 2, "block1": 2, "block2": 1} for r in c.records)


@pytest.mark.parametrize("acceleration", ["none", "aitken", "iqn-ils"])
def test_implicit_converges_to_the_monolithic_backward_euler(acceleration):
    """With backward-Euler components, the converged fixed point of every macro step is the
    monolithic backward-Euler step (I - dt M)^-1 X: equal to the scheme's tolerance."""
    steps, tol = 10, 1e-10
    c, m, x0 = run_scheme(ImplicitCoupler, 2, steps, method="backward_euler", coupling=0.5, tolerance=tol,
                          acceleration=acceleration, max_iterations=200)
    expected = monolithic_backward_euler(m, x0, END / steps, steps)
    err = np.linalg.norm(gather(c.fields, 2) - expected) / np.linalg.norm(expected)
    # a residual of tol per step, amplified at most by the 10 stable steps (each a contraction)
    assert err < 10 * tol
    assert all(r.iterations > 1 for r in c.records)
    # and differs from the explicit Jacobi answer by the splitting error, far above the tolerance
    j, _, _ = run_scheme(JacobiCoupler, 2, steps, method="backward_euler", coupling=0.5)
    assert np.linalg.norm(gather(j.fields, 2) - expected) / np.linalg.norm(expected) > 1e3 * tol


def iterations(acceleration, coupling):
    c, _, _ = run_scheme(ImplicitCoupler, 2, 5, method="backward_euler", coupling=coupling, tolerance=1e-8,
                         acceleration=acceleration, max_iterations=500)
    return [r.iterations for r in c.records]


def test_iqn_ils_needs_fewer_iterations_on_strong_coupling():
    """IQN-ILS solves a linear fixed point in at most (unknowns + 1) iterations after its
    relaxation step, and beats the plain fixed point where that converges slowly. (Aitken's one
    scalar cannot damp the +-lambda eigenvalue pairs of a two-block parallel iteration; it is
    checked on a one-signed spectrum below.)"""
    plain, aitken, iqn = (np.mean(iterations(a, 3.0)) for a in ("none", "aitken", "iqn-ils"))
    assert iqn <= 2 * N + 2  # 2N unknowns: the quasi-Newton bound (plus its relaxation step)
    assert iqn < 0.6 * plain  # measured 8.0 against 18.4
    assert aitken < 2 * plain  # it still converges (measured 18.6)


def fixed_point_iterations(acceleration, contraction):
    """x = G x + c with G = Q diag(contraction) Q^T; iterations to |x - x*| < 1e-10 |x*|."""
    from couplers.acceleration import make_acceleration

    rng = np.random.default_rng(1)
    q, _ = np.linalg.qr(rng.normal(size=(8, 8)))
    g = q @ np.diag(contraction) @ q.T
    c = rng.normal(size=8)
    exact = np.linalg.solve(np.eye(8) - g, c)
    acc = make_acceleration(acceleration, 0.5)
    acc.start({})
    x = np.zeros(8)
    for k in range(1, 2000):
        h = g @ x + c
        if np.linalg.norm(h - x) <= 1e-10 * np.linalg.norm(exact):
            return k
        x = acc.update(x, h, np.ones(8))
    return k


def test_aitken_and_iqn_ils_on_a_slow_one_signed_fixed_point():
    """Eigenvalues of G in [0.5, 0.95]: the plain fixed point needs ~log(1e-10)/log(0.95) ~ 450
    iterations; Aitken's relaxation adapts to the dominant mode, IQN-ILS to all 8."""
    contraction = np.linspace(0.5, 0.95, 8)
    plain = fixed_point_iterations("none", contraction)
    aitken = fixed_point_iterations("aitken", contraction)
    iqn = fixed_point_iterations("iqn-ils", contraction)
    assert plain > 300
    assert aitken < plain / 3
    assert iqn <= 8 + 3  # 8 unknowns, the relaxation step, one to see the residual; round-off may add one


def test_implicit_not_converged_is_a_step_failure():
    from cosim.component import StepFailed

    m, x0 = toy_system(N, 2, coupling=1.5, seed=2)
    c = ImplicitCoupler(toy_components(m, x0, N, 2, "backward_euler"), dt=0.2, fields=toy_store(N),
                        tolerance=1e-12, max_iterations=2, acceleration="none")
    with pytest.raises(StepFailed, match=r"coupling.implicit: not converged in 2 iterations at t = 0 s"):
        c.advance()


def test_unknown_coupling_field_is_refused():
    m, x0 = toy_system(N, 2)
    with pytest.raises(ValueError, match=r"^coupling.coupling_fields: vp.liquid_fraction is written by no component"):
        ImplicitCoupler(toy_components(m, x0, N, 2), dt=0.1, fields=toy_store(N), coupling_fields=["vp.liquid_fraction"])


def test_default_coupling_fields_are_the_exchanged_ones():
    m, x0 = toy_system(N, 3)
    c = ImplicitCoupler(toy_components(m, x0, N, 3), dt=0.1, fields=toy_store(N))
    assert c.coupling_fields == sorted(["particle.temperature", "cell.temperature", "vp.pressure"])
    assert math.isclose(c.tolerance, 1e-6)
