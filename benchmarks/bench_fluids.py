"""Time the fluid kernels: PR density / pressure, the two-phase split, CoolProp HEOS vs tables.

Run:  python benchmarks/bench_fluids.py [--points 1000000] [--coolprop-points 20000]
Prints plain tables; the first use of a CoolProp table builds it (~10 s, then cached).
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from solvers.fluids import fluid_model, split_two_phase


def best_time(function, repeats=3):
    """Best wall time [s] of ``repeats`` calls (after one warm-up call) and the last result."""
    result = function()
    best = np.inf
    for _ in range(repeats):
        start = time.perf_counter()
        result = function()
        best = min(best, time.perf_counter() - start)
    return best, result


def liquid_states(n, rng):
    """Random (P [Pa], T [K]): 0.1–70 MPa log-uniform, 273.16–373.15 K."""
    return 10.0 ** rng.uniform(5.0, np.log10(7e7), n), rng.uniform(273.16, 373.15, n)


def bench_peng_robinson(n, rng):
    water = fluid_model("peng_robinson", "water")
    air = fluid_model("peng_robinson", "air")
    P, T = liquid_states(n, rng)
    rho_w = water.density(P, T)
    rho_a = air.density(P, T)
    rows = [
        ("PR water density(P, T)", lambda: water.density(P, T)),
        ("PR air density(P, T)", lambda: air.density(P, T)),
        ("PR water pressure(rho, T)", lambda: water.pressure(rho_w, T)),
        ("PR air pressure(rho, T)", lambda: air.pressure(rho_a, T)),
        ("PR water dP/drho(rho, T)", lambda: water.dpressure_ddensity(rho_w, T)),
    ]
    print(f"\nPeng-Robinson + Peneloux, {n:.0e} states (273-373 K, 0.1-70 MPa)")
    print(f"{'kernel':<30}{'time [s]':>10}{'ns/point':>10}")
    for label, function in rows:
        seconds, _ = best_time(function)
        print(f"{label:<30}{seconds:>10.3f}{1e9 * seconds / n:>10.1f}")


def bench_split(n, rng):
    water = fluid_model("peng_robinson", "water")
    air = fluid_model("peng_robinson", "air")
    P, T = liquid_states(n, rng)
    alpha = rng.uniform(0.0, 1.0, n)
    alpha[: n // 10] = 10.0 ** rng.uniform(-12, -1, n // 10)
    alpha[n // 10: n // 5] = 1.0 - 10.0 ** rng.uniform(-12, -1, n // 10)
    V = 10.0 ** rng.uniform(-15, -9, n)
    m_q = alpha * V * water.density(P, T)
    m_p = (1.0 - alpha) * V * air.density(P, T)
    seconds, (P_out, alpha_out, _, _) = best_time(
        lambda: split_two_phase(water, air, m_q, m_p, V, T), repeats=2)
    print(f"\nsplit_two_phase, PR water + PR air, {n:.0e} pores (alpha 1e-12 .. 1-1e-12)")
    print(f"{'time [s]':>10}{'us/pore':>10}{'max |dP/P|':>14}{'max |d alpha|/alpha':>22}")
    print(f"{seconds:>10.3f}{1e6 * seconds / n:>10.3f}"
          f"{np.max(np.abs(P_out / P - 1)):>14.1e}"
          f"{np.max(np.abs(alpha_out / alpha - 1)):>22.1e}")


def bench_coolprop(n, rng):
    print(f"\nCoolProp density(P, T), {n} states, 0.1-70 MPa (water 273.16-373.15 K, air "
          "250-400 K); error vs HEOS")
    print(f"{'fluid':<7}{'backend':<16}{'us/point':>10}{'max |rel err|':>15}"
          f"{'median |rel err|':>18}")
    P, T = liquid_states(n, rng)
    T_air = rng.uniform(250.0, 400.0, n)
    for fluid, temperatures in (("water", T), ("air", T_air)):
        heos = fluid_model("coolprop", fluid)
        fluid_model("coolprop", fluid, tabular="bicubic").density(1e6, 300.0)   # build/load
        fluid_model("coolprop", fluid, tabular="ttse").density(1e6, 300.0)
        seconds, reference = best_time(lambda: heos.density(P, temperatures), repeats=1)
        rows = [("HEOS", seconds, reference)]
        for label, model in (("BICUBIC&HEOS", fluid_model("coolprop", fluid, tabular="bicubic")),
                             ("TTSE&HEOS", fluid_model("coolprop", fluid, tabular="ttse")),
                             ("peng_robinson", fluid_model("peng_robinson", fluid))):
            seconds, values = best_time(lambda: model.density(P, temperatures), repeats=1)
            rows.append((label, seconds, values))
        for label, seconds, values in rows:
            error = np.abs(values / reference - 1.0)
            print(f"{fluid:<7}{label:<16}{1e6 * seconds / n:>10.3f}{np.nanmax(error):>15.1e}"
                  f"{np.nanmedian(error):>18.1e}")


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--points", type=int, default=1_000_000)
    parser.add_argument("--coolprop-points", type=int, default=20_000)
    args = parser.parse_args(argv)
    rng = np.random.default_rng(2024)
    bench_peng_robinson(args.points, rng)
    bench_split(args.points, rng)
    bench_coolprop(args.coolprop_points, rng)


if __name__ == "__main__":
    main()
