"""``hydraulics.max_refinements``: the implicit VPN's step solve limited to k refinement steps.

Expected values:
- the error of k refinement steps from the recycled (Galerkin) start: refinement with the kept factors
  M of a later matrix B is :math:`e_{k+1} = (I - M^{-1} B) e_k`, and :math:`I - M^{-1} B` is self-adjoint
  in B's energy inner product, so :math:`\\|e_k\\|_B \\le \\rho^k \\|e_0\\|_B` with
  :math:`\\rho = \\max_i |1 - \\lambda_i|` over the generalized eigenvalues of :math:`B v = \\lambda M v`
  (dense scipy ``eigh`` of the small network's matrices), :math:`e_0` the error of the Galerkin start
  :math:`y_0 = Q (Q^T B Q)^{-1} Q^T c` (computed here from the kept solutions, dense) and :math:`e_k`
  against the exact solution (dense ``numpy.linalg.solve``);
- mass per step: the conservative update of solvers/hydraulics/vpn/implicit.py, the total mass after
  the steps is the initial one minus what crossed the held faces (round-off of the sums);
- the default (None) path: the same pressures as with no key given (the limit is off).
"""

import numpy as np
import pytest
from scipy.linalg import eigh

from cosim.fields import FieldStore
from cosim.mesh import SharedMesh
from solvers.hydraulics import create_vpn_implicit
from solvers.hydraulics.vpn.newton_lu import RECYCLED, NewtonLU
from solvers.hydraulics.vpn.newton_pattern import NewtonPattern

BOX = [[0, 0, 0], [4e-3, 2e-3, 2e-3]]
LINEAR = {"gamma": 0.2, "liquid": {"backend": "linear", "fluid": "water"},
          "boundary": {"xmin": {"kind": "pressure", "value": 3e5}, "xmax": {"kind": "pressure", "value": 1e5}}}
DT = 1e-6  # [s]: ~30 pore relaxation times, so that the pressures carry the flow, not only the compression


def grid_network(n=(6, 5, 4), seed=0):
    """``(pattern, (i, j), g, compliance)`` of a grid graph: channel conductances spread over two decades and
    pore compliances comparable to them (the DEM step's regime: the diagonal and dt L alike)."""
    rng = np.random.default_rng(seed)
    index = np.arange(np.prod(n)).reshape(n)
    pairs = [np.stack([index[:-1].ravel(), index[1:].ravel()]), np.stack([index[:, :-1].ravel(), index[:, 1:].ravel()]),
             np.stack([index[:, :, :-1].ravel(), index[:, :, 1:].ravel()])]
    i, j = np.concatenate(pairs, axis=1)
    g = 10.0 ** rng.uniform(-1.0, 1.0, len(i))
    return NewtonPattern(index.size, i, j), (i, j), g, rng.uniform(0.5, 2.0, index.size)


def newton_matrix(pattern, ends, g, compliance):
    """J = diag(compliance) + L(g) (dt folded into g), as ImplicitPoreNetwork._newton_matrix builds it."""
    n = len(compliance)
    diagonal = compliance + np.bincount(ends[0], g, n) + np.bincount(ends[1], g, n)
    return pattern.laplacian_matrix(1.0, g, diagonal)


@pytest.mark.parametrize("k", [1, 2, 3])
def test_k_refinements_stay_within_the_contraction_bound(k):
    pattern, ends, g, compliance = grid_network()
    rng = np.random.default_rng(1)
    solver = NewtonLU()
    # the kept factors are those of the first matrix; the next ones' compliances drift by ~1e-2 per
    # system (a moving mesh's volumes), their solutions fill the recycled span
    drift = rng.uniform(-1.0, 1.0, len(compliance))
    matrices = [newton_matrix(pattern, ends, g, compliance * (1.0 + 1e-2 * t * drift)) for t in range(RECYCLED + 1)]
    smooth = np.linspace(0.0, 1.0, len(compliance))
    for t in range(RECYCLED):
        solver.solve(matrices[t], np.sin(3.0 * smooth + 0.1 * t) + 1e-2 * rng.standard_normal(len(smooth)),
                     pattern, recycle=True)
    assert solver.factorizations == 1 and len(solver._history) == RECYCLED
    history = [h.copy() for h in solver._history]
    f = solver._factors
    J = matrices[-1]
    R = np.sin(3.0 * smooth + 0.1 * RECYCLED) + 1e-2 * rng.standard_normal(len(smooth))
    before = solver.refinements
    delta = solver.solve(J, R, pattern, recycle=True, max_refinements=k)
    assert solver.limited and solver.refinements - before == k
    # the bound, in the factors' scaling: B = D J D, c = D R, y = delta / D
    d = f.scale
    B = (d[:, None] * J.toarray()) * d[None, :]
    M = f.matrix.toarray()
    c = d * R
    y_exact = np.linalg.solve(B, c)
    Q = np.linalg.qr(np.stack(history, axis=1) / d[:, None])[0]
    y0 = Q @ np.linalg.solve(Q.T @ B @ Q, Q.T @ c)
    rho = float(np.max(np.abs(1.0 - eigh(B, M, eigvals_only=True))))

    def energy(e):
        return float(np.sqrt(e @ B @ e))

    error, start = energy(delta / d - y_exact), energy(y0 - y_exact)
    assert 0.0 < rho < 0.5  # the refinement contracts (else the solver would have given the factors up)
    # the limited solve is not exact: its error is of the bound's order (within 1e3 of it; from a
    # zero start or without the refinement it would be ~start or above)
    assert error > 1e-3 * rho**k * start
    # the bound itself; 1e-9 relative for the round-off of the dense reference solves (cond(B) ~1e2)
    assert error <= rho**k * start * (1.0 + 1e-9) + 1e-12 * energy(y_exact)


