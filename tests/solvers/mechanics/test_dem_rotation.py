"""The DEM's orientation update (numba, inside the leapfrog kernel) against scipy's Rotation.

The kernel turns each free particle's quaternion by the exact rotation of a constant spin ``w``
over ``dt``: ``q <- exp(w dt / 2) q`` (rotation vector ``w dt``, applied after ``q`` in the world
frame). scipy composes the same rotation as ``Rotation.from_rotvec(w dt) * Rotation(q)``.
"""

import numpy as np
from scipy.spatial.transform import Rotation

from solvers.mechanics.dem.kernels import integrate


def _turn(q, w, dt):
    """One leapfrog step of free particles with no force or torque: only the orientation changes."""
    n = len(q)
    q = q.copy()
    x, v, w = np.zeros((n, 3)), np.zeros((n, 3)), w.copy()
    zeros = np.zeros((n, 3))
    integrate(x, v, w, q, zeros, zeros, zeros, np.ones(n), np.ones(n), np.zeros(n, dtype=np.int8), zeros, 1.0,
              0.0, dt, x.copy())
    return q


def test_the_kernel_turns_quaternions_as_scipy_composes_rotations():
    rng = np.random.default_rng(3)
    q = rng.normal(size=(500, 4))
    q /= np.linalg.norm(q, axis=1, keepdims=True)
    w = rng.normal(scale=50.0, size=(500, 3))  # [rad/s]; with dt: turns of up to ~0.3 rad per step
    w[:5] = 0.0  # no spin: the orientation must stay as it is
    dt = 2e-3
    ours = _turn(q, w, dt)
    theirs = (Rotation.from_rotvec(w * dt) * Rotation.from_quat(q, scalar_first=True)).as_quat(scalar_first=True)
    # the kernel keeps the quaternion's sign continuous; scipy may return its negative (the same rotation)
    theirs *= np.sign(np.sum(ours * theirs, axis=1))[:, None]
    # round-off of ~10 flops on unit numbers (fastmath): 1e-14 is ~50 ulp, and a wrong sign or order
    # of the product (q exp(w dt/2) instead of exp(w dt/2) q) differs by ~0.1
    assert np.abs(ours - theirs).max() < 1e-14
    assert np.array_equal(ours[:5], q[:5])
    assert np.abs(np.linalg.norm(ours, axis=1) - 1.0).max() < 1e-15  # renormalised each step


def test_mesh_rotation_matrices_are_scipys_and_rotate_as_the_quaternion_says():
    from cosim.mesh.shared_mesh import quaternion_to_matrix

    half = np.pi / 4  # a quarter turn about z: x -> y
    r = quaternion_to_matrix(np.array([[np.cos(half), 0.0, 0.0, np.sin(half)], [1.0, 0.0, 0.0, 0.0]]))
    assert np.allclose(r[0] @ [1.0, 0.0, 0.0], [0.0, 1.0, 0.0], atol=1e-15)  # exact up to round-off of cos/sin
    assert np.array_equal(r[1], np.eye(3))
    assert quaternion_to_matrix(np.zeros((0, 4))).shape == (0, 3, 3)
