"""A coupled THM step (bonded DEM + pore network + heat) on ~2,000 and ~9,000 sphere packings, against YADE.

    python benchmarks/bench_coupled.py [--sizes 2000 9000] [--steps N] [--substeps K] [--resolution 4]
        [--no-pore-points] [--thermal geometry_tolerance=1e-3] [--hydraulics geometry_tolerance=0]
        [--no-jacobi] [--error-steps N [--reference rebuilt|default]]

The specimen is a cube from the scene's packing generator (radii 0.5-0.8 mm, porosity 0.3, overlap
0.4, seed 1), with one shared mesh (``mesh.resolution`` points per sphere, default 8); the three
components are ``mechanics.dem`` (dynamic, bottom fixed, top pulled at 0.01 m/s), ``hydraulics.vpn_implicit``
(linear water, 0.2 MPa across z) and ``thermal.fvm`` (implicit, advection, the bottom held 30 K
colder), coupled by Lie splitting through the contract, the mesh following the particles.

Two figures per packing (wall time per macro step, best of 3 chunks, single thread):

- **YADE's step**: the macro step is one DEM step (at its max_dt) and the flow and heat components
  step with it, as YADE's FlowEngine + ThermalEngine run every iteration. The peer: YADE
  2023.02a's FlowEngine + ThermalEngine, 17.5 ms (2k) and 122 ms (9k spheres) per step single-threaded
  on this machine class; the target is at least 5 times faster.
- **the sub-cycled step**: the macro step is ``K`` DEM steps (``--substeps``, default 100); the DEM
  sub-cycles, flow and heat take one implicit step each (what a scene runs); per macro step and per
  DEM sub-step. Here the DEM does not read the fluid's force (``mechanics.fluid_forces = false``;
  the network still computes and publishes it) and the network's step bound is on (its default
  ``max_pressure_change``): see "The two-way case blows up" below.

The two-way case blew up with the paper's face law (``hydraulics.pressure_force = "faces"``, the
default before "volume_work"; ``--hydraulics 'pressure_force="faces"'`` runs it). With that force on the
spheres, the coupled state grows without bound whatever the step: at the DEM's own step (the YADE-like case) the lowest pore pressure goes
from -0.33 MPa after 10 steps to -22 MPa (pore 939) after 40, and 51 bonds break by step 60; with
the DEM step cut to a third it follows the same curve in time (doubling every 0.39 us), so it is no
time-step stability limit. The force of a pore on a sphere is its excess pressure times the area
vectors of the pore-solid faces (:func:`solvers.hydraulics.vpn.network.particle_fluid_forces`),
while the pore's volume changes with the sphere's motion by the derivative of its tetrahedron's
volume (a face moved with its sphere changes it by a third of its area times the motion, the rest
going to the pore's neighbours): ``|G - dV/dx| = 1.16 |G|`` over the network (G: the forces per unit
pressure), and the coupled stiffness per mass (bonds plus the undrained liquid, ``G K/V dV/dx``) has
real eigenvalues to -8.4e12 1/s^2 and below (the bonds' alone: 6.7e10 to 2.4e13), modes that grow by
e in 0.35 us. With the force taken as the volume's derivative instead (virtual work,
``hydraulics.pressure_force = "volume_work"``, now the default and so this benchmark's; docs/coupling.md) the coupled
stiffness has none below 1.2e11 and the YADE-like case stays within -0.32..0.68 MPa over 80 steps;
the sub-cycled case still blows up (141 m/s in its 5th macro step), the pressure of a force held
over 100 DEM steps lagging a liquid stiffness as large as the bonds' (up to 7.5 times a sphere's
bond stiffness). Before, the sub-cycled case went from -2 to +57 MPa in its 3rd macro step, 350 m/s
in its 4th, and the DEM's neighbour search overflowed in its 5th. The YADE-like case stays two-way
with the step bound off; with the face law its 10 steps at ``--steps 3`` (1 + 3 x 3) ended before the
growth showed, its 31 at the default 10 reached its start (-2.65 MPa at step 30).

Single thread: OpenBLAS is held to one thread (``OPENBLAS_NUM_THREADS=1`` unless set): its level-1
calls on the ~15k-long vectors of the solves (norms) otherwise wake a second thread, whose spinning
counts in this process's CPU time and, on a loaded machine, costs ~50 us of CPU per norm of 15k
entries instead of ~4 (measured at 469ba9a, load 8-10: 162 ms of CPU per YADE-like step at 2,273
spheres with OpenBLAS's default threads against 81 ms with one, BENCHMARKS.md).

Also printed: where the YADE-like step's time goes, per component (the coupler's StepRecord wall
times, which include each component's receive and publish), and the rest (mesh motion, checks).
"""

