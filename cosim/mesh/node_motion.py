"""Where the nodes of the moving mesh are, in one compiled pass over the nodes (:meth:`SharedMesh.node_positions`).

A node riding on sphere ``p`` is at

.. math::

    x = c_p + R(q_p) \\, \\frac{r_p}{r_{0,p}} \\, o

with ``c_p`` the sphere's centre [m], ``R(q_p)`` the rotation of its unit quaternion ``(w, x, y, z)``
(normalised first), ``r_p / r_{0,p}`` the radius now over the radius the offsets were taken at, and
``o`` the node's offset in the body frame [m]; a box node (``p = -1``) stays. The arithmetic is that of
the numpy form it replaces (``scipy.spatial.transform.Rotation.from_quat(q, scalar_first=True).as_matrix()``
then ``np.einsum("nij,nj->ni", R, o)``), operation for operation: the quaternion divided by its norm
``sqrt(x² + y² + z² + w²)``, scipy's matrix entries, and each row's three products summed as numpy's
einsum sums them here, ``(R_i0 o_0 + R_i2 o_2) + R_i1 o_1``; so the nodes are the same to the bit on
this machine (checked against the numpy form on 10^5 random nodes, and a coupled run, BENCHMARKS.md).
"""

from __future__ import annotations

import numpy as np
from numba import njit

_NONE1, _NONE2 = np.zeros(0), np.zeros((0, 4))


@njit(cache=True)
def _ride(nodes, node_particle, node_offset, positions, q, radii, radii0, scale, rotate):
    """The nodes at the spheres' state; ``(nodes, 0)``, or ``(nodes, 1)`` for a particle index beyond the
    given arrays, ``(nodes, 2)`` for a zero quaternion (the caller raises)."""
    out = nodes.copy()
    n_particles = positions.shape[0]
    for n in range(nodes.shape[0]):
        p = node_particle[n]
        if p < 0:
            continue
        if p >= n_particles or (scale and (p >= radii.shape[0] or p >= radii0.shape[0])) or (rotate and p >= q.shape[0]):
            return out, 1
        o0 = node_offset[n, 0]
        o1 = node_offset[n, 1]
        o2 = node_offset[n, 2]
        if scale:
            s = radii[p] / radii0[p]
            o0 = o0 * s
            o1 = o1 * s
            o2 = o2 * s
        if rotate:
            w = q[p, 0]
            x = q[p, 1]
            y = q[p, 2]
            z = q[p, 3]
            norm = np.sqrt(x * x + y * y + z * z + w * w)
            if norm == 0.0:
                return out, 2
            x = x / norm
            y = y / norm
            z = z / norm
            w = w / norm
            x2, y2, z2, w2 = x * x, y * y, z * z, w * w
            xy, zw, xz, yw, yz, xw = x * y, z * w, x * z, y * w, y * z, x * w
            m00, m01, m02 = x2 - y2 - z2 + w2, 2 * (xy - zw), 2 * (xz + yw)
            m10, m11, m12 = 2 * (xy + zw), -x2 + y2 - z2 + w2, 2 * (yz - xw)
            m20, m21, m22 = 2 * (xz - yw), 2 * (yz + xw), -x2 - y2 + z2 + w2
            r0 = (m00 * o0 + m02 * o2) + m01 * o1
            r1 = (m10 * o0 + m12 * o2) + m11 * o1
            r2 = (m20 * o0 + m22 * o2) + m21 * o1
            o0, o1, o2 = r0, r1, r2
        out[n, 0] = positions[p, 0] + o0
        out[n, 1] = positions[p, 1] + o1
        out[n, 2] = positions[p, 2] + o2
    return out, 0


def riding_nodes(nodes, node_particle, node_offset, positions, orientations=None, radii=None, radii0=None) -> np.ndarray:
    """The nodes (N, 3) [m] when the spheres are at ``positions`` (P, 3) [m], turned by ``orientations``
    (P, 4) (w, x, y, z) and of ``radii`` (P,) [m] against ``radii0`` (P,) [m] (module docstring); a
    missing ``orientations`` does not turn, a missing ``radii`` or ``radii0`` does not scale."""
    scale = radii is not None and radii0 is not None
    rotate = orientations is not None
    out, error = _ride(np.asarray(nodes, dtype=np.float64), np.asarray(node_particle, dtype=np.int64),
                       np.asarray(node_offset, dtype=np.float64), np.asarray(positions, dtype=np.float64).reshape(-1, 3),
                       np.asarray(orientations, dtype=np.float64).reshape(-1, 4) if rotate else _NONE2,
                       np.asarray(radii, dtype=np.float64).ravel() if scale else _NONE1,
                       np.asarray(radii0, dtype=np.float64).ravel() if scale else _NONE1, scale, rotate)
    if error == 1:
        raise IndexError(f"a node rides on particle {int(np.max(node_particle))} but the particle arrays have "
                         f"{len(np.asarray(positions).reshape(-1, 3))} rows")
    if error == 2:
        raise ValueError("Found zero norm quaternions in `quat`.")
    return out
