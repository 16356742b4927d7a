"""The DEM's orientation update: the numba leapfrog kernel (positions, velocities, spins and
quaternions in one pass) against scipy's Rotation for the quaternions alone.

    python benchmarks/bench_dem_rotation.py

Prints microseconds per step for P particles; the numba kernel is kept if it is faster although
it does more (scipy builds two Rotation objects and composes them each step).
"""

import time

import numpy as np
from scipy.spatial.transform import Rotation

from solvers.mechanics.dem.kernels import integrate


def best_of(fn, repeat=20):
    fn()  # warm-up (numba compiles here)
    times = []
    for _ in range(repeat):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return min(times)


def main():
    print(f"{'particles':>10} {'numba leapfrog [us]':>20} {'scipy quaternions only [us]':>28} {'ratio':>6}")
    rng = np.random.default_rng(0)
    for n in (1_000, 10_000, 100_000):
        q = rng.normal(size=(n, 4))
        q /= np.linalg.norm(q, axis=1, keepdims=True)
        w = rng.normal(size=(n, 3))
        x, v, zeros = np.zeros((n, 3)), np.zeros((n, 3)), np.zeros((n, 3))
        ones, dof, dt = np.ones(n), np.zeros(n, dtype=np.int8), 1e-6

        def kernel():
            integrate(x, v, w, q, zeros, zeros, zeros, ones, ones, dof, zeros, 1.0, 0.08, dt, x)

        def scipy_rotation():
            (Rotation.from_rotvec(w * dt) * Rotation.from_quat(q, scalar_first=True)).as_quat(scalar_first=True)

        a, b = best_of(kernel), best_of(scipy_rotation)
        print(f"{n:>10} {a * 1e6:>20.1f} {b * 1e6:>28.1f} {b / a:>6.1f}")


if __name__ == "__main__":
    main()
