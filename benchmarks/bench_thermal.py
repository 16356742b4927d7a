"""Cost of the thermal backends: per cell-step for explicit and implicit steps on structured boxes
(1e4 to 1e6 cells), and thermal.fvm vs thermal.fem at equal error on the §3 bar (eq. 11–12).

    python benchmarks/bench_thermal.py                  # up to 1e6 cells
    python benchmarks/bench_thermal.py --max-cells 2e5  # skip the largest box
    python benchmarks/bench_thermal.py --solvers-only   # only the implicit-step solver table (30k/300k/1M)
    python benchmarks/bench_thermal.py --solvers-only --boxes 55   # its 1M-cell row alone
    python benchmarks/bench_thermal.py --scene          # the step on the §3 scene mesh (28k cells) only

Timings are wall-clock, single process; ``assemble`` is the operator build (once per mesh or property
change), ``setup`` the LU factorisation (direct) and is paid once per step size.
"""

from __future__ import annotations

import argparse
import time

import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as spla

from cosim.component import BuildContext
from cosim.fields import FieldStore
from cosim.materials import Material
from cosim.mesh import SharedMesh
from solvers.thermal import create_fem, create_fvm
from solvers.thermal.fourier import bar_cooling_fourier_series
from solvers.thermal.linear_solvers import ITERATIVE_RTOL

SOLID = Material(density=2422.74, thermal_conductivity=3.357, heat_capacity=929.51)  # the §3 equivalent solid
ALPHA = 3.357 / (929.51 * 2422.74)
ENDS = {"zmin": {"kind": "temperature", "value": 293.16}, "zmax": {"kind": "temperature", "value": 293.16}}


# --- the former solver of the implicit heat steps, kept here for the comparison -------------------------

def _dot(a, b) -> float:
    # einsum's own loop, not BLAS: threaded BLAS dots on a loaded machine were measured 60x slower
    return float(np.einsum("i,i->", a, b))


def jacobi_bicgstab(a_mat, b, x0, inv_diag, rtol: float, maxiter: int = 10_000):
    """Solve ``a_mat x = b`` by BiCGSTAB (van der Vorst 1992) right-preconditioned with the diagonal
    ``inv_diag``; stops when |b - A x| <= rtol |b|. Returns ``(x, iterations)``."""
    x = np.array(x0, dtype=np.float64)
    r = b - a_mat @ x
    tol2 = (rtol * np.sqrt(_dot(b, b))) ** 2
    if _dot(r, r) <= tol2:
        return x, 0
    r_hat = r.copy()
    rho = alpha = omega = 1.0
    v = np.zeros_like(b)
    p = np.zeros_like(b)
    for iteration in range(1, maxiter + 1):
        rho_new = _dot(r_hat, r)
        if rho_new == 0.0:
            break
        beta = (rho_new / rho) * (alpha / omega)
        p = r + beta * (p - omega * v)
        p_hat = inv_diag * p
        v = a_mat @ p_hat
        alpha = rho_new / _dot(r_hat, v)
        s = r - alpha * v
        x += alpha * p_hat
        if _dot(s, s) <= tol2:
            return x, iteration
        s_hat = inv_diag * s
        t = a_mat @ s_hat
        tt = _dot(t, t)
        omega = _dot(t, s) / tt if tt > 0 else 0.0
        x += omega * s_hat
        r = s - omega * t
        rho = rho_new
        if _dot(r, r) <= tol2:
            return x, iteration
        if omega == 0.0:
            break
    raise RuntimeError(f"BiCGSTAB did not converge in {iteration} iterations")


def build(factory, mesh, options):
    comp = factory(options, BuildContext(None, [SOLID]))
    store = FieldStore(mesh.entity_sizes())
    store.set_size("particle", 1)
    t0 = time.perf_counter()
    comp.initialize(mesh, store)
    return comp, time.perf_counter() - t0


