"""Time specimen generation and shared-mesh building at 1k, 10k (and 100k) spheres; print a table.

    python benchmarks/bench_mesh.py [--sizes 1000 10000 100000] [--resolution 24]
"""

from __future__ import annotations

import argparse
import platform
import time

import numpy as np

from cosim.mesh import build_mesh
from cosim.specimen import random_packing


def box_for(n_spheres: int, r=(0.001, 0.0015), porosity=0.3):
    """A 1 x 1 x 2 bar that holds about ``n_spheres`` spheres of radii ``r`` at ``porosity``."""
    mean_v = 4 / 3 * np.pi * np.mean(np.linspace(*r, 100) ** 3)
    v = n_spheres * mean_v / (1.1 * (1 - porosity))
    a = (v / 2) ** (1 / 3)
    return [a, a, 2 * a]


def main():
    p = argparse.ArgumentParser()
    p.add_argument("--sizes", type=int, nargs="+", default=[1000, 10000])
    p.add_argument("--resolution", type=int, nargs="+", default=[16, 24])
    args = p.parse_args()
    print(f"machine: {platform.processor() or platform.machine()}, python {platform.python_version()}")
    print(f"{'spheres':>8} {'pack [s]':>9} {'res':>4} {'mesh [s]':>9} {'cells':>10} {'cells/s':>10} {'fluid':>9} {'channels':>9}")
    for n in args.sizes:
        t = time.perf_counter()
        s = random_packing(box_for(n), (0.001, 0.0015), porosity=0.3, overlap=0.4, seed=1)
        t_pack = time.perf_counter() - t
        for res in args.resolution:
            t = time.perf_counter()
            m = build_mesh(s, res)
            t_mesh = time.perf_counter() - t
            print(f"{s.n_particles:>8} {t_pack:>9.2f} {res:>4} {t_mesh:>9.2f} {m.n_cells:>10} {m.n_cells / t_mesh:>10.0f} "
                  f"{m.n_vp:>9} {m.n_channels:>9}", flush=True)
            del m


if __name__ == "__main__":
    main()
