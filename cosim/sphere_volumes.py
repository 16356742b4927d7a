"""Volumes of unions of spheres: lens volumes, pairwise inclusion-exclusion, quasi-random and
Monte Carlo estimates, and neighbour pairs (pure array functions, SI units)."""

from __future__ import annotations

import functools
import itertools

import numpy as np
from scipy.spatial import cKDTree


def sphere_volume(r):
    """:math:`V = 4/3 \\pi r^3` [m^3]."""
    return 4.0 / 3.0 * np.pi * np.asarray(r) ** 3


def lens_volume(ra, rb, d):
    """Volume of the intersection of two spheres of radii ``ra``, ``rb`` at centre distance ``d`` [m^3].

    .. math:: V = \\pi (r_a + r_b - d)^2 (d^2 + 2 d r_b - 3 r_b^2 + 2 d r_a + 6 r_a r_b - 3 r_a^2) / (12 d)

    zero for ``d >= ra + rb``, the smaller sphere for ``d <= |ra - rb|``.
    """
    ra, rb, d = np.broadcast_arrays(*(np.asarray(x, dtype=np.float64) for x in (ra, rb, d)))
    out = np.zeros(ra.shape)
    part = (d < ra + rb) & (d > np.abs(ra - rb))
    a, b, dd = ra[part], rb[part], d[part]
    out[part] = np.pi * (a + b - dd) ** 2 * (dd**2 + 2 * dd * b - 3 * b**2 + 2 * dd * a + 6 * a * b - 3 * a**2) / (12 * dd)
    inside = d <= np.abs(ra - rb)
    out[inside] = sphere_volume(np.minimum(ra, rb)[inside])
    return out


def overlapping_pairs(positions, radii, factor: float = 1.0) -> np.ndarray:
    """Index pairs ``(i, j)``, ``i < j``, with ``|xi - xj| < factor (ri + rj)``, as an (K, 2) array."""
    if len(radii) < 2:
        return np.zeros((0, 2), dtype=np.int64)
    tree = cKDTree(positions)
    pairs = tree.query_pairs(2.0 * factor * float(np.max(radii)), output_type="ndarray")
    if len(pairs) == 0:
        return pairs.reshape(0, 2).astype(np.int64)
    d = np.linalg.norm(positions[pairs[:, 0]] - positions[pairs[:, 1]], axis=1)
    keep = d < factor * (radii[pairs[:, 0]] + radii[pairs[:, 1]])
    return pairs[keep].astype(np.int64)


def union_volume_pairwise(positions, radii) -> float:
    """Union volume of spheres as the sum of volumes minus pairwise lens volumes [m^3].

    Exact when no point lies in three spheres (true for mildly overlapping packings).
    """
    pairs = overlapping_pairs(positions, radii)
    total = float(np.sum(sphere_volume(radii)))
    if len(pairs):
        d = np.linalg.norm(positions[pairs[:, 0]] - positions[pairs[:, 1]], axis=1)
        total -= float(np.sum(lens_volume(radii[pairs[:, 0]], radii[pairs[:, 1]], d)))
    return total


#: up to this overlap (fraction of the smaller radius) three spheres rarely share a point and the
#: pairwise formula is exact to ~0.2% (checked against Monte Carlo in the tests); beyond, sample
PAIRWISE_OVERLAP_LIMIT = 0.5


@functools.lru_cache(maxsize=4)
def _sobol_points(box: tuple, n_points: int) -> cKDTree:
    """The k-d tree of the scrambled Sobol points (n_points, 3) in ``box`` (its 6 corner values) [m]:
    the same points at every call, so the porosity iteration of a packing (~100 calls) builds it once."""
    from scipy.stats import qmc

    lo, hi = np.asarray(box[:3]), np.asarray(box[3:])
    u = qmc.Sobol(3, scramble=True, seed=12345).random(n_points)
    return cKDTree(lo + u * (hi - lo))


def union_volume_quasi_random(positions, radii, box, n_points: int = 2**17) -> float:
    """Union volume of spheres inside ``box`` from a scrambled Sobol point set [m^3] (deterministic;
    relative error ~1e-3 at the default size): :math:`V_{box}` times the share of the points within
    :math:`|x - x_i| \\le r_i` of some sphere i (found from each sphere, over a k-d tree of the points)."""
    box = np.asarray(box, dtype=np.float64).reshape(2, 3)
    volume = float(np.prod(box[1] - box[0]))
    if len(radii) == 0:
        return 0.0
    tree = _sobol_points(tuple(float(v) for v in box.ravel()), int(n_points))
    hits = tree.query_ball_point(np.asarray(positions, dtype=np.float64), np.asarray(radii, dtype=np.float64),
                                 return_sorted=False)
    inside = np.zeros(tree.n, dtype=bool)
    inside[np.fromiter(itertools.chain.from_iterable(hits), dtype=np.int64)] = True
    return volume * float(np.count_nonzero(inside)) / tree.n


def union_volume(positions, radii, box, n_points: int = 2**17) -> float:
    """Union volume of spheres inside ``box`` [m^3]: the pairwise formula where all spheres lie in
    the box and no pair overlaps by more than :data:`PAIRWISE_OVERLAP_LIMIT` of its smaller radius,
    else quasi-random sampling."""
    box = np.asarray(box, dtype=np.float64).reshape(2, 3)
    if np.any(positions - radii[:, None] < box[0]) or np.any(positions + radii[:, None] > box[1]):
        return union_volume_quasi_random(positions, radii, box, n_points)  # spheres cut by the box faces
    pairs = overlapping_pairs(positions, radii)
    if len(pairs):
        d = np.linalg.norm(positions[pairs[:, 0]] - positions[pairs[:, 1]], axis=1)
        ri, rj = radii[pairs[:, 0]], radii[pairs[:, 1]]
        if np.max((ri + rj - d) / np.minimum(ri, rj)) > PAIRWISE_OVERLAP_LIMIT:
            return union_volume_quasi_random(positions, radii, box, n_points)
    return union_volume_pairwise(positions, radii)


def union_volume_monte_carlo(positions, radii, box, n_samples: int = 1_000_000, seed: int = 0) -> tuple[float, float]:
    """Monte Carlo estimate of the volume of the union of spheres inside ``box`` and its standard error [m^3]."""
    box = np.asarray(box, dtype=np.float64).reshape(2, 3)
    rng = np.random.default_rng(seed)
    tree = cKDTree(positions)
    rmax = float(np.max(radii))
    hits = 0
    chunk = 200_000
    for start in range(0, n_samples, chunk):
        m = min(chunk, n_samples - start)
        x = box[0] + rng.random((m, 3)) * (box[1] - box[0])
        # a sample is inside the union if it is inside its nearest-in-power-distance sphere;
        # check all spheres within rmax of the sample
        k = min(16, len(radii))
        d, idx = tree.query(x, k=list(range(1, k + 1)), distance_upper_bound=rmax)
        valid = idx < len(radii)
        r = np.where(valid, radii[np.minimum(idx, len(radii) - 1)], 0.0)
        hits += int(np.count_nonzero(np.any(valid & (d < r), axis=1)))
    vbox = float(np.prod(box[1] - box[0]))
    frac = hits / n_samples
    return vbox * frac, vbox * np.sqrt(frac * (1 - frac) / n_samples)