def time_steps(comp, dt, n):
    comp.step(dt)  # factorisation (direct) or first solve, not counted
    t0 = time.perf_counter()
    for _ in range(n):
        comp.step(dt)
    return (time.perf_counter() - t0) / n


def per_cell_step(max_cells: float):
    rows = []
    for n in (12, 26, 55):
        cells = 6 * n**3
        if cells > max_cells:
            rows.append((cells, "skipped (--max-cells)", "", "", "", ""))
            continue
        mesh = SharedMesh.structured_box([[0, 0, 0], [0.01, 0.01, 0.01]], (n, n, n))
        options = {"initial_temperature": 323.16, "boundary": ENDS}
        comp, assemble = build(create_fvm, mesh, {**options, "scheme": "explicit"})
        explicit = time_steps(comp, comp.max_dt(), 20 if cells < 5e5 else 5)
        limit = comp.max_dt()
        for solver in ("direct", "iterative"):
            if solver == "direct" and cells > 2e4:
                rows.append((cells, f"implicit direct", "", "", "", "skipped: 3D LU fill (100k cells: minutes)"))
                continue
            imp, _ = build(create_fvm, mesh, {**options, "scheme": "implicit", "linear_solver": solver})
            dt = 20 * limit  # a step 20x the explicit limit
            t0 = time.perf_counter()
            imp.step(dt)
            setup = time.perf_counter() - t0
            it0 = imp._scheme.iterations
            per_step = time_steps(imp, dt, 10 if cells < 5e5 else 3)
            its = (imp._scheme.iterations - it0) / (10 if cells < 5e5 else 3)
            rows.append((cells, f"implicit {solver} (dt = 20 x limit)", f"{per_step / cells * 1e9:.0f}",
                         f"{per_step * 1e3:.1f}", f"{setup:.2f}", f"{its:.0f} iterations/step" if solver == "iterative" else ""))
        rows.insert(len(rows) - 2, (cells, "explicit", f"{explicit / cells * 1e9:.0f}", f"{explicit * 1e3:.2f}",
                                    f"{assemble:.2f}", f"max_dt {limit:.3g} s"))
        fem, fem_setup = build(create_fem, mesh, {**options, "scheme": "explicit"})
        fem_step = time_steps(fem, fem.max_dt(), 20 if cells < 5e5 else 5)
        rows.append((cells, "fem explicit (per cell)", f"{fem_step / cells * 1e9:.0f}", f"{fem_step * 1e3:.2f}",
                     f"{fem_setup:.2f}", f"{len(mesh.nodes)} nodes, max_dt {fem.max_dt():.3g} s"))
    print("\nCost per cell-step, thermal on structured boxes (Kuhn tetrahedra, non-orthogonal correction on)")
    print(f"{'cells':>9}  {'step':<36} {'ns/cell-step':>13} {'ms/step':>9} {'setup s':>8}  note")
    for r in rows:
        print(f"{r[0]:>9}  {r[1]:<36} {r[2]:>13} {r[3]:>9} {r[4]:>8}  {r[5]}")


def equal_error():
    print("\nfvm vs fem on the bar (10 x 10 x 100 mm, cubes, Crank-Nicolson dt = 0.5 s, 100 s), max error vs eq. 11-12")
    print(f"{'backend':<8} {'nz':>4} {'cells':>7} {'unknowns':>9} {'error K':>10} {'wall s':>8}")
    results = {"fvm": [], "fem": []}
    for nz in (20, 40, 60, 80):
        nc = nz // 10
        mesh = SharedMesh.structured_box([[0, 0, 0], [0.01, 0.01, 0.1]], (nc, nc, nz))
        ref = bar_cooling_fourier_series(mesh.centroids[:, 2], 100.0, 0.1, 323.16, 293.16, ALPHA)
        for name, factory in (("fvm", create_fvm), ("fem", create_fem)):
            t0 = time.perf_counter()
            comp, _ = build(factory, mesh, {"scheme": "crank_nicolson", "initial_temperature": 323.16, "boundary": ENDS})
            for _ in range(200):
                comp.step(0.5)
            wall = time.perf_counter() - t0
            err = float(np.abs(comp.cell_temperature() - ref).max())
            unknowns = mesh.n_cells if name == "fvm" else len(mesh.nodes)
            results[name].append((err, wall))
            print(f"{name:<8} {nz:>4} {mesh.n_cells:>7} {unknowns:>9} {err:>10.4f} {wall:>8.2f}")
    for target in (0.05, 0.01):
        costs = {}
        for name, res in results.items():
            e, w = np.array(res).T
            slope, icpt = np.polyfit(np.log(e), np.log(w), 1)  # wall time as a power of the error
            costs[name] = np.exp(icpt + slope * np.log(target))
        print(f"at {target} K: fvm {costs['fvm']:.2f} s, fem {costs['fem']:.2f} s (log-log fit of wall time vs error)")


