"""The §3 advection scene as ``cosim run scenarios/advection_cooling_bar.toml`` runs it (build, cost
probe, the advection run, the report with its diffusion-only twin), with the CPU time of each part.

    python benchmarks/bench_advection_scene.py [--end 100] [-o /tmp/adv.h5]

Prints a table of CPU seconds (``time.process_time``: this process is single-threaded, so it is the
figure to compare on a shared machine) per part and per component (step, receive, publish), and the
heat solvers' counts: LU factorisations, factorisations saved by the kept-aside factors, refined
solves and refinement steps (each one pair of triangular solves).
"""

from __future__ import annotations

import argparse
import tempfile
import time
from collections import defaultdict
from pathlib import Path

CPU = defaultdict(float)


def timed(key, fn):
    def wrapper(*args, **kwargs):
        start = time.process_time()
        try:
            return fn(*args, **kwargs)
        finally:
            CPU[key] += time.process_time() - start
    return wrapper


def instrument(components, label):
    """Count the CPU time of each component's step, receive and publish under ``label``."""
    for comp in components:
        for method in ("step", "receive", "publish"):
            setattr(comp, method, timed(f"{label} {comp.name}.{method}", getattr(comp, method)))


def solver_counts(components) -> dict:
    th = next(c for c in components if c.name == "thermal")
    out = {}
    for which, s in (("high", th._scheme.solver), ("low", th._scheme.low_solver)):
        out[which] = {"factorisations": s.factorizations, "spare": getattr(s, "spare_hits", 0), "refined": s.reuses,
                      "steps": s.iterations}
    return out


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--end", type=float, default=100.0)
    parser.add_argument("-o", "--output", default=None)
    args = parser.parse_args(argv)

    from cosim.estimate import estimate_cost
    from cosim.run import build, execute
    import scenarios.advection_cooling_bar as adv
    import scenarios.runner as runner
    from scenarios.runner import scenario_scene

    scene = scenario_scene("advection_cooling_bar", overrides=[f"time.end={args.end}"])
    folder = tempfile.mkdtemp(prefix="bench-adv-")
    out = Path(args.output or Path(folder) / "adv.h5")
    start = time.process_time()
    run, coupler = build(scene)
    CPU["advection run: build (specimen, mesh, components)"] = time.process_time() - start
    instrument(run.components, "advection run:")
    start = time.process_time()
    estimate_cost(scene, run, coupler)
    CPU["advection run: initial exchange + cost probe"] = time.process_time() - start
    start = time.process_time()
    execute(scene, run, coupler, out)
    CPU["advection run: execute"] = time.process_time() - start
    counts = {"advection": solver_counts(run.components)}

    twin_parts = {}
    import cosim.run as cosim_run

    def build_twin(s, *a, **k):
        t0 = time.process_time()
        result = build(s, *a, **k)
        CPU["twin: build"] += time.process_time() - t0
        instrument(result[0].components, "twin:")
        twin_parts["run"] = result[0]
        return result

    def execute_twin(*a, **k):
        t0 = time.process_time()
        result = execute(*a, **k)
        CPU["twin: execute"] += time.process_time() - t0
        return result

    cosim_run.build, cosim_run.execute = build_twin, execute_twin
    try:
        start = time.process_time()
        adv.report(out, scene)
        CPU["report (twin + analysis + PNGs)"] = time.process_time() - start
    finally:
        cosim_run.build, cosim_run.execute = build, execute
    if "run" in twin_parts:
        counts["twin"] = solver_counts(twin_parts["run"].components)
    width = max(len(k) for k in CPU)
    print(f"\n{'part':<{width}}  CPU [s]")
    for key, value in CPU.items():
        print(f"{key:<{width}}  {value:7.2f}")
    for run_name, c in counts.items():
        for which, v in c.items():
            print(f"{run_name} heat solver {which}: {v}")


if __name__ == "__main__":
    main()
