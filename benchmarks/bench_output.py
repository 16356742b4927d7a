"""Cost of output and checkpoints on the heat scene (scenarios/heat_diffusion_bar.toml).

    python benchmarks/bench_output.py [--steps 1000] [--checkpoints 20]

Prints one table:
- the heat scene run through cosim.run.execute with ``--steps`` macro steps over its 100 s and a
  frame at every step (cell and particle temperature), timing inside it the frames written
  (RunWriter.write_frame) and the XDMF sidecars written once at the end, as shares of the run, in
  wall time and in this process's CPU time (steadier on a shared machine);
- one checkpoint of the coupler after the run: the tree (couplers.checkpoint.checkpoint), writing
  it into the run file, reading it back, restoring the coupler — per checkpoint, averaged.
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

import cosim.run
from cosim.io import RunWriter, read_tree
from cosim.run import build, execute
from cosim.scene import load_scene
from couplers.checkpoint import checkpoint, restore

SCENE = Path(__file__).resolve().parents[1] / "scenarios" / "heat_diffusion_bar.toml"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--steps", type=int, default=1000)
    ap.add_argument("--checkpoints", type=int, default=20)
    args = ap.parse_args()
    scene = load_scene(SCENE, ["output.postprocess=''", "output.every=1", f"coupling.dt={100.0 / args.steps!r}"])
    spent = {"frames": 0.0, "sidecars": 0.0}
    cpu = {"frames": 0.0, "sidecars": 0.0}

    def timed(func, key):
        def wrapper(*a, **k):
            t0, c0 = time.perf_counter(), time.process_time()
            try:
                return func(*a, **k)
            finally:
                spent[key] += time.perf_counter() - t0
                cpu[key] += time.process_time() - c0
        return wrapper

    RunWriter.write_frame = timed(RunWriter.write_frame, "frames")
    cosim.run.write_sidecars = timed(cosim.run.write_sidecars, "sidecars")
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        run, coupler = build(scene)
        t0, c0 = time.perf_counter(), time.process_time()
        summary = execute(scene, run, coupler, tmp / "heat.h5")
        t_run, c_run = time.perf_counter() - t0, time.process_time() - c0
        rows.append((f"heat scene run ({summary.steps} steps, {summary.frames} frames)", t_run, 1.0, c_run, 1.0))
        rows.append((f"  of which {summary.frames} frames ({coupler.mesh.n_cells} cells)", spent["frames"],
                     spent["frames"] / t_run, cpu["frames"], cpu["frames"] / c_run))
        rows.append(("  of which the sidecars, once at the end", spent["sidecars"], spent["sidecars"] / t_run,
                     cpu["sidecars"], cpu["sidecars"] / c_run))

        times = {"tree": 0.0, "write": 0.0, "read": 0.0, "restore": 0.0}
        w = RunWriter.resume(tmp / "heat.h5", summary.frames, coupler.mesh, sidecar=False)
        for _ in range(args.checkpoints):
            t0 = time.perf_counter()
            tree = checkpoint(coupler)
            t1 = time.perf_counter()
            w.write_checkpoint(tree, time=coupler.time)
            t2 = time.perf_counter()
            back = read_tree(w.file["checkpoint"])
            t3 = time.perf_counter()
            restore(coupler, back)
            t4 = time.perf_counter()
            for key, dt in zip(times, (t1 - t0, t2 - t1, t3 - t2, t4 - t3)):
                times[key] += dt / args.checkpoints
        w.close()
        step = t_run / summary.steps
        for key, label in (("tree", "checkpoint tree (save_state, fields, mesh)"), ("write", "checkpoint written to HDF5"),
                           ("read", "checkpoint read back"), ("restore", "coupler restored from it")):
            rows.append((label, times[key], times[key] / step))
    print(f"{'what':<52} {'wall [s]':>10} {'share':>10} {'cpu [s]':>10} {'share':>10}")
    for i, (label, t, share, *c) in enumerate(rows):
        unit = "of run" if i < 3 else "of a step"
        cpu_cols = f" {c[0]:>10.4f} {c[1]:>9.2%}" if c else ""
        print(f"{label:<52} {t:>10.4f} {share:>9.2%}{cpu_cols}   {unit}")


if __name__ == "__main__":
    main()
