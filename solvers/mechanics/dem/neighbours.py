"""Neighbour search for contacts that form during a run: cKDTree candidates within a Verlet skin.

Pairs that exist from the start (bonds, intact or broken, and unbonded pairs overlapping in the
initial packing) are *persistent*: they keep their reference overlap for the whole run and are
never searched for. Every other pair closer than ``ra + rb + skin`` is a *candidate*, a frictional
contact with reference overlap zero. The list is valid while no gap has closed by more than the
skin, i.e. while ``2 (max |x - x_ref| + max (r - r_ref)) < skin``.
"""

from __future__ import annotations

import numpy as np
from scipy.spatial import cKDTree


def pair_keys(i, j, n_particles: int) -> np.ndarray:
    """A unique int64 key ``i * P + j`` per pair (``i < j``)."""
    return np.asarray(i, dtype=np.int64) * np.int64(n_particles) + np.asarray(j, dtype=np.int64)


def candidate_pairs(positions, radii, skin: float, exclude_keys: np.ndarray) -> np.ndarray:
    """Pairs ``(i, j)``, ``i < j``, with gap ``|xi - xj| - ri - rj < skin`` whose keys are not in
    ``exclude_keys`` (sorted), as an (K, 2) int64 array sorted by key."""
    n = len(radii)
    if n < 2:
        return np.zeros((0, 2), dtype=np.int64)
    tree = cKDTree(positions)
    pairs = tree.query_pairs(2.0 * float(np.max(radii)) + skin, output_type="ndarray").astype(np.int64)
    if len(pairs) == 0:
        return np.zeros((0, 2), dtype=np.int64)
    pairs.sort(axis=1)
    d = np.linalg.norm(positions[pairs[:, 1]] - positions[pairs[:, 0]], axis=1)
    pairs = pairs[d - radii[pairs[:, 0]] - radii[pairs[:, 1]] < skin]
    keys = pair_keys(pairs[:, 0], pairs[:, 1], n)
    if len(exclude_keys):
        pos = np.searchsorted(exclude_keys, keys)
        pos = np.minimum(pos, len(exclude_keys) - 1)
        keep = exclude_keys[pos] != keys
        pairs, keys = pairs[keep], keys[keep]
    return pairs[np.argsort(keys, kind="stable")]


def carry_history(old_keys, old_values, new_keys, fill=0.0) -> np.ndarray:
    """Values of ``old_values`` (rows keyed by sorted ``old_keys``) moved to the rows of ``new_keys``;
    rows of new pairs get ``fill`` (the shear history of contacts that stay in the list survives)."""
    out = np.full((len(new_keys), *np.shape(old_values)[1:]), fill, dtype=np.float64)
    if len(old_keys) and len(new_keys):
        pos = np.minimum(np.searchsorted(old_keys, new_keys), len(old_keys) - 1)
        hit = old_keys[pos] == new_keys
        out[hit] = old_values[pos[hit]]
    return out