from __future__ import annotations

import argparse
import os
import time

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")  # before numpy: single-threaded, as the peer's figures

import numpy as np  # noqa: E402

SIZES = {2_000: 0.0153, 9_000: 0.0250}  # target spheres -> cube edge [m] at porosity 0.3 (bench_dem.py)
REPEATS = 3


#: thermal options set by --thermal KEY=VALUE (e.g. geometry_tolerance=1e-3), and whether the heat
#: steps may solve by Jacobi iteration (--no-jacobi: the kept LU always, as before)
THERMAL = {}
JACOBI = True
#: hydraulics options set by --hydraulics KEY=VALUE (e.g. geometry_tolerance=0)
HYDRAULICS = {}


def scene(edge, resolution, dt, pore_points=True, thermal=None, hydraulics=None, two_way=True):
    """The benchmark's scene; a ``resolution`` below the scene's minimum (8) is set after validation
    (the mesh builder itself accepts 4 surface points per sphere). ``two_way = False``: the DEM does
    not read the fluid's force and the network's step bound is on (the sub-cycled case, module docstring)."""
    from cosim.scene import scene_from_dict

    d = _scene_dict(edge, max(resolution, 8), dt, pore_points)
    if not two_way:
        d["mechanics"]["fluid_forces"] = False
        del d["hydraulics"]["max_pressure_change"]  # its default
    d["thermal"].update(THERMAL if thermal is None else thermal)
    d["hydraulics"].update(HYDRAULICS if hydraulics is None else hydraulics)
    built = scene_from_dict(d)
    built.mesh.resolution = resolution
    return built


def _scene_dict(edge, resolution, dt, pore_points):
    return {
        "specimen": {"size": [edge] * 3, "radius_range": [0.5e-3, 0.8e-3], "porosity": 0.3, "overlap": 0.4, "seed": 1},
        "mesh": {"resolution": resolution, "pore_points": pore_points},
        "materials": {"concrete": {}},
        "mechanics": {"backend": "dem", "mode": "dynamic", "boundaries": [
            {"region": "zmin", "kind": "fixed"}, {"region": "zmax", "kind": "velocity", "velocity": [0.0, 0.0, 0.01]}]},
        "hydraulics": {"backend": "vpn_implicit", "liquid": {"backend": "linear", "fluid": "water"},
                       "initial_pressure": 1e5, "initial_liquid_fraction": 1.0,
                       # unbounded in the two-way (YADE-like) case, as it was timed before (module docstring)
                       "max_pressure_change": None,
                       "boundary": {"zmin": {"kind": "pressure", "value": 3e5, "liquid_fraction": 1.0},
                                    "zmax": {"kind": "pressure", "value": 1e5, "liquid_fraction": 1.0}}},
        "thermal": {"backend": "fvm", "scheme": "implicit", "initial_temperature": 323.16, "advection": True,
                    "boundary": {"zmin": {"kind": "temperature", "value": 293.16}}},
        "coupling": {"dt": dt},
        "time": {"end": 1000 * dt},
    }