def implicit_step_solvers(max_cells: float, sizes=(17, 37, 55)):
    """The backward-Euler step (dt = 20 x the explicit limit) at 30k, 300k and 1M cells: the former
    Jacobi-BiCGSTAB and LU against the AMG-preconditioned Krylov solves, with the linear and the
    monotone (two solves per step) correction."""
    print("\nImplicit step (backward Euler, dt = 20 x explicit limit) on structured boxes, by linear solver")
    print(f"{'cells':>9}  {'solver':<46} {'ms/step':>9} {'setup s':>8} {'iter/step':>9}")
    options = {"initial_temperature": 323.16, "boundary": ENDS}
    for n in sizes:
        cells = 6 * n**3
        if cells > max_cells:
            print(f"{cells:>9}  skipped (--max-cells)")
            continue
        mesh = SharedMesh.structured_box([[0, 0, 0], [0.01, 0.01, 0.01]], (n, n, n))
        explicit, _ = build(create_fvm, mesh, {**options, "scheme": "explicit", "correction_limiter": "none"})
        dt = 20 * explicit.max_dt()
        scheme = explicit._scheme
        lhs = (sp.diags(scheme.capacity / dt) + scheme.k_mat).tocsr()
        rhs = scheme.capacity / dt * explicit.u + scheme.source
        del explicit
        # the former iterative path: Jacobi-preconditioned BiCGSTAB on the corrected matrix
        t0 = time.perf_counter()
        _, its = jacobi_bicgstab(lhs, rhs, rhs * dt / scheme.capacity, 1.0 / lhs.diagonal(), ITERATIVE_RTOL)
        print(f"{cells:>9}  {'BiCGSTAB + Jacobi (former), linear correction':<46} {(time.perf_counter() - t0) * 1e3:>9.0f} "
              f"{0.0:>8.2f} {its:>9}")
        if cells <= 4e4:
            t0 = time.perf_counter()
            lu = spla.splu(sp.csc_matrix(lhs))
            setup = time.perf_counter() - t0
            t0 = time.perf_counter()
            lu.solve(rhs)
            print(f"{cells:>9}  {'sparse LU (SuperLU), linear correction':<46} {(time.perf_counter() - t0) * 1e3:>9.0f} "
                  f"{setup:>8.2f} {'':>9}")
        else:
            print(f"{cells:>9}  {'sparse LU (SuperLU)':<46} {'skipped: 3D LU fill (minutes, GBs)':>28}")
        del lhs
        for label, extra in (("AMG + Krylov, linear correction", {"correction_limiter": "none"}),
                             ("AMG + Krylov, monotone correction (2 solves)", {})):
            comp, _ = build(create_fvm, mesh, {**options, "scheme": "implicit", "linear_solver": "iterative", **extra})
            t0 = time.perf_counter()
            comp.step(dt)  # builds the hierarchies
            setup = time.perf_counter() - t0
            it0 = comp._scheme.iterations
            steps = 5 if cells < 5e5 else 2
            per_step = time_steps(comp, dt, steps)
            its = (comp._scheme.iterations - it0) / (steps + 1)
            print(f"{cells:>9}  {label:<46} {per_step * 1e3:>9.0f} {setup:>8.2f} {its:>9.1f}")
            del comp


