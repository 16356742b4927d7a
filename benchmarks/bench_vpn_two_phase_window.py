"""Newton iterations and CPU time per millisecond step in a window of the §4 cooling of
``bench_vpn_two_phase.py``, reached cheaply.

Run:  python benchmarks/bench_vpn_two_phase_window.py [--start 3.5] [--warm-dt 0.01] [--dt 0.001] [--steps 300]

The heat bar's packing mesh and the §4 state and cooling of ``bench_vpn_two_phase.py`` (7,234
pores; 80% water, 20% air, 0.1 MPa; the ends cooled 40 K in 17 s), advanced to ``--start`` [s] by
steps of ``--warm-dt`` (0.01 s steps converge in ~2 iterations at ~1/10 of the cost per simulated
second of 1e-3 s steps), then ``--steps`` steps of ``--dt``: the window where 1e-3 s steps of the
full run take two iterations with the plain pressure-system update (from ~1 s of the cooling on)
without running the 3,500 steps before it. Prints the window's Newton iterations per step (mean,
max), CPU time per step, re-linearisations on new upwind sides (if the code has them) and the
largest relative change of each phase's total mass in one step; ``--save-pressure FILE`` writes the
final pore pressures (compare two with ``bench_vpn_two_phase.py --compare A.npy B.npy``).
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from bench_vpn_two_phase import cooled_temperature, heat_bar_mesh, make  # noqa: E402


def advance(comp, fields, mesh, dt, steps):
    """``steps`` Lie steps of ``dt`` (temperature received, then the step): iterations and the
    largest relative change of each phase's total mass in one step."""
    iterations, drift = [], [0.0, 0.0]
    previous = comp.total_masses()
    for _ in range(steps):
        fields["cell.temperature"] = cooled_temperature(mesh, comp.time + dt)
        comp.receive(fields)
        comp.step(dt)
        iterations.append(comp.last_newton_iterations)
        now = comp.total_masses()
        drift = [max(d, abs(b - a) / a) for d, a, b in zip(drift, previous, now)]
        previous = now
    return np.array(iterations), drift


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--start", type=float, default=3.5, help="window start [s]")
    parser.add_argument("--warm-dt", type=float, default=0.01, help="step to the window's start [s]")
    parser.add_argument("--dt", type=float, default=0.001, help="the window's step [s]")
    parser.add_argument("--steps", type=int, default=300, help="steps in the window")
    parser.add_argument("--save-pressure", default=None, help="save the final pressures to this .npy file")
    args = parser.parse_args()
    mesh = heat_bar_mesh()
    comp, fields = make(mesh)
    warm = int(round(args.start / args.warm_dt))
    cpu = time.process_time()
    warm_it, _ = advance(comp, fields, mesh, args.warm_dt, warm)
    print(f"{mesh.n_vp} pores; to t = {comp.time:g} s by {warm} steps of {args.warm_dt:g} s "
          f"({warm_it.mean():.2f} Newton/step, CPU {time.process_time() - cpu:.1f} s)")
    relin = getattr(comp, "piece_relinearisations", None)
    cpu = time.process_time()
    iterations, drift = advance(comp, fields, mesh, args.dt, args.steps)
    cpu = time.process_time() - cpu
    relin = "n/a" if relin is None else comp.piece_relinearisations - relin
    print(f"{'window [s]':>14}{'dt [s]':>8}{'steps':>7}{'Newton mean':>12}{'max':>5}{'CPU ms/step':>12}"
          f"{'re-lin.':>9}{'liquid/step':>13}{'gas/step':>10}")
    print(f"{args.start:>6g}-{comp.time:<7.4g}{args.dt:>8g}{args.steps:>7}{iterations.mean():>12.3f}{iterations.max():>5}"
          f"{1e3 * cpu / args.steps:>12.1f}{relin:>9}{drift[0]:>13.1e}{drift[1]:>10.1e}")
    if args.save_pressure:
        np.save(args.save_pressure, comp.pressure)


if __name__ == "__main__":
    main()
