"""The floor of one YADE-like coupled step: the irreducible kernels timed alone, against the target.

    python benchmarks/bench_step_floor.py [--sizes 2000 9000] [--repeats 7]

The scene is the coupled benchmark's (``benchmarks/bench_coupled.py``: resolution 4, no pore points,
the virtual-work pressure force, the two-point heat flux; one DEM step per macro step, flow and heat
at every step). After a few coupled steps, the systems a step solves are captured and each kernel
a per-step coupled solve cannot do without is timed alone, best of ``--repeats`` (CPU time, single
thread):

- **DEM**: the mechanics component's step of one DEM step (its compiled force and motion passes);
- **mesh motion**: the coupler's move of the shared mesh with the particles;
- **network, one triangular-solve pair**: one forward and backward substitution with the kept LU
  factors of the pore network's Newton matrix (in its METIS nested-dissection order): the least an
  exact solve of the step's pressures costs once factorised (the refinement of a step takes 3 of
  them, module docstring of :mod:`solvers.hydraulics.vpn.newton_lu`);
- **network, iterative**: what a solve without factors would take to the Newton's own pressure
  tolerance: conjugate gradients on the unit-diagonal (Jacobi-scaled) matrix, and with pyamg's
  classical (Ruge-Stuben) AMG as its preconditioner, their iterations and time. The scaled matrix's
  off-diagonal entries span 0 to 1 (contact channels 1e-12 times weaker than face channels): both
  stall far above the tolerance, so the pressures need the factors;
- **heat, one solve**: the thermal component's own solve of its step system (Jacobi on the rows whose
  diagonal dominates, the kept LU of the rest, :mod:`solvers.thermal.split_solve`).

- **heat, explicit**: the products with the heat operator that forward Euler needs to cover the DEM
  step stably (sub-steps ``ceil(dt max_i K_ii / C_i)``, from the step matrix's rows).

The floor is the sum of the DEM, the mesh motion, one pair and the heat's solve (or its explicit
products): no assembly, no advection, no fluxes, no exchange. The target is a fifth of YADE 2023.02a's FlowEngine +
ThermalEngine step on this machine class (17.5 ms at 2k spheres, 122 ms at 9k).
"""

from __future__ import annotations

import argparse
import os
import sys
import time

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")  # before numpy: single-threaded, as the peer's figures

import numpy as np  # noqa: E402
import scipy.sparse as sp  # noqa: E402
import scipy.sparse.linalg as sla  # noqa: E402

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
import bench_coupled as bc  # noqa: E402

YADE_MS = {2_000: 17.5, 9_000: 122.0}  # ms per step, bench_coupled.py's module docstring
TARGET_FACTOR = 5.0  # the "at least 5x faster per step"
WARM_STEPS = 4


def best_cpu(fn, repeats):
    """The least CPU time of ``repeats`` calls of ``fn`` [s]."""
    best = np.inf
    for _ in range(repeats):
        t = time.process_time()
        fn()
        best = min(best, time.process_time() - t)
    return best


def krylov(B, c, x_ref, tolerance, preconditioner=None, maxiter=3000):
    """``(iterations, seconds, error)`` of CG on ``B y = c`` until the error of y against ``x_ref`` is
    within ``tolerance`` in every entry (checked at every iteration: the iterations to that accuracy,
    not to a residual norm), or ``maxiter``."""
    count, reached = [0], [None]

    def callback(y):
        count[0] += 1
        if reached[0] is None and np.max(np.abs(y - x_ref) / tolerance) <= 1.0:
            reached[0] = count[0]

    t = time.process_time()
    y, _ = sla.cg(B, c, rtol=1e-15, maxiter=maxiter, M=preconditioner, callback=callback)
    seconds = time.process_time() - t
    n = reached[0] if reached[0] is not None else count[0]
    return n, seconds * n / max(count[0], 1), float(np.max(np.abs(y - x_ref) / tolerance)), reached[0] is not None