def stepped(options, steps=10, shift=1e-3):
    """The box network stepped ``steps`` times at DT while its nodes drift by ``shift`` of 4 mm per step (a
    DEM-like motion, enough for the kept factors to age): ``(component, initial mass, [(triangular-solve
    pairs, whether limited) per step])``."""
    mesh = SharedMesh.structured_box(BOX, (8, 4, 4), solid=False)
    comp = create_vpn_implicit(options)
    fields = FieldStore()
    comp.initialize(mesh, fields)
    mass0 = float(comp.liquid_mass.sum())
    direction = np.random.default_rng(3).uniform(-1.0, 1.0, mesh.nodes.shape) * 4e-3
    pairs = []
    for _ in range(steps):
        fields["cell.volume_rate"] = mesh.move_nodes(mesh.nodes + shift * direction, DT)
        comp.receive(fields)
        before = comp._solver.refinements
        comp.step(DT)
        pairs.append((comp._solver.refinements - before, comp._solver.limited))
    return comp, mass0, pairs


def test_the_limited_step_conserves_mass_and_stays_near_the_converged_one():
    limited, mass0, pairs = stepped(LINEAR | {"max_refinements": 1}, steps=12)
    default, _, default_pairs = stepped(LINEAR, steps=12)
    # the span is full from the 7th step on (RECYCLED kept solutions): a limited solve is one pair; the
    # others (a fresh factorisation after an aged limited solve) none
    assert all(not limited for _, limited in pairs[:RECYCLED]) and any(limited for _, limited in pairs)
    assert all(count == (1 if limited else 0) for count, limited in pairs[RECYCLED:])
    assert sum(count for count, _ in pairs) < sum(count for count, _ in default_pairs)
    # the total: the initial mass minus what left through the held faces; 1e-13 relative is round-off
    # of the sums of 128 pore masses over 12 steps (measured 7e-15; the limited solves' summed residual
    # left in the masses, without the part correction and the commit's per-part correction, is 3.7e-12)
    for comp in (limited, default):
        assert abs(float(comp.liquid_mass.sum()) - (mass0 - comp.boundary_outflow)) <= 1e-13 * mass0
    # the pressures: those the EOS gives the masses (the linear liquid)
    T = limited.temperature
    np.testing.assert_allclose(limited.pressure, limited.liquid.pressure(limited.liquid_mass / limited.volume, T),
                               rtol=0, atol=1e-9 * 3e5)  # 1e-9 of the held pressure: the EOS's round-off
    # the limited solves' error: nonzero (one pair, not converged) and far below the 0.2 MPa drop, the
    # knob's premise (a bound, not the value: measured 0.13 Pa)
    change = float(np.max(np.abs(limited.pressure - default.pressure)))
    assert 0.0 < change < 1e-3 * 2e5


def test_the_default_is_the_unlimited_path():
    unset, _, _ = stepped(LINEAR, steps=8)
    none, _, _ = stepped(LINEAR | {"max_refinements": None}, steps=8)
    assert np.array_equal(unset.pressure, none.pressure) and np.array_equal(unset.liquid_mass, none.liquid_mass)
    assert unset._solver.limited is False


@pytest.mark.parametrize("options, message", [
    (LINEAR | {"max_refinements": 0}, r"^hydraulics\.max_refinements = 0: allowed: "),
    (LINEAR | {"max_refinements": 1.5}, r"^hydraulics\.max_refinements = 1\.5: allowed: "),
    ({"max_refinements": 2}, r"^hydraulics\.max_refinements = 2: allowed with the linear liquid only"),
    ({"max_refinements": 2, "initial_liquid_fraction": 0.5}, r"^hydraulics\.max_refinements = 2: allowed with vpn_implicit"),
])
def test_bad_values_are_refused_in_one_line(options, message):
    with pytest.raises(ValueError, match=message) as err:
        create_vpn_implicit(options)
    assert "\n" not in str(err.value)