def timed(coupler, steps):
    """Per macro step, best of REPEATS chunks: wall time [s], CPU time of this process [s] (on a
    shared, loaded machine the CPU time of a single-threaded run is the figure of an unloaded
    core), and the components' share of the wall time [s]."""
    coupler.advance()  # warm-up (compilation, first factorisations)
    best, best_cpu, share = np.inf, np.inf, {}
    for _ in range(REPEATS):
        n0 = len(coupler.records)
        start, cpu = time.perf_counter(), time.process_time()
        for _ in range(steps):
            coupler.advance()
        wall = (time.perf_counter() - start) / steps
        best_cpu = min(best_cpu, (time.process_time() - cpu) / steps)
        if wall < best:
            best = wall
            share = {}
            for r in coupler.records[n0:]:
                for name, w in r.wall.items():
                    share[name] = share.get(name, 0.0) + w / steps
    return best, share, best_cpu


def coupled(edge, resolution, pore_points, substeps, thermal=None, jacobi=None, hydraulics=None):
    """``(run, coupler, components)``: a freshly built packing, initialised, its macro step ``substeps``
    DEM steps of safety x max_dt; sub-cycled (``substeps > 1``) without the fluid's force on the DEM."""
    from cosim.build import build_coupler, build_run

    two_way = substeps == 1
    run = build_run(scene(edge, resolution, 1e-7, pore_points, thermal, hydraulics, two_way))
    comps = {c.name: c for c in run.components}
    coupler = build_coupler(scene(edge, resolution, 1e-7, pore_points, thermal, hydraulics, two_way), run)
    if not (JACOBI if jacobi is None else jacobi):
        for solver in (comps["thermal"]._scheme.solver, comps["thermal"]._scheme.low_solver):
            solver.jacobi_below = 0.0
    coupler.initialize()
    coupler.dt = substeps * coupler.safety * comps["mechanics"].max_dt() * (1.0 - 1e-9)
    return run, coupler, comps


def error(edge, resolution, pore_points, substeps, steps, reference="rebuilt"):
    """The temperature and pore pressure differences after ``steps`` macro steps between this run's
    options (THERMAL, HYDRAULICS, JACOBI) and a reference from the same packing: ``"rebuilt"``, the
    same options with the heat operator and channel geometry rebuilt at every move and LU solves (the
    error of the kept geometry and the split solve); ``"default"``, the benchmark's own options (no
    --thermal / --hydraulics: the implicit, corrected, limited heat step and the network solved to its
    Newton tolerance), so the error of the knobs given; and the largest change of the reference over
    those steps (the scale of the difference)."""
    runs = []
    ref = (({**THERMAL, "geometry_tolerance": 0.0}, {**HYDRAULICS, "geometry_tolerance": 0.0}, False)
           if reference == "rebuilt" else ({}, {}, True))
    for thermal, hydraulics, jacobi in (ref, (THERMAL, HYDRAULICS, JACOBI)):
        _, coupler, comps = coupled(edge, resolution, pore_points, substeps, thermal, jacobi, hydraulics)
        th, hyd = comps["thermal"], comps["hydraulics"]
        t0, p0, m0 = th.cell_temperature().copy(), hyd.pressure.copy(), float(hyd.liquid_mass.sum())
        cpu = time.process_time()
        for _ in range(steps):
            coupler.advance()
        runs.append((t0, th.cell_temperature().copy(), th.energy(), (time.process_time() - cpu) / steps,
                     getattr(th, "operator_builds", 0), th.solver.split_solves + th._scheme.low_solver.split_solves,
                     p0, hyd.pressure.copy(), m0 - float(hyd.liquid_mass.sum()) - hyd.boundary_outflow))
    (t0, ref, e_ref, c_ref, b_ref, _, p0, p_ref, _), (_, new, e_new, c_new, b_new, j_new, _, p_new, m_new) = runs
    print(f"after {steps} macro steps of {substeps} DEM steps, thermal {THERMAL}, hydraulics {HYDRAULICS}, jacobi "
          f"{JACOBI}: max |dT| against the {reference} reference {np.abs(new - ref).max():.3g} K (reference's own change "
          f"{np.abs(ref - t0).max():.3g} K), max |dP| {np.abs(p_new - p_ref).max():.3g} Pa (reference's own change "
          f"{np.abs(p_ref - p0).max():.3g} Pa), energy {e_new:.15g} against {e_ref:.15g} J, network mass "
          f"balance (initial - now - outflow) {m_new:.3g} kg; CPU per step {c_new * 1e3:.1f} ms against "
          f"{c_ref * 1e3:.1f} ms; operator builds {b_new} against {b_ref}; split solves {j_new}", flush=True)


