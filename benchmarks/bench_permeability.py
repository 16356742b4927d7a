"""Effective permeability of a packing's pore network against the mesh resolution, with channel
apertures from the pore gap and from the cell faces (eq. 2), and what it costs.

Run:  python benchmarks/bench_permeability.py [--resolution 16 24 48 96 192] [--seeds 3]

The specimen is the test suite's: ~180 spheres of radii 1-1.5 mm in a 10 x 10 x 20 mm box,
porosity 0.3, overlap 0.4 (tests/conftest.py). Pressure is held at zmin and zmax, the steady state
solved directly (``solve_steady``), k from Darcy's law through the mid-plane
(:func:`solvers.hydraulics.vpn.permeability.effective_permeability`). Each resolution is meshed
with ``--seeds`` orientations of the surface lattices; the table gives the mean and the standard
deviation over them, and the mesh and solve times of the last.
"""

from __future__ import annotations

import argparse
import platform
import time

import numpy as np

from cosim.mesh import build_mesh
from cosim.specimen import random_packing
from solvers.hydraulics.vpn.permeability import effective_permeability


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--resolution", type=int, nargs="+", default=[16, 24, 48, 96, 192])
    parser.add_argument("--seeds", type=int, default=3)
    parser.add_argument("--no-pore-points", action="store_true", help="mesh without points in the pore space")
    args = parser.parse_args(argv)
    specimen = random_packing([0.01, 0.01, 0.02], (0.001, 0.0015), porosity=0.3, overlap=0.4, seed=1)
    print(f"machine: {platform.machine()}, python {platform.python_version()}; {specimen.n_particles} spheres, "
          f"pore points {'off' if args.no_pore_points else 'on'}")
    print(f"{'res':>4} {'pores':>7} {'k gap [1e-9 m2]':>16} {'sd':>6} {'k face [1e-9 m2]':>17} {'sd':>6}"
          f" {'mesh [s]':>9} {'solve [s]':>10}")
    for res in args.resolution:
        k = {"gap": [], "face": []}
        for seed in range(args.seeds):
            start = time.perf_counter()
            mesh = build_mesh(specimen, res, seed=seed, pore_points=not args.no_pore_points)
            t_mesh = time.perf_counter() - start
            for aperture in k:
                start = time.perf_counter()
                k[aperture].append(effective_permeability(mesh, "z", aperture=aperture).permeability * 1e9)
                if aperture == "gap":
                    t_solve = time.perf_counter() - start
        sd = {a: np.std(v, ddof=1) if len(v) > 1 else float("nan") for a, v in k.items()}
        print(f"{res:4d} {mesh.n_vp:7d} {np.mean(k['gap']):16.3f} {sd['gap']:6.3f} {np.mean(k['face']):17.3f}"
              f" {sd['face']:6.3f} {t_mesh:9.2f} {t_solve:10.2f}", flush=True)


if __name__ == "__main__":
    main()
