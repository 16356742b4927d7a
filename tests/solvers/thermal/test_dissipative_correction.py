"""The non-orthogonally corrected conduction operator has no growing mode
(solvers/thermal/dissipative_correction.py).

The mesh: a 4 x 4 x 8 mm packing (radii 1.2-1.8 mm, porosity 0.1) meshed at resolution 96 (1,703
cells, slivers at the sphere contacts). With the correction filtered only by its coupling ratio (the
former operator, ``dissipative=False``) the symmetric part of C^-1/2 K C^-1/2 has eigenvalues down to
-618 1/s and C^-1 K an eigenvalue at -82.9 1/s: a mode that grows like exp(82.9 t).
"""

from __future__ import annotations

import copy

import numpy as np
import pytest
import scipy.sparse as sp
import scipy.sparse.linalg as spla

from cosim.mesh import FLUID, SharedMesh, build_mesh
from cosim.specimen import random_packing
import solvers.thermal.dissipative_correction as dc
import solvers.thermal.finite_volume_operator as fvo
from solvers.thermal.dissipative_correction import dissipative_cell_weights, local_condition
from solvers.thermal.finite_volume_operator import boundary_face_conditions, conduction_parts
from solvers.thermal.options import parse_options

HELD = parse_options({"boundary": {"zmin": {"kind": "temperature", "value": 1.0},
                                   "zmax": {"kind": "temperature", "value": 1.0}}}).boundary


def homogeneous(mesh):
    """Both z ends held (at 0: the homogeneous problem, which decides stability), the rest adiabatic."""
    kind, value = boundary_face_conditions(mesh, HELD)
    return kind, np.zeros_like(value)


@pytest.fixture(scope="module")
def sliver_mesh():
    spec = random_packing([0.004, 0.004, 0.008], (0.0012, 0.0018), porosity=0.10, overlap=0.6, cut=True, seed=3)
    mesh = build_mesh(spec, 96, seed=3)
    fluid = mesh.cell_kind == FLUID
    lam = np.where(fluid, 0.6, 3.66)  # water and the §3 solid [W/(m K)]
    capacity = np.where(fluid, 4.18e6, 1.47e6) * mesh.volumes  # rho c_p V [J/K]
    return mesh, lam, capacity


def scaled_operator(mesh, lam, capacity, dissipative):
    """C^-1/2 K C^-1/2 (dense) of the homogeneous problem (both z ends held at 0)."""
    kind, value = homogeneous(mesh)
    k_mat, source = conduction_parts(mesh, lam, kind, value, dissipative=dissipative).linear_matrix()
    assert not np.any(source)  # held at 0 and no flux faces: the homogeneous problem
    c = sp.diags(1.0 / np.sqrt(capacity))
    return (c @ k_mat @ c).toarray()


def test_the_corrected_operator_has_no_growing_mode(sliver_mesh):
    a = scaled_operator(*sliver_mesh, dissipative=True)
    # eigenvalues of C^-1 K = those of C^-1/2 K C^-1/2; the smallest decay rate of the slowest mode is
    # 0.27 1/s, so -1e-9 relative to the largest is round-off only
    scale = np.abs(a).max()
    assert np.linalg.eigvals(a).real.min() > -1e-9 * scale
    # the stronger statement the weights guarantee: the symmetric part is positive semi-definite
    assert np.linalg.eigvalsh(0.5 * (a + a.T)).min() > -1e-9 * scale


def test_the_former_operator_had_one_there(sliver_mesh):
    # the test above can fail: without the cell weights the same mesh has a growing mode (measured -82.9 1/s)
    a = scaled_operator(*sliver_mesh, dissipative=False)
    assert np.linalg.eigvals(a).real.min() < -10.0


@pytest.mark.parametrize("dissipative", [True, False])
def test_the_energy_norm_of_backward_euler_steps(sliver_mesh, dissipative):
    # backward Euler, C (x - u) = -dt K x, contracts ||T||_C when T^T K T >= 0 (module docstring of
    # dissipative_correction); dt = 10 ms does not damp the former operator's mode at -82.9 1/s
    # (amplification 1/(1 - 0.829) = 5.8 per step): its norm grows by orders of magnitude in 30 steps
    mesh, lam, capacity = sliver_mesh
    kind, value = homogeneous(mesh)
    k_mat, _ = conduction_parts(mesh, lam, kind, value, dissipative=dissipative).linear_matrix()
    dt = 1e-2
    lu = spla.splu((sp.diags(capacity) + dt * k_mat).tocsc())
    u = np.random.default_rng(0).standard_normal(mesh.n_cells)
    norms = []
    for _ in range(30):
        u = lu.solve(capacity * u)
        norms.append(float(np.sqrt(u @ (capacity * u))))
    growth = np.diff(norms) / np.array(norms[:-1])
    if dissipative:
        assert growth.max() <= 1e-12  # never grows (1e-12: LU round-off)
    else:
        assert norms[-1] > 1e3 * norms[0]


