"""Where the YADE-like coupled step's CPU time goes, component call by component call.

    python benchmarks/bench_step_parts.py [--sizes 2000 9000] [--steps 40] [--warmup 3]
        [--thermal KEY=VALUE ...] [--hydraulics KEY=VALUE ...]

The scene is :mod:`bench_coupled`'s (resolution 4, no pore points, one DEM step per macro step with flow
and heat at every step). After ``--warmup`` steps, ``--steps`` macro steps are timed with
``time.process_time`` around every component's ``receive``, ``step``, ``publish`` and ``max_dt`` and the
coupler's mesh motion and finite checks; the table gives the CPU per step of each, and the total. Longer
than bench_coupled.py's best of 3 chunks of 3 steps, so steadier on a shared machine: compare two trees
by running them alternately (each tree first on ``PYTHONPATH``).
"""

from __future__ import annotations

import argparse
import collections
import os
import sys
import time

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")  # before numpy: single-threaded, as the peer's figures

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
import bench_coupled as bc  # noqa: E402


def _timed(obj, method, label, totals):
    """Wrap ``obj.method`` so that its CPU time adds to ``totals[label]``."""
    inner = getattr(obj, method)

    def wrapper(*args, **kwargs):
        start = time.process_time()
        try:
            return inner(*args, **kwargs)
        finally:
            totals[label] += time.process_time() - start

    setattr(obj, method, wrapper)


def parts(target: int, steps: int, warmup: int) -> tuple[float, dict[str, float]]:
    """(total CPU per step [s], {part: CPU per step [s]}) of ``steps`` YADE-like steps at ``target`` spheres."""
    _, coupler, comps = bc.coupled(bc.SIZES[target], 4, False, 1)
    for _ in range(warmup):
        coupler.advance()
    totals = collections.defaultdict(float)
    for comp in comps.values():
        for method in ("receive", "step", "publish", "max_dt"):
            _timed(comp, method, f"{comp.name}.{method}", totals)
    _timed(coupler, "_move_mesh", "coupler.mesh_motion", totals)
    _timed(coupler, "_check_finite", "coupler.finite_checks", totals)
    start = time.process_time()
    for _ in range(steps):
        coupler.advance()
    total = (time.process_time() - start) / steps
    return total, {k: v / steps for k, v in totals.items()}


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--sizes", type=int, nargs="+", default=[2_000], choices=sorted(bc.SIZES))
    parser.add_argument("--steps", type=int, default=40, help="timed YADE-like steps")
    parser.add_argument("--warmup", type=int, default=3, help="untimed steps first (compilation, first factors)")
    parser.add_argument("--thermal", nargs="*", default=[], metavar="KEY=VALUE",
                        help="thermal options, e.g. nonorthogonal_correction=false (values read as TOML)")
    parser.add_argument("--hydraulics", nargs="*", default=[], metavar="KEY=VALUE",
                        help="hydraulics options (values read as TOML)")
    args = parser.parse_args(argv)
    if args.steps < 1 or args.warmup < 0:
        parser.error("--steps must be >= 1 and --warmup >= 0")
    bc.read_options(parser, args.thermal, args.hydraulics)
    for target in args.sizes:
        total, per = parts(target, args.steps, args.warmup)
        print(f"{target} spheres target, {args.steps} YADE-like steps after {args.warmup}; thermal {bc.THERMAL}, "
              f"hydraulics {bc.HYDRAULICS}; single thread")
        print("| part | CPU per step [ms] |\n|---|---|")
        for name, value in sorted(per.items(), key=lambda kv: -kv[1]):
            print(f"| {name} | {value * 1e3:.2f} |")
        print(f"| rest (the coupler's bookkeeping) | {(total - sum(per.values())) * 1e3:.2f} |")
        print(f"| **total** | **{total * 1e3:.2f}** |")


if __name__ == "__main__":
    main()
