"""Cost of the bonded DEM per bond per step, on bonded concrete-like packings of ~2,000 and ~10,000 spheres.

Run: ``python benchmarks/bench_dem.py [--steps N]``. Single-threaded numba (no ``parallel``). The
specimen is a cube from :func:`cosim.specimen.random_packing` (porosity 0.3, overlap 0.4, radii
0.5-0.8 mm), bottom layer fixed, top layer pulled at 0.01 m/s, so that bonds carry load; steps at
``max_dt``. Two figures: ``step()`` (one component step per Python call, what a coupler does) and
the kernel alone (N steps in one numba call). The peer: YADE's single-threaded bonded DEM costs
0.6-0.8 us per bond per step on such specimens (DESIGN.md §4); the target is <= 0.15.
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from cosim.fields import FieldStore
from cosim.specimen import random_packing
from solvers.mechanics.dem import DemMechanics
from solvers.mechanics.dem import kernels

SIZES = {2_000: 0.0153, 10_000: 0.0256}  # target spheres -> cube edge [m] at porosity 0.3


def build(edge):
    spec = random_packing([edge] * 3, (0.5e-3, 0.8e-3), porosity=0.3, overlap=0.4, seed=1)
    dem = DemMechanics(spec, options={"boundaries": [
        {"region": "zmin", "kind": "fixed"},
        {"region": "zmax", "kind": "velocity", "velocity": [0.0, 0.0, 0.01]}]})
    dem.initialize(None, FieldStore())
    return spec, dem


REPEATS = 5  # the best of 5 chunks: the figure of an unloaded core, robust to other processes


def time_steps(dem, steps):
    dt = dem.max_dt()
    dem.step(dt)  # compile / warm up
    best = np.inf
    for _ in range(REPEATS):
        start = time.perf_counter()
        for _ in range(steps // REPEATS):
            dem.step(dt)
        best = min(best, (time.perf_counter() - start) / (steps // REPEATS))
    return best


def time_kernel(dem, steps):
    dt = dem.max_dt()
    d = dem
    args = (d._pi, d._pj, d._state, d._u0, d._props, d._shear, d._fn, d._break_time, d._x, d._v, d._w, d._q,
            d._r, d._young, d._mass, d._inertia, d._external, d._dof, d._v_prescribed, d._x_ref, d._force, d._torque)
    # the kernel alone, no neighbour-list rebuilds (a few hundred steps move nothing by half a skin)
    kernels.advance(1, dt, 0.0, dt, 0.08, 1.0, -1.0, 1, np.inf, d._force_floor, *args)
    best = np.inf
    for _ in range(REPEATS):
        start = time.perf_counter()
        done = kernels.advance(steps // REPEATS, dt, 0.0, dt, 0.08, 1.0, -1.0, steps, np.inf, d._force_floor, *args)[0]
        best = min(best, (time.perf_counter() - start) / done)
    return best


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=500)
    args = parser.parse_args(argv)
    rows = []
    for target, edge in SIZES.items():
        spec, dem = build(edge)
        per_step = time_steps(dem, args.steps)
        per_kernel = time_kernel(dem, args.steps)
        b = len(spec.bonds)
        rows.append((spec.n_particles, b, dem.n_pairs, per_step * 1e3, per_step / b * 1e6, per_kernel / b * 1e6,
                     dem.rebuilds))
    print(f"bonded DEM, single thread, best of {REPEATS} chunks of {args.steps // REPEATS} steps (YADE: 0.6-0.8 us/bond/step; target <= 0.15)")
    print(f"{'spheres':>8} {'bonds':>8} {'pairs':>8} {'ms/step':>8} {'us/bond/step':>13} {'kernel only':>12} {'rebuilds':>9}")
    for p, b, n, ms, us, usk, rb in rows:
        print(f"{p:8d} {b:8d} {n:8d} {ms:8.3f} {us:13.4f} {usk:12.4f} {rb:9d}")


if __name__ == "__main__":
    main()
