"""The implicit two-phase VPN on the heat bar's packing mesh with the paper's §4 pore state.

Run:  python benchmarks/bench_vpn_two_phase.py [--dt 1 0.1 0.01] [--end 17] [--short-dt 0.001] [--short-end 1]
      python benchmarks/bench_vpn_two_phase.py --inflow 1e6 --dt 1 0.1 0.01 --end 3 --short-dt

Specimen and mesh of ``scenarios/heat_diffusion_bar.toml`` (608 spheres, porosity 0.10,
resolution 24); pores 80% water and 20% air (PR + Péneloux water on its liquid root, PR air) at
0.1 MPa and 323.16 K; no flow through the faces. Cooling: the prescribed pore temperature
:math:`T(z, t) = T_0 - 40\\,\\mathrm{K}\\,(t / 17\\,\\mathrm{s})\\,(2 z / L_z - 1)^2` (the ends fall 40 K in
17 s, the centre stays), received at every macro step (Lie: temperature first), so that pores at
different temperatures push fluid along the channels. Hydraulics alone: ``receive`` + ``step(dt)``
per macro step. Prints, per step size: steps, wall and CPU time (the CPU time of this process is
less disturbed by a shared machine's load), Newton iterations per step (mean, max), LU
factorisations of the pressure system ("LU p") and of the full Jacobian ("LU"), solves of the
pressure LU per step over the later steps ("solves/step"), the largest relative change of each phase's total mass in one
step, the liquid-fraction range and the pressure range at the end, and the largest pressure
difference at the end from the run with the smallest step of the same duration. The short run
(``--short-dt`` over ``--short-end``) shows the cost per step of millisecond steps. ``--inflow P``
holds liquid at P [Pa] on zmin and 0.1 MPa on zmax (the faces' fluid at 323.16 K), so liquid
flows into the parts of the network that touch zmin. ``--no-predictor`` starts every Newton from the
old masses' state instead of the predicted one (:mod:`solvers.hydraulics.vpn.implicit_two_phase_predictor`);
``--pressure-solver lu|amg|auto`` sets ``hydraulics.pressure_solver`` (the pressure solves'
preconditioner, :mod:`solvers.hydraulics.vpn.pressure_factors`); ``--save-pressure STEM`` writes each run's final pore pressures to ``STEM_<end>_<dt>.npy`` (to compare
two runs: ``--compare A.npy B.npy`` prints their largest difference).
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import numpy as np

from cosim.build import build_specimen
from cosim.fields import FieldStore
from cosim.mesh import SharedMesh, build_mesh
from cosim.scene import load_scene
from solvers.hydraulics import create_vpn_implicit

try:  # LU solves of the pressure system (a counter of the kept factor's class; absent on older code)
    from solvers.hydraulics.vpn.pressure_factors import OrderedLU
except ImportError:  # pragma: no cover
    OrderedLU = None

SCENE = Path(__file__).resolve().parents[1] / "scenarios" / "heat_diffusion_bar.toml"
T0, COOLING, DURATION = 323.16, 40.0, 17.0


def box_mesh(pores):
    """An all-fluid structured box of ~``pores`` pores (Kuhn-split 1 mm hexahedra, 6 pores each), the
    networks of ``bench_vpn.py`` (13,182 and 55,566 pores at YADE FlowEngine's sizes)."""
    k = max(1, round((pores / 6.0) ** (1 / 3)))
    return SharedMesh.structured_box([[0, 0, 0], [k * 1e-3] * 3], (k, k, k), solid=False)


def heat_bar_mesh():
    scene = load_scene(SCENE)
    specimen = build_specimen(scene)
    return build_mesh(specimen, scene.mesh.resolution, seed=scene.specimen.seed, pore_points=scene.mesh.pore_points)


def cooled_temperature(mesh, t):
    """The prescribed cell temperature at time t [K] (module docstring)."""
    z = mesh.centroids[:, 2]
    lz = mesh.box[1][2] - mesh.box[0][2]
    return T0 - COOLING * (t / DURATION) * (2.0 * (z - mesh.box[0][2]) / lz - 1.0) ** 2


def make(mesh, gamma=1.0, inflow=None, predictor=True, pressure_solver="auto"):
    boundary = {} if inflow is None else {"zmin": {"kind": "pressure", "value": inflow, "liquid_fraction": 1.0},
                                          "zmax": {"kind": "pressure", "value": 1e5}}
    comp = create_vpn_implicit({"initial_liquid_fraction": 0.8, "initial_pressure": 1e5, "initial_temperature": T0,
                                "gamma": gamma, "read_temperature": True, "boundary": boundary,
                                "pressure_solver": pressure_solver})
    fields = FieldStore(mesh.entity_sizes())
    fields.set_size("particle", max(int(mesh.cell_particle.max()) + 1, 0))
    fields["cell.temperature"] = cooled_temperature(mesh, 0.0)
    comp.initialize(mesh, fields)
    if hasattr(comp, "use_predictor"):
        comp.use_predictor = predictor
    return comp, fields


def run(mesh, dt, end=DURATION, gamma=1.0, inflow=None, predictor=True, progress=0, pressure_solver="auto"):
    comp, fields = make(mesh, gamma, inflow, predictor, pressure_solver)
    previous = comp.total_masses()
    drift = [0.0, 0.0]
    iterations = []
    solves0 = getattr(OrderedLU, "solves", None)
    t, wall, cpu = 0.0, time.perf_counter(), time.process_time()
    lo, hi = 1.0, 0.0
    while t < end * (1 - 1e-12):
        h = min(dt, end - t)
        fields["cell.temperature"] = cooled_temperature(mesh, t + h)
        comp.receive(fields)
        comp.step(h)
        t += h
        iterations.append(comp.last_newton_iterations)
        if len(iterations) == 1:  # the first step carries the first factorisation (and numba's loading)
            cpu_first = time.process_time() - cpu
            solves1 = getattr(OrderedLU, "solves", None)
        if progress and len(iterations) % progress == 0:
            print(f"  t = {t:.4g} s: {len(iterations)} steps, CPU {time.process_time() - cpu:.1f} s, Newton mean "
                  f"{np.mean(iterations):.3f} (last {progress}: {np.mean(iterations[-progress:]):.3f})", flush=True)
        now = comp.total_masses()
        drift = [max(d, abs(b - a) / a) for d, a, b in zip(drift, previous, now)]
        previous = now
        lo, hi = min(lo, comp.liquid_fraction.min()), max(hi, comp.liquid_fraction.max())
    wall, cpu = time.perf_counter() - wall, time.process_time() - cpu
    later = (cpu - cpu_first) / (len(iterations) - 1) if len(iterations) > 1 else np.nan
    # pressure LU solves per step over the later steps (NaN without the counter)
    solves = ((OrderedLU.solves - solves1) / (len(iterations) - 1)
              if solves0 is not None and len(iterations) > 1 else np.nan)
    return dict(steps=len(iterations), wall=wall, cpu=cpu, later=later, solves=solves, pressure_lu=comp.pressure_factorisations, mean_it=float(np.mean(iterations)), max_it=int(np.max(iterations)),
                factorisations=comp.factorisations, drift=drift, alpha=(lo, hi),
                pressure=(float(comp.pressure.min()), float(comp.pressure.max())), comp=comp)


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--dt", type=float, nargs="+", default=[1.0, 0.1, 0.01])
    parser.add_argument("--end", type=float, default=DURATION)
    parser.add_argument("--short-dt", type=float, nargs="*", default=[0.001])
    parser.add_argument("--short-end", type=float, default=1.0)
    parser.add_argument("--gamma", type=float, default=1.0)
    parser.add_argument("--inflow", type=float, default=None, help="liquid held at this pressure on zmin [Pa]")
    parser.add_argument("--pores", type=int, default=None,
                        help="an all-fluid structured box of about this many pores instead of the heat bar")
    parser.add_argument("--no-predictor", action="store_true", help="Newton from the old state, not the predictor")
    parser.add_argument("--save-pressure", default=None, help="save each run's final pressures to STEM_<end>_<dt>.npy")
    parser.add_argument("--pressure-solver", default="auto", choices=["lu", "amg", "auto"],
                        help="hydraulics.pressure_solver: the pressure solves' preconditioner")
    parser.add_argument("--progress", type=int, default=0, help="print CPU time and iterations every N steps")
    parser.add_argument("--compare", nargs=2, default=None, help="print the largest difference of two saved pressures")
    args = parser.parse_args()
    if args.compare:
        a, b = (np.load(f) for f in args.compare)
        print(f"largest pressure difference {np.max(np.abs(a - b)):.3g} Pa (relative {np.max(np.abs(a - b) / np.abs(b)):.3g})")
        return
    wall = time.perf_counter()
    mesh = heat_bar_mesh() if args.pores is None else box_mesh(args.pores)
    what = "heat bar packing mesh" if args.pores is None else "all-fluid box"
    print(f"{what}: {mesh.n_vp} pores, {mesh.n_channels} channels, built in {time.perf_counter() - wall:.1f} s")
    print(f"80% water, 20% air, 0.1 MPa, gamma = {args.gamma:g}; ends cooled 40 K in 17 s; "
          f"predictor {'off' if args.no_predictor else 'on'}; pressure solver {args.pressure_solver}"
          + ("" if args.inflow is None else f"; liquid held at {args.inflow:g} Pa on zmin, 0.1 MPa on zmax"))
    print(f"{'end [s]':>8}{'dt [s]':>8}{'steps':>7}{'wall [s]':>10}{'CPU [s]':>9}{'CPU ms/step':>12}{'later ms/step':>14}"
          f"{'Newton mean':>12}{'max':>5}{'LU p':>6}{'LU':>5}{'solves/step':>12}"
          f"{'liquid/step':>13}{'gas/step':>10}{'alpha min':>11}{'alpha max':>11}{'P min [MPa]':>13}{'P max [MPa]':>13}"
          f"{'dP vs finest [Pa]':>19}")
    for end, steps in ((args.end, sorted(args.dt, reverse=True)), (args.short_end, sorted(args.short_dt, reverse=True))):
        runs = [(dt, run(mesh, dt, end, args.gamma, args.inflow, not args.no_predictor, args.progress, args.pressure_solver))
                for dt in steps]
        if args.save_pressure:
            for dt, r in runs:
                np.save(f"{args.save_pressure}_{end:g}_{dt:g}.npy", r["comp"].pressure)
        finest = runs[-1][1]["comp"].pressure if runs else None
        for dt, r in runs:
            error = float(np.max(np.abs(r["comp"].pressure - finest)))
            print(f"{end:>8g}{dt:>8g}{r['steps']:>7}{r['wall']:>10.2f}{r['cpu']:>9.2f}{1e3 * r['cpu'] / r['steps']:>12.1f}"
                  f"{1e3 * r['later']:>14.1f}{r['mean_it']:>12.2f}{r['max_it']:>5}{r['pressure_lu']:>6}{r['factorisations']:>5}{r['solves']:>12.2f}{r['drift'][0]:>13.1e}{r['drift'][1]:>10.1e}"
                  f"{r['alpha'][0]:>11.6f}{r['alpha'][1]:>11.6f}{r['pressure'][0] / 1e6:>13.6f}{r['pressure'][1] / 1e6:>13.6f}"
                  f"{error:>19.3g}")


if __name__ == "__main__":
    main()
