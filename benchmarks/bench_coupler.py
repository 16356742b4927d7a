"""The coupling schemes: accuracy on a problem with a known solution, implicit iterations, coupler overhead.

    python benchmarks/bench_coupler.py              # all tables
    python benchmarks/bench_coupler.py --quick      # the heat scene at mesh resolution 8, fewer steps

Tables:

1. fitted orders of Lie, Strang and Jacobi on dX/dt = M X split over 2 and 3 linear components
   (couplers.linear_toys; exact sub-flows, so the error against expm(M t) X0 is the splitting error);
2. iterations per macro step of the implicit scheme (none / Aitken / IQN-ILS) on the linear toy
   with backward-Euler components, at growing coupling strength;
3. the same on a coupled thermal-hydraulic bar (thermal.fvm with advection + hydraulics.vpn_implicit,
   linear water whose density follows the temperature, a pressure drop driving the flow);
4. coupler overhead per macro step on the paper's heat scene (scenarios/heat_diffusion_bar.toml):
   wall time of ``advance`` outside the components' ``step`` / ``receive`` / ``publish``.
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from couplers import ImplicitCoupler, JacobiCoupler, SequentialCoupler, StrangCoupler
from couplers.linear_toys import gather, monolithic_exact, toy_components, toy_store, toy_system


def orders_table():
    print("\n## 1. Fitted orders (linear toy, n = 3 per component, T = 1, dt = 1/8 ... 1/64)\n")
    print("| scheme | components | error at dt = 1/8 | error at dt = 1/64 | fitted order |")
    print("|---|---|---|---|---|")
    steps = np.array([8, 16, 32, 64])
    for cls, name in ((SequentialCoupler, "lie"), (StrangCoupler, "strang"), (JacobiCoupler, "jacobi")):
        for count in (2, 3):
            m, x0 = toy_system(3, count, seed=count)
            errors = []
            for n in steps:
                c = cls(toy_components(m, x0, 3, count), dt=1.0 / n, fields=toy_store(3))
                c.run(1.0)
                errors.append(np.linalg.norm(gather(c.fields, count) - monolithic_exact(m, x0, 1.0)))
            p = np.polyfit(np.log(1.0 / steps), np.log(errors), 1)[0]
            print(f"| {name} | {count} | {errors[0]:.3e} | {errors[-1]:.3e} | {p:.3f} |")


def toy_iterations_table():
    print("\n## 2. Implicit iterations per macro step, linear toy (2 components x 3 values, backward Euler, "
          "dt = 0.2, 5 steps, tolerance 1e-8)\n")
    print("| coupling strength | none | aitken | iqn-ils |")
    print("|---|---|---|---|")
    for strength in (0.5, 1.0, 2.0, 3.0, 5.0):
        row = []
        for acc in ("none", "aitken", "iqn-ils"):
            m, x0 = toy_system(3, 2, coupling=strength, seed=2)
            c = ImplicitCoupler(toy_components(m, x0, 3, 2, "backward_euler"), dt=0.2, fields=toy_store(3),
                                tolerance=1e-8, max_iterations=500, acceleration=acc)
            try:
                c.run(1.0)
                row.append(f"{np.mean([r.iterations for r in c.records]):.1f}")
            except Exception as err:  # a diverging plain fixed point is a result, not a crash
                row.append(f"fails ({type(err).__name__})")
        print(f"| {strength} | " + " | ".join(row) + " |")


def thermal_hydraulic_scene(acceleration, dt):
    from cosim.scene import scene_from_dict

    return scene_from_dict({
        "specimen": {"size": [0.01, 0.0005, 0.0005]},
        "mesh": {"structured": [20, 1, 1]},
        "hydraulics": {"backend": "vpn_implicit", "liquid": {"backend": "linear", "fluid": "water"},
                       "initial_pressure": 1.0e5, "initial_temperature": 323.16,
                       "boundary": {"xmin": {"kind": "pressure", "value": 1.2e5, "temperature": 293.16},
                                    "xmax": {"kind": "pressure", "value": 1.0e5}}},
        "thermal": {"backend": "fvm", "scheme": "implicit", "initial_temperature": 323.16, "advection": True,
                    "fluid": {"density": 1000.0, "thermal_conductivity": 0.6, "heat_capacity": 4180.0,
                              "liquid_fraction": 1.0},
                    "boundary": {"xmin": {"kind": "temperature", "value": 293.16}}},
        # vp.gas_density (an air density in water-filled pores, weightless in the thermal mixture) and
        # vp.liquid_fraction (1) are exchanged but not iterated: the gas density's own solve is noisy at ~1e-7
        "coupling": {"scheme": "implicit", "dt": dt, "acceleration": acceleration, "tolerance": 1e-7,
                     "max_iterations": 200,
                     "coupling_fields": ["cell.temperature", "channel.mass_flux", "vp.liquid_density"]},
        "time": {"end": 10 * dt},
    })


def thermal_hydraulic_table():
    from cosim.build import build_coupler, build_run

    print("\n## 3. Implicit iterations per macro step, thermal.fvm + hydraulics.vpn_implicit bar "
          "(20 fluid cells, 10 steps, tolerance 1e-7)\n")
    print("| dt [s] | coupling fields | none | aitken | iqn-ils | wall per step (iqn-ils) |")
    print("|---|---|---|---|---|---|")
    for dt in (1e-2, 1e-1, 1.0):
        row, fields, wall = [], "", ""
        for acc in ("none", "aitken", "iqn-ils"):
            scene = thermal_hydraulic_scene(acc, dt)
            try:
                coupler = build_coupler(scene, build_run(scene))
                fields = ", ".join(coupler.coupling_fields)
                t0 = time.perf_counter()
                coupler.run(scene.time.end)
                row.append(f"{np.mean([r.iterations for r in coupler.records]):.1f}")
                if acc == "iqn-ils":
                    wall = f"{(time.perf_counter() - t0) / len(coupler.records) * 1e3:.1f} ms"
            except Exception as err:
                row.append(f"fails: {str(err)[:60]}")
        print(f"| {dt:g} | {fields} | " + " | ".join(row) + f" | {wall} |")


class Timed:
    """Wraps a component and accumulates the wall time of its step, receive and publish."""

    def __init__(self, comp):
        self._c, self.spent = comp, 0.0
        self.name, self.reads, self.writes = comp.name, comp.reads, comp.writes

    def __getattr__(self, attr):
        return getattr(self._c, attr)

    def _timed(self, fn, *a):
        t0 = time.perf_counter()
        try:
            return fn(*a)
        finally:
            self.spent += time.perf_counter() - t0

    def step(self, dt):
        return self._timed(self._c.step, dt)

    def receive(self, fields):
        return self._timed(self._c.receive, fields)

    def publish(self, fields):
        return self._timed(self._c.publish, fields)


def overhead_table(quick: bool):
    from cosim.build import build_coupler, build_run
    from cosim.scene import load_scene

    overrides = ["mesh.resolution=8", "time.end=20"] if quick else ["time.end=50"]
    print(f"\n## 4. Coupler overhead per macro step, scenarios/heat_diffusion_bar.toml ({' '.join(overrides)})\n")
    print("| scheme | cells | macro steps | component time per step (median) | coupler time per step (median) | overhead |")
    print("|---|---|---|---|---|---|")
    for scheme in ("lie", "strang", "jacobi", "implicit"):
        scene = load_scene("scenarios/heat_diffusion_bar.toml", overrides + [f"coupling.scheme={scheme}"])
        run = build_run(scene)
        run.components = [Timed(c) for c in run.components]
        coupler = build_coupler(scene, run)
        coupler.initialize()
        coupler.advance()  # the factorisation of the first step is not counted
        inside, outside = [], []
        while coupler.time < scene.time.end * (1 - 1e-12):
            for c in coupler.components:
                c.spent = 0.0
            t0 = time.perf_counter()
            coupler.advance()
            total = time.perf_counter() - t0
            spent = sum(c.spent for c in coupler.components)
            inside.append(spent)
            outside.append(total - spent)
        # medians over the steps: the shared machine's spikes hit single steps
        med_in, med_out = float(np.median(inside)), float(np.median(outside))
        print(f"| {scheme} | {run.mesh.n_cells} | {len(inside)} | {med_in * 1e3:.2f} ms | "
              f"{med_out * 1e3:.3f} ms | {med_out / med_in:.2%} |")


def main():
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--quick", action="store_true")
    p.add_argument("--only", choices=["orders", "toy", "th", "overhead"])
    args = p.parse_args()
    tables = {"orders": orders_table, "toy": toy_iterations_table, "th": thermal_hydraulic_table,
              "overhead": lambda: overhead_table(args.quick)}
    for key, fn in tables.items():
        if args.only in (None, key):
            fn()


if __name__ == "__main__":
    main()