def test_the_structured_box_keeps_its_full_correction():
    # on the Kuhn-split box of cubes and of 2:1 hexahedra every cell satisfies the condition with psi = 1:
    # the operator is the former one bit for bit, so its verification and second order are kept
    # (5:1 hexahedra are not: psi 0.81-0.94 in most cells, measured)
    for shape, box in (((4, 4, 8), [[0, 0, 0], [0.01, 0.01, 0.02]]), ((4, 4, 8), [[0, 0, 0], [0.01, 0.01, 0.01]]),
                       ((8, 8, 4), [[0, 0, 0], [0.01, 0.01, 0.01]])):
        mesh = SharedMesh.structured_box(box, shape)
        lam = np.ones(mesh.n_cells)
        kind, value = homogeneous(mesh)
        parts = conduction_parts(mesh, lam, kind, value)
        assert np.all(parts.cell_weight == 1.0)
        old = conduction_parts(mesh, lam, kind, value, dissipative=False).linear_matrix()[0]
        assert (parts.linear_matrix()[0] != old).nnz == 0


def test_the_cell_weight_makes_the_local_form_semi_definite_and_no_smaller():
    # one cell with four (Dirichlet) faces and random weights:
    # L(psi) = S + psi sym(P^T W) must be PSD at psi and singular there when psi < 1 (the largest weight)
    rng = np.random.default_rng(1)
    for trial in range(20):
        w, p = rng.standard_normal((4, 3)), 3.0 * rng.standard_normal((4, 3))
        share = rng.uniform(0.5, 2.0, 4)
        mu = local_condition(1, np.zeros(4, dtype=np.int64), w, p, share)[0]
        q = p @ w.T  # q[s, t] = p_s . W_t
        n_mat = 0.5 * (q + q.T) / np.sqrt(np.outer(share, share))
        assert mu == pytest.approx(max(0.0, -np.linalg.eigvalsh(n_mat)[0]), rel=1e-12)  # 4x4 eigenproblem
        # the same through the face interface: Dirichlet faces only (w_d = -W, since grad += w_d (T_f - T_c))
        psi = dissipative_cell_weights(1, (np.zeros(0, int), np.zeros(0, int), *(np.zeros((0, 3)),) * 4, np.zeros(0)),
                                       (np.zeros(4, dtype=np.int64), -w, p, share))[0]
        lowest = np.linalg.eigvalsh(np.diag(share) + psi * 0.5 * (q + q.T))[0]
        assert lowest >= -1e-12 * share.max()  # semi-definite (round-off)
        if psi < 1.0:
            assert lowest <= 1e-9 * share.max()  # and singular: no larger weight would do


@pytest.fixture(scope="module")
def moved_sliver_mesh(sliver_mesh):
    """The sliver mesh with every node moved by a random 2 um (1e-3 of the 2 mm radii): a mesh the kept
    operator is rebuilt for after a DEM move, slivers and degenerate Dirichlet faces included."""
    mesh, lam, capacity = sliver_mesh
    moved = copy.copy(mesh)
    moved.move_nodes(mesh.nodes + 2e-6 * np.random.default_rng(4).standard_normal(mesh.nodes.shape), 1.0)
    return moved, lam


def test_the_jacobi_weights_are_the_lapack_ones_on_a_moved_mesh(moved_sliver_mesh, monkeypatch):
    # the build's 4 x 4 eigenvalues by Jacobi rotations (dissipative_correction._fast_condition) against
    # LAPACK's eigvalsh (the former build, lapack=True), through the whole operator of a moved mesh
    mesh, lam = moved_sliver_mesh
    kind, value = boundary_face_conditions(mesh, HELD)
    parts = conduction_parts(mesh, lam, kind, value)
    original = fvo.dissipative_cell_weights
    monkeypatch.setattr(fvo, "dissipative_cell_weights", lambda *a, **k: original(*a, **k, lapack=True))
    former = conduction_parts(mesh, lam, kind, value)
    assert np.any(former.cell_weight < 1.0)  # the weights are at work on this mesh
    # 1e-13: round-off of two eigenvalue solvers (measured 1.3e-15 on the 2k-sphere benchmark mesh)
    assert np.abs(parts.cell_weight - former.cell_weight).max() < 1e-13
    k_new, k_old = parts.linear_matrix()[0], former.linear_matrix()[0]
    assert abs(k_new - k_old).max() < 1e-13 * abs(k_old).max()


def test_the_jacobi_eigenvalues_of_degenerate_forms():
    # forms with entries from 1e-3 to 1e300 (a share clamped at 1e-300: a face of no conductance), empty
    # slots and non-finite entries: the smallest eigenvalue as LAPACK's eigvalsh gives it
    rng = np.random.default_rng(2)
    q = rng.standard_normal((400, 4, 4))
    sym = 0.5 * (q + q.transpose(0, 2, 1))
    share = rng.uniform(0.1, 2.0, (400, 4))
    share[::5, 1] = 0.0  # clamped to 1e-300: entries up to ~1e300
    share[1::7, 2] *= 1e-3
    filled = np.ones((400, 4), dtype=bool)
    filled[2::9, 3] = False
    sym[2::9, 3, :] = sym[2::9, :, 3] = 0.0
    sym[3, 0, 0] = np.nan
    fast = dc._fast_condition(sym, share, filled)
    lapack = dc._condition_of(dc._scaled_form(sym, share, filled))
    assert np.isinf(fast[3]) and np.isinf(lapack[3])
    ok = np.isfinite(lapack)
    assert np.any(fast[ok] > 1.0) and np.any(fast[ok] == 0.0)
    # 1e-12 relative to the eigenvalue: both solvers are accurate to round-off of the Schur complement
    assert np.allclose(fast[ok], lapack[ok], rtol=1e-12, atol=1e-12)