def case(target, edge, resolution, steps, substeps, pore_points=True):
    """One packing, built afresh for each timing (the DEM's state, e.g. broken bonds, is not carried
    from one timing into the next); each timing drives its own coupler."""
    out = {}
    for key, k in (("yade", 1), ("sub", substeps)):
        t0 = time.process_time()
        run, coupler, comps = coupled(edge, resolution, pore_points, k)  # k DEM sub-steps per macro step
        out["build"] = time.process_time() - t0
        out.update({"spheres": run.specimen.n_particles, "cells": run.mesh.n_cells, "pores": run.mesh.n_vp,
                    "bonds": len(run.specimen.bonds)})
        print(f"built {out['spheres']} spheres, {out['cells']} cells, {out['pores']} pores in {out['build']:.1f} s CPU",
              flush=True)
        out.setdefault("dt_dem", comps["mechanics"].max_dt())
        out[key] = timed(coupler, steps if k == 1 else max(1, steps // 5))
        hyd, th = comps["hydraulics"], comps["thermal"]
        low = th._scheme.low_solver
        out[key + "_solvers"] = (f"vpn LU {hyd.factorisations}, refined solves {hyd._solver.reuses} "
                                 f"({hyd._solver.refinements} triangular-solve pairs); thermal LU "
                                 f"{th.solver.factorizations + low.factorizations}, AMG "
                                 f"{th.solver.hierarchies + low.hierarchies}, split solves "
                                 f"{getattr(th.solver, 'split_solves', 0) + getattr(low, 'split_solves', 0)}, "
                                 f"solver iterations {th.solver.iterations + low.iterations}, operator builds "
                                 f"{getattr(th, 'operator_builds', 'n/a')}; remeshes "
                                 f"{sum(1 for r in coupler.records if getattr(r, 'remeshed', False))}")
        print(f"  {key}: {out[key]}; {out[key + '_solvers']}", flush=True)
        out[key + "_substeps"] = dict(coupler.records[-1].substeps)
    return out


def read_options(parser, thermal_items, hydraulics_items) -> None:
    """Fill :data:`THERMAL` and :data:`HYDRAULICS` from ``--thermal`` / ``--hydraulics`` KEY=VALUE items
    (values read as TOML); a usage error naming the item otherwise."""
    try:
        import tomllib
    except ModuleNotFoundError:  # Python 3.10: the backport the project depends on there
        import tomli as tomllib

    for flag, items, target in (("--thermal", thermal_items, THERMAL), ("--hydraulics", hydraulics_items, HYDRAULICS)):
        for item in items:
            try:
                target.update(tomllib.loads(item))
            except tomllib.TOMLDecodeError as err:
                parser.error(f"{flag} {item!r}: not KEY=VALUE in TOML ({err}); a string is quoted: "
                             "--hydraulics 'pressure_force=\"volume_work\"'")


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--sizes", type=int, nargs="+", default=list(SIZES))
    parser.add_argument("--steps", type=int, default=10, help="macro steps per timed chunk (YADE-like step)")
    parser.add_argument("--substeps", type=int, default=100, help="DEM steps per macro step of the sub-cycled step")
    parser.add_argument("--resolution", type=int, default=8, help="mesh.resolution (the builder accepts >= 4)")
    parser.add_argument("--no-pore-points", dest="pore_points", action="store_false",
                        help="no mesh points in the pore space (mesh.pore_points = false)")
    parser.add_argument("--thermal", nargs="*", default=[], metavar="KEY=VALUE",
                        help="thermal options, e.g. geometry_tolerance=1e-3 (values read as TOML)")
    parser.add_argument("--hydraulics", nargs="*", default=[], metavar="KEY=VALUE",
                        help="hydraulics options, e.g. geometry_tolerance=0 (values read as TOML)")
    parser.add_argument("--no-jacobi", dest="jacobi", action="store_false",
                        help="the heat steps solve with the kept LU only (no Jacobi iteration)")
    parser.add_argument("--error-steps", type=int, default=0, help="instead of timing: the temperature difference "
                        "after N macro steps against geometry rebuilt at every move and LU solves")
    parser.add_argument("--reference", choices=("rebuilt", "default"), default="rebuilt",
                        help="--error-steps against: 'rebuilt', the same options with the geometry rebuilt at every "
                        "move and LU solves; 'default', the benchmark's own options (the error of the knobs given)")
    args = parser.parse_args(argv)
    global JACOBI
    JACOBI = args.jacobi
    read_options(parser, args.thermal, args.hydraulics)
    if args.error_steps:
        for t in args.sizes:
            for k in dict.fromkeys((1, args.substeps)):  # (--substeps 1: the YADE-like case alone)
                error(SIZES[t], args.resolution, args.pore_points, k, args.error_steps, args.reference)
        return
    peer = {2_000: 17.5e-3, 9_000: 122e-3}
    rows = []
    for t in args.sizes:
        rows.append(case(t, SIZES[t], args.resolution, args.steps, args.substeps, args.pore_points))
        print(f"case {t}: {rows[-1]}", flush=True)
    print(f"coupled step (dem + vpn_implicit + thermal.fvm, Lie), mesh.resolution {args.resolution}, pore points "
          f"{args.pore_points}, thermal {THERMAL}, hydraulics {HYDRAULICS}, Jacobi {JACOBI}, single thread, best of {REPEATS} chunks; "
          f"YADE 2023.02a FlowEngine + ThermalEngine: 17.5 / 122 ms per step")
    print("| spheres | bonds | cells | pores | DEM dt [s] | YADE-like step, wall (CPU) [ms] | YADE [ms] | speed-up (CPU) | "
          f"sub-cycled macro step ({args.substeps} DEM steps), wall (CPU) [ms] | per DEM sub-step, CPU [ms] | "
          "specimen + mesh + components [s] |")
    print("|---|---|---|---|---|---|---|---|---|---|---|")
    for t, r in zip(args.sizes, rows):
        (y, _, y_cpu), (sub, _, sub_cpu) = r["yade"], r["sub"]
        ref = peer.get(t, float("nan"))
        print(f"| {r['spheres']} | {r['bonds']} | {r['cells']} | {r['pores']} | {r['dt_dem']:.3g} | {y * 1e3:.1f} ({y_cpu * 1e3:.1f}) | "
              f"{ref * 1e3:.1f} | {ref / y_cpu:.2f}x | {sub * 1e3:.1f} ({sub_cpu * 1e3:.1f}) | {sub_cpu / args.substeps * 1e3:.3f} | "
              f"{r['build']:.1f} |")
    print("\nwhere the time of one YADE-like step goes [ms] (component wall times include receive + publish):")
    for t, r in zip(args.sizes, rows):
        y, share, _ = r["yade"]
        rest = y - sum(share.values())
        print(f"  {r['spheres']} spheres: " + ", ".join(f"{k} {v * 1e3:.1f}" for k, v in share.items())
              + f", coupler (mesh motion, checks) {rest * 1e3:.1f}; sub-steps {r['yade_substeps']}")
        y2, share2, _ = r["sub"]
        print(f"  {r['spheres']} spheres, sub-cycled: " + ", ".join(f"{k} {v * 1e3:.1f}" for k, v in share2.items())
              + f", coupler {(y2 - sum(share2.values())) * 1e3:.1f}; sub-steps {r['sub_substeps']}")
        print(f"  solvers: YADE-like {r['yade_solvers']}; sub-cycled {r['sub_solvers']}")


if __name__ == "__main__":
    main()