def scene_step(steps: int = 20):
    """The thermal step on the §3 scene's mesh (scenarios/heat_diffusion_bar.toml: 28,484 cells, backward
    Euler, dt = 1 s): fixed properties (the heat scene), and with the pore water's density changed by
    1e-4 each step (as in the coupled scenes: the step matrix changes every step), CPU and wall time per
    step after the first (which factorises), for the monotone and the linear correction."""
    from cosim.mesh import build_mesh
    from cosim.specimen import random_packing
    from scenarios.heat_diffusion_bar import BAR_SIZE, RADIUS_RANGE, WATER

    spec = random_packing(list(BAR_SIZE), RADIUS_RANGE, porosity=0.10, overlap=0.6, cut=True, seed=1)
    mesh = build_mesh(spec, 24, seed=1)
    solid = Material(thermal_conductivity=3.66333, heat_capacity=568.344, density=2580.822)  # the scene's
    print(f"\nThermal step on the §3 scene mesh ({mesh.n_cells} cells), backward Euler, dt = 1 s, {steps} steps")
    print(f"{'correction':<10} {'properties':<26} {'first step cpu s':>16} {'cpu ms/step':>12} {'wall ms/step':>13} "
          f"{'LU':>3} {'reuses':>6}")
    for limiter in ("monotone", "none"):
        for changing in (False, True):
            options = {"scheme": "implicit", "initial_temperature": 323.16, "advection": False, "fluid": dict(WATER),
                       "fluid_from_hydraulics": changing, "correction_limiter": limiter,
                       "boundary": {"zmin": {"kind": "temperature", "value": 293.16},
                                    "zmax": {"kind": "temperature", "value": 293.16}}}
            comp = create_fvm(options, BuildContext(spec, [solid]))
            store = FieldStore(mesh.entity_sizes())
            store.set_size("particle", spec.n_particles)
            density = WATER["density"]
            if changing:
                store["vp.liquid_fraction"] = np.ones(mesh.n_vp)
                store["vp.gas_density"] = np.full(mesh.n_vp, 1.2)
                store["vp.liquid_density"] = np.full(mesh.n_vp, density)
            comp.initialize(mesh, store)
            c0 = time.process_time()
            comp.step(1.0)
            first = time.process_time() - c0
            c0, t0 = time.process_time(), time.perf_counter()
            for _ in range(steps):
                if changing:
                    density *= 1.0 + 1e-4
                    store["vp.liquid_density"] = np.full(mesh.n_vp, density)
                    comp.receive(store)
                comp.step(1.0)
            cpu, wall = (time.process_time() - c0) / steps, (time.perf_counter() - t0) / steps
            label = "pore water density +1e-4/step" if changing else "fixed"
            print(f"{limiter:<10} {label:<26} {first:>16.2f} {cpu * 1e3:>12.0f} {wall * 1e3:>13.0f} "
                  f"{comp.factorizations:>3} {comp._scheme.solver.reuses + comp._scheme.low_solver.reuses:>6}", flush=True)


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--max-cells", type=float, default=1.1e6)
    parser.add_argument("--skip-bar", action="store_true")
    parser.add_argument("--solvers-only", action="store_true")
    parser.add_argument("--scene", action="store_true", help="only the step on the §3 scene mesh")
    parser.add_argument("--boxes", type=int, nargs="+", default=[17, 37, 55],
                        help="solver table: boxes of n^3 hexahedra (6 n^3 cells); default 17 37 55 (30k, 300k, 1M)")
    args = parser.parse_args(argv)
    if args.scene:
        scene_step()
        return
    implicit_step_solvers(args.max_cells, args.boxes)
    if args.solvers_only:
        return
    per_cell_step(args.max_cells)
    if not args.skip_bar:
        equal_error()


if __name__ == "__main__":
    main()