def measure(target, repeats):
    bc.THERMAL.update({"nonorthogonal_correction": False})
    bc.HYDRAULICS.update({"pressure_force": "volume_work"})
    run, coupler, comps = bc.coupled(bc.SIZES[target], 4, False, 1)
    mech, hyd, th = comps["mechanics"], comps["hydraulics"], comps["thermal"]
    captured = {}
    net_solve, heat_solve = hyd._solver.solve, th.solver.solve

    def grab_net(J, R, pattern, tolerance=None, recycle=False):
        captured["net"] = (J, R.copy(), tolerance)
        return net_solve(J, R, pattern, tolerance, recycle)

    def grab_heat(a_mat, b, x0):
        captured["heat"] = (a_mat.copy(), b.copy(), None if x0 is None else x0.copy())
        return heat_solve(a_mat, b, x0)

    hyd._solver.solve, th.solver.solve = grab_net, grab_heat
    for _ in range(WARM_STEPS):
        coupler.advance()
    hyd._solver.solve, th.solver.solve = net_solve, heat_solve
    dt = coupler.dt
    out = {"spheres": run.specimen.n_particles, "cells": run.mesh.n_cells, "pores": run.mesh.n_vp}

    state = mech.save_state()
    out["dem"] = best_cpu(lambda: (mech.restore_state(state), mech.step(dt)), repeats)
    mech.restore_state(state)
    out["mesh"] = best_cpu(lambda: coupler._move_mesh(dt), repeats)

    J, R, tolerance = captured["net"]
    f = hyd._solver._factors
    c = f.scale * R
    out["pair"] = best_cpu(lambda: f.solve(c), repeats)
    B = f.matrix
    out["matvec"] = best_cpu(lambda: B @ c, repeats)
    x_ref = sla.spsolve(sp.csc_matrix(B), c)
    tol = tolerance / f.scale  # the Newton's pressure tolerance, in the scaled unknowns
    out["cg"] = krylov(B, c, x_ref, tol)
    import pyamg

    t = time.process_time()
    ml = pyamg.ruge_stuben_solver(sp.csr_matrix(B))  # (classical AMG: fewer iterations than smoothed aggregation here)
    out["amg_setup"] = time.process_time() - t
    out["amg"] = krylov(B, c, x_ref, tol, preconditioner=ml.aspreconditioner(cycle="V"), maxiter=300)

    a_mat, b, x0 = captured["heat"]
    out["heat"] = best_cpu(lambda: th.solver.solve(a_mat, b, x0), repeats)
    out["heat_rows"] = a_mat.shape[0]
    # explicit heat instead: forward Euler is stable to dt_ex = min_i C_i / K_ii (Gershgorin, K's rows summing
    # to zero); with rho_i = sum_j!=i |A_ij| / A_ii of A = C/dt + K, K_ii dt / C_i = rho_i / (1 - rho_i)
    from solvers.thermal.split_solve import row_contraction

    rho = row_contraction(a_mat)
    out["explicit_substeps"] = int(np.ceil(np.max(rho / (1.0 - rho))))
    x = np.ones(a_mat.shape[0])
    out["heat_product"] = best_cpu(lambda: a_mat @ x, repeats)
    return out


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--sizes", type=int, nargs="+", default=[2_000], choices=sorted(bc.SIZES))
    p.add_argument("--repeats", type=int, default=7)
    args = p.parse_args(argv)
    for target in args.sizes:
        m = measure(target, args.repeats)
        ms = {k: 1e3 * m[k] for k in ("dem", "mesh", "pair", "matvec", "heat", "amg_setup")}
        ms["heat_product"] = 1e3 * m["heat_product"]
        explicit = m["explicit_substeps"] * ms["heat_product"]
        floor = ms["dem"] + ms["mesh"] + ms["pair"] + ms["heat"]
        floor_explicit = ms["dem"] + ms["mesh"] + ms["pair"] + explicit
        goal = YADE_MS[target] / TARGET_FACTOR
        print(f"\n{m['spheres']} spheres, {m['cells']} cells, {m['pores']} pores (CPU, best of {args.repeats})")
        print(f"| kernel | ms |\n|---|---|")
        print(f"| DEM step (mechanics component) | {ms['dem']:.3f} |")
        print(f"| mesh motion (coupler) | {ms['mesh']:.3f} |")
        print(f"| network: one triangular-solve pair (kept LU) | {ms['pair']:.3f} |")
        print(f"| network: one product with its matrix | {ms['matvec']:.3f} |")
        for name in ("cg", "amg"):
            n, s, err, ok = m[name]
            label = "CG, Jacobi-scaled" if name == "cg" else f"CG + classical (Ruge-Stuben) AMG (setup {ms['amg_setup']:.1f} ms)"
            state = f"{n} iterations" if ok else f"not within the tolerance after {n} iterations ({err:.3g} x it)"
            print(f"| network: {label} to the Newton tolerance | {1e3 * s:.2f} ({state}) |")
        print(f"| heat: the component's solve of its step ({m['heat_rows']} rows) | {ms['heat']:.3f} |")
        print(f"| heat, explicit instead: {m['explicit_substeps']} stable sub-steps of one product ({ms['heat_product']:.3f} ms) | "
              f"{explicit:.3f} |")
        print(f"| **floor: DEM + mesh + one pair + heat solve** | **{floor:.2f}** |")
        print(f"| **floor with the explicit heat** | **{floor_explicit:.2f}** |")
        print(f"| target: YADE's {YADE_MS[target]:g} ms / {TARGET_FACTOR:g} | {goal:.2f} |")


if __name__ == "__main__":
    main()
