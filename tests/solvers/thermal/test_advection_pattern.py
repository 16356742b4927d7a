"""The upwind advection matrix assembled on its kept pattern (solvers.thermal.advection_operator.AdvectionPattern).

Expected values: the matrix and source written out entry by entry from the formula of
:func:`~solvers.thermal.advection_operator.upwind_advection_operator`'s docstring (downwind row w,
upwind column u: +|m| c_p,u at (w, w), -|m| c_p,u at (w, u); an inflow boundary face adds
|m| c_p,c at (c, c) and |m| c_p,c T_f to the source), in a dense loop over the channels.
"""

import numpy as np

from cosim.mesh import SharedMesh
from solvers.thermal.advection_operator import AdvectionPattern, upwind_advection_operator


def _dense(mesh, mdot, cp, contact, bflux, held):
    m = mesh.n_cells
    a_mat, source = np.zeros((m, m)), np.zeros(m)
    pairs = list(mesh.face_cells[mesh.channel_face]) + list(mesh.fluid_cells[mesh.contact_channel_vp])
    for (c0, c1), f in zip(pairs, np.concatenate([mdot, contact])):
        up, down = (c0, c1) if f >= 0 else (c1, c0)
        a_mat[down, down] += abs(f) * cp[up]
        a_mat[down, up] -= abs(f) * cp[up]
    for k, f in enumerate(bflux):
        if f < 0 and np.isfinite(held[k]):
            c = mesh.boundary_cell[k]
            a_mat[c, c] += -f * cp[c]
            source[c] += -f * cp[c] * held[k]
    return a_mat, source


def test_the_kept_pattern_gives_the_upwind_matrix_of_the_formula():
    mesh = SharedMesh.structured_box([[0, 0, 0], [2e-3, 1e-3, 1e-3]], (4, 2, 2), solid=False)
    rng = np.random.default_rng(5)
    # a few contact channels between random pores (some parallel to face channels: summed entries)
    mesh.contact_channel_vp = rng.integers(0, mesh.n_vp, (12, 2))
    mesh.contact_channel_vp[0] = mesh.channel_vp[0]
    mdot = rng.normal(0.0, 1e-9, mesh.n_channels)  # both directions [kg/s]
    contact = rng.normal(0.0, 1e-10, 12)
    cp = rng.uniform(1e3, 4e3, mesh.n_cells)
    bflux = rng.normal(0.0, 1e-9, len(mesh.boundary_cell))
    held = np.where(rng.random(len(bflux)) < 0.5, 293.15, np.nan)
    pattern = AdvectionPattern(mesh)
    assert pattern.fits(mesh)
    for p in (pattern, None):  # kept, and built for the call
        a_mat, source = upwind_advection_operator(mesh, mdot, cp, contact, bflux, held, p)
        ref_a, ref_s = _dense(mesh, mdot, cp, contact, bflux, held)
        # entries ~1e-6 W/K, sums of a few terms: 1e-15 relative is round-off of their order
        np.testing.assert_allclose(a_mat.toarray(), ref_a, rtol=1e-15, atol=1e-15 * np.abs(ref_a).max())
        np.testing.assert_allclose(source, ref_s, rtol=1e-15, atol=0)
    # the same pattern serves other fluxes (the kept pattern is only the places)
    a2, _ = upwind_advection_operator(mesh, -mdot, cp, contact, bflux, held, pattern)
    np.testing.assert_allclose(a2.toarray(), _dense(mesh, -mdot, cp, contact, bflux, held)[0], rtol=1e-15,
                               atol=1e-15 * np.abs(ref_a).max())
