r"""A two-level linear solve for pore networks of strongly contrasting conductances.

With contact channels of a small residual aperture h0 next to face channels (conductances
:math:`\propto h^3`: 1e12 apart at h0 = 10 nm), the network is clusters of pores joined strongly
within (face channels) and weakly between (contact channels). The weighted Laplacian then has
near-null vectors, the cluster indicators, with eigenvalues ~1e-17 of the largest: a direct LU
returns pressures off by the cluster level (seen: -3e5 Pa in a problem held between 1e5 and 2e5).
The cure is the coarse space of those clusters (as in aggregation multigrid and deflation):

1. fine step :math:`x \leftarrow x + L^{-1} r` (sparse LU, symmetrically Jacobi-scaled), exact
   within the clusters;
2. coarse step :math:`x \leftarrow x + Z A_c^{-1} Z^T r` with Z the cluster indicators and
   :math:`A_c` assembled from the weak channels between clusters and the held faces only (never as
   :math:`Z^T L Z`, whose strong terms cancel only to round-off of the size of the weak ones);

with the residual :math:`r = b - L x` always summed in flux form (differences of pressures first).
Coarse, fine, coarse per sweep, until the update is below the tolerance.
"""

from __future__ import annotations

import numpy as np
from scipy import sparse
from scipy.sparse.csgraph import connected_components
from scipy.sparse.linalg import splu

__all__ = ["network_residual", "two_level_solve"]


def network_residual(n, i, j, g, held_vp, held_g, held_pressure, source, x):
    r"""Mass balance residual :math:`b - L x` of every pore (V,) [kg/s] in flux form:
    ``source`` minus the outflows :math:`g (x_i - x_j)` through the channels and
    :math:`g_b (x_i - P_b)` through the held faces."""
    f = g * (x[i] - x[j])
    fb = held_g * (x[held_vp] - held_pressure)
    return source - (np.bincount(i, f, n) - np.bincount(j, f, n) + np.bincount(held_vp, fb, n))


def two_level_solve(n, i, j, g, strong, held_vp, held_g, held_pressure, source, x0, active,
                    tolerance: float = 1e-12, max_sweeps: int = 20):
    """Pressures (V,) [Pa] solving the steady network balance on the ``active`` pores (the others
    keep ``x0``), by the two-level iteration of the module docstring; ``strong`` (C,) marks the
    channels that make the clusters. Returns ``(x, sweeps)``."""
    x = np.array(x0, dtype=np.float64)
    fixed = ~active
    keep = active[i] & active[j]
    ii, jj, gg = i[keep], j[keep], g[keep]
    hk = active[held_vp]
    hv, hg, hp = held_vp[hk], held_g[hk], held_pressure[hk]
    diag = np.bincount(ii, gg, n) + np.bincount(jj, gg, n) + np.bincount(hv, hg, n) + fixed
    L = sparse.csc_matrix((np.concatenate([-gg, -gg, diag]), (np.concatenate([ii, jj, np.arange(n)]),
                                                              np.concatenate([jj, ii, np.arange(n)]))), shape=(n, n))
    d = 1.0 / np.sqrt(diag)
    D = sparse.diags(d, format="csc")
    fine = splu((D @ L @ D).tocsc(), permc_spec="MMD_AT_PLUS_A", options={"SymmetricMode": True})
    st = strong[keep] & (gg > 0.0)
    n_clusters, label = connected_components(sparse.coo_matrix((np.ones(int(st.sum())), (ii[st], jj[st])), shape=(n, n)),
                                             directed=False)
    weak = ~st
    a, b, w = label[ii[weak]], label[jj[weak]], gg[weak]
    cross = a != b
    a, b, w = a[cross], b[cross], w[cross]
    cdiag = np.bincount(a, w, n_clusters) + np.bincount(b, w, n_clusters) + np.bincount(label[hv], hg, n_clusters)
    cdiag = cdiag + np.bincount(label[fixed], minlength=n_clusters)  # clusters of fixed pores: identity
    Ac = sparse.csc_matrix((np.concatenate([-w, -w, cdiag]), (np.concatenate([a, b, np.arange(n_clusters)]),
                                                             np.concatenate([b, a, np.arange(n_clusters)]))),
                           shape=(n_clusters, n_clusters))
    cd = 1.0 / np.sqrt(np.where(cdiag > 0, cdiag, 1.0))
    Ac = Ac + sparse.diags(np.where(cdiag > 0, 0.0, 1.0))
    Cd = sparse.diags(cd, format="csc")
    coarse = splu((Cd @ Ac @ Cd).tocsc())

    def residual(x):
        return np.where(active, network_residual(n, ii, jj, gg, hv, hg, hp, source, x), 0.0)

    def coarse_step(x):
        r = np.bincount(label, residual(x), n_clusters)
        return x + (cd * coarse.solve(cd * r))[label]

    scale = max(float(np.max(np.abs(x0))), float(np.max(np.abs(held_pressure), initial=0.0)), 1.0)
    for sweep in range(1, max_sweeps + 1):
        start = x.copy()
        x = coarse_step(x)
        x = x + d * fine.solve(d * residual(x))
        x = coarse_step(x)
        if float(np.max(np.abs(x - start))) <= tolerance * scale:
            break
    x[fixed] = np.asarray(x0)[fixed]
    return x, sweep
