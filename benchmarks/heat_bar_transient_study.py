"""§3 explained: the transient centre-line deviation of the heat bar from the Fourier series (eq. 11–12)
with the mesh's own diffusivity, by mesh resolution and packing, for thermal.fvm and thermal.fem.

For each packing (seed) and mesh resolution the §3 bar (10 x 10 x 50 mm, radii 1.2–1.8 mm, φ ≈ 0.10,
the eq.-14 solid) is cooled for 100 s (TR-BDF2, dt = 1 s: second order in time, so the time error,
~1e-3 K, is far below the spatial one). Each backend is compared with three series: eq. 13–14, the
energy-consistent mean(λ)/mean(ρc_p), and its own steady-state conductivity over mean(ρc_p)
(:func:`scenarios.heat_diffusion_bar.mesh_diffusivity`). fvm runs with the monotone (default) and with
the linear correction. Every run appends one JSON line to ``OUT/results.jsonl`` (so a long study can
be stopped and resumed: finished runs are skipped).

    python benchmarks/heat_bar_transient_study.py --out /tmp/heat_bar_study            # the runs (res 96: slow)
    python benchmarks/heat_bar_transient_study.py --out /tmp/heat_bar_study --report   # table + PNG
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import numpy as np

RESOLUTIONS = (12, 24, 48, 96)
SEEDS = (1, 2, 3)
#: (label, backend, options): what runs on each mesh
#: (sparse LU for all: at 92k cells 1 GB of factors but ~5x faster than the AMG solves over 100 steps)
CASES = (("fvm monotone", "fvm", {"linear_solver": "direct"}),
         ("fvm linear", "fvm", {"correction_limiter": "none", "linear_solver": "direct"}),
         ("fem", "fem", {"linear_solver": "direct"}))


#: rows of the former monotone limiter (flux-corrected transport from the two-point step), kept for comparison
FORMER = "fvm monotone (FCT)"


def done_keys(path: Path) -> set:
    if not path.exists():
        return set()
    return {(r["seed"], r["resolution"], r["case"]) for r in map(json.loads, path.read_text().splitlines()) if r}


def run_study(out: Path, resolutions=RESOLUTIONS, seeds=SEEDS, scheme: str = "tr_bdf2") -> None:
    from cosim.mesh import build_mesh
    from cosim.specimen import random_packing
    from scenarios.heat_diffusion_bar import BAR_SIZE, RADIUS_RANGE, mesh_porosity, paper_solid, run_heat_diffusion_bar

    out.mkdir(parents=True, exist_ok=True)
    results = out / "results.jsonl"
    done = done_keys(results)
    for resolution in resolutions:
        for seed in seeds:
            todo = [c for c in CASES if (seed, resolution, c[0]) not in done]
            if not todo:
                continue
            t0 = time.perf_counter()
            spec = random_packing(list(BAR_SIZE), RADIUS_RANGE, porosity=0.10, overlap=0.6, cut=True, seed=seed)
            mesh = build_mesh(spec, resolution, seed=seed)
            mesh_s = time.perf_counter() - t0
            phi = mesh_porosity(mesh)
            solid = paper_solid(phi)
            for label, backend, options in todo:
                t0, c0 = time.perf_counter(), time.process_time()
                r = run_heat_diffusion_bar(mesh, solid=solid, backend=backend, scheme=scheme, dt=1.0, specimen=spec,
                                           options=options)
                row = {
                    "seed": seed, "resolution": resolution, "case": label, "cells": int(mesh.n_cells),
                    "unknowns": int(mesh.n_cells if backend == "fvm" else len(mesh.nodes)), "porosity": phi,
                    "deviation_eq14": r.max_deviation, "deviation_consistent": r.max_deviation_consistent,
                    "deviation_own": r.max_deviation_own, "own_conductivity": r.own.conductivity,
                    "arithmetic": r.own.arithmetic, "harmonic": r.own.harmonic,
                    "t_min": float(r.component.cell_temperature().min()),
                    "t_max": float(r.component.cell_temperature().max()),
                    "z": r.z.tolist(), "temperature": r.temperature.tolist(), "reference_own": r.reference_own.tolist(),
                    "wall_s": time.perf_counter() - t0, "cpu_s": time.process_time() - c0, "mesh_s": mesh_s,
                    "scheme": scheme,
                }
                with results.open("a") as f:
                    f.write(json.dumps(row) + "\n")
                print(f"seed {seed} res {resolution} {label:<13} cells {mesh.n_cells:>7} own λ {r.own.conductivity:.4f} "
                      f"dev own {r.max_deviation_own:.3f} K eq14 {r.max_deviation:.3f} K "
                      f"({row['wall_s']:.0f} s wall, {row['cpu_s']:.0f} s cpu)", flush=True)


def report(out: Path, png: Path | None = None, more=()) -> str:
    """A markdown table (means and ranges over the seeds) and, with ``png``, the deviation against resolution."""
    rows = [json.loads(line) for folder in (out, *more) if (folder / "results.jsonl").exists()
            for line in (folder / "results.jsonl").read_text().splitlines() if line]
    cases = [c[0] for c in CASES] + [FORMER]
    resolutions = sorted({r["resolution"] for r in rows})
    lines = ["| resolution | cells | case | own λ [W/(m K)] | deviation, own series [K] | deviation, eq. 13–14 [K] | seeds |",
             "|---|---|---|---|---|---|---|"]
    summary = {}
    for res in resolutions:
        for case in cases:
            sel = [r for r in rows if r["resolution"] == res and r["case"] == case]
            if not sel:
                continue
            own = np.array([r["own_conductivity"] for r in sel])
            dev = np.array([r["deviation_own"] for r in sel])
            dev14 = np.array([r["deviation_eq14"] for r in sel])
            cells = np.array([r["cells"] for r in sel])
            summary[(res, case)] = dev
            lines.append(f"| {res} | {cells.mean():,.0f} | {case} | {own.mean():.3f} ({own.min():.3f}–{own.max():.3f}) | "
                         f"{dev.mean():.3f} ({dev.min():.3f}–{dev.max():.3f}) | {dev14.mean():.2f} | {len(sel)} |")
    if png is not None:
        from matplotlib.backends.backend_agg import FigureCanvasAgg
        from matplotlib.figure import Figure

        fig = Figure(figsize=(6.4, 4.2), dpi=120)
        FigureCanvasAgg(fig)
        ax = fig.add_subplot()
        for i, case in enumerate(cases):
            pts = [(res, d) for (res, c), devs in summary.items() if c == case for d in devs]
            if not pts:
                continue
            x, y = np.array(pts).T
            means = [(res, summary[(res, case)].mean()) for res in resolutions if (res, case) in summary]
            ax.plot(*np.array(means).T, "-o", color=f"C{i}", label=f"{case} (mean of the seeds)")
            ax.plot(x, y, ".", color=f"C{i}", alpha=0.5)
        ax.set_xscale("log", base=2)
        ax.set_xticks(resolutions, [str(r) for r in resolutions])
        ax.set_xlabel("mesh resolution (surface points per sphere)")
        ax.set_ylabel("largest centre-line deviation [K]")
        ax.set_title("§3 bar at 100 s against the series of the mesh's own diffusivity", fontsize=10)
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8)
        fig.tight_layout()
        fig.savefig(png)
    return "\n".join(lines)


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, required=True, help="folder for results.jsonl")
    parser.add_argument("--resolutions", type=int, nargs="+", default=list(RESOLUTIONS))
    parser.add_argument("--seeds", type=int, nargs="+", default=list(SEEDS))
    parser.add_argument("--report", action="store_true", help="print the table of the finished runs (no runs)")
    parser.add_argument("--png", type=Path, default=None, help="with --report: write the figure here")
    parser.add_argument("--more", type=Path, nargs="*", default=[], help="with --report: further results folders")
    args = parser.parse_args(argv)
    if args.report:
        print(report(args.out, args.png, args.more))
    else:
        run_study(args.out, args.resolutions, args.seeds)


if __name__ == "__main__":
    main()
