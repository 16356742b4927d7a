"""Command line: ``cosim run SCENE.toml [--set key=value ...] [-o out.h5]``, ``cosim validate``, ``cosim list``.

Exit status (every failure is one line on stderr, never a traceback unless ``--debug``):

* 0 success;
* 2 bad input: the scene (a key, a value, a file that cannot be read or is not UTF-8 TOML), the
  output path (missing or read-only folder) or the wiring; nothing was run and nothing written;
* 3 the run failed mid-way (a component could not take a step, a solver did not converge, a value
  became non-finite); the frames written before the failure are kept in ``<stem>.partial.h5`` and an
  earlier ``<stem>.h5`` is unchanged (validate: its probe step failed);
* 4 the run finished and its file is complete, but its ``output.postprocess`` (or a derived file:
  the XDMF sidecar) failed;
* 1 an unexpected error (a bug): one line and "run with --debug for the traceback";
* 130 interrupted (Ctrl-C).

``validate`` checks everything ``run`` checks before the first step and prints the cost estimate
(:mod:`cosim.estimate`); ``run`` prints the estimate in one line at the start and, when stderr is
not a terminal, a progress line at most every :data:`PROGRESS_INTERVAL` seconds.
"""

from __future__ import annotations

import argparse
import logging
import os
import sys

# Before numpy loads: the BLAS on one thread unless the user set it. The solvers' BLAS work is
# level-1 on vectors of 1e4-1e5 entries (norms, dots of the Krylov and refinement loops), where a
# second OpenBLAS thread costs its wake-up and spins on the other core: the coupled benchmark's step
# took 162 against 81 ms of CPU with the default threads (benchmarks/bench_coupled.py, BENCHMARKS.md).
for _var in ("OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")
import time
from pathlib import Path

from cosim.component import StepFailed
from cosim.run import RunFailed
from cosim.scene import SceneError, load_scene
from cosim.scene_errors import one_line

log = logging.getLogger("cosim")

EXIT_OK, EXIT_UNEXPECTED, EXIT_INPUT, EXIT_RUN_FAILED, EXIT_POSTPROCESS, EXIT_INTERRUPTED = 0, 1, 2, 3, 4, 130

#: seconds between progress lines when stderr is not a terminal
PROGRESS_INTERVAL = 10.0


class PostprocessFailed(RuntimeError):
    """The run's file is complete, but ``output.postprocess`` failed."""


def _version() -> str:
    from cosim import __version__

    return __version__


def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="cosim", description="thmcosim: thermo-hydro-mechanical co-simulation")
    p.add_argument("--version", action="version", version=f"cosim {_version()}")
    p.add_argument("--debug", action="store_true", help="show the traceback of an unexpected error")
    debug = argparse.ArgumentParser(add_help=False)
    debug.add_argument("--debug", action="store_true", default=argparse.SUPPRESS,
                       help="show the traceback of an unexpected error")
    sub = p.add_subparsers(dest="command", required=True)
    run = sub.add_parser("run", help="run a scene and write its HDF5 output", parents=[debug])
    run.add_argument("scene", help="scene TOML file")
    run.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE",
                     help="override a scene value, e.g. --set thermal.scheme=implicit (repeatable)")
    run.add_argument("-o", "--output", help="output HDF5 file (default: [output] file, else <scene>.h5)")
    run.add_argument("--restart", metavar="RUN.h5", help="continue from the last checkpoint of this run file "
                     "(frames after it are dropped); the result is written safely to the output file")
    run.add_argument("--overwrite", action="store_true", help="replace an existing output file not written by cosim")
    run.add_argument("--no-progress", action="store_true", help="no progress bar or progress lines")
    run.add_argument("-v", "--verbose", action="store_true")
    val = sub.add_parser("validate", help="check a scene as run does, without running it, and estimate its cost",
                         parents=[debug])
    val.add_argument("scene")
    val.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE")
    val.add_argument("-o", "--output", help="the output file run would write (its folder is checked)")
    val.add_argument("--no-probe", action="store_true", help="no timed probe steps (no wall-time estimate)")
    listing = sub.add_parser("list", help="list the registered component backends and coupling schemes", parents=[debug])
    listing.add_argument("-v", "--verbose", action="store_true",
                         help="also what each backend declares: reads, writes, fields, material constants")
    from cosim.study import add_parser as add_study_parser

    add_study_parser(sub)
    return p


def _output_path(scene, scene_path: Path, explicit: str | None) -> Path:
    if explicit:
        return Path(explicit)
    if scene.output.file:
        return Path(scene.output.file)
    return Path(scene_path.stem + ".h5")


def prepare(args, restart=None):
    """Everything ``run`` checks before its first step: (scene, output path, run, coupler).

    The scene and its overrides, the output folder, the post-processing function, the specimen and
    mesh sizes, every backend's options and the wiring (through :func:`cosim.build.build_coupler`).
    """
    from cosim.build import check_output_folder, check_postprocess
    from cosim.run import build, check_output_path

    scene_path = Path(args.scene)
    scene = load_scene(scene_path, args.overrides)
    out = _output_path(scene, scene_path, args.output)
    check_output_folder(out)
    check_output_path(out, scene_path, overwrite=getattr(args, "overwrite", False))
    check_postprocess(scene)
    try:
        run, coupler = build(scene, restart)  # every input is validated before the output file is opened
    except (StepFailed, ArithmeticError, MemoryError) as err:
        raise SceneError(one_line(f"cannot build the run: {err or type(err).__name__}")) from None
    return scene, out, run, coupler


def cmd_validate(args) -> int:
    from cosim.estimate import estimate_cost

    scene, out, run, coupler = prepare(args)
    try:
        estimate = estimate_cost(scene, run, coupler, probe=not args.no_probe)
    except (StepFailed, ArithmeticError) as err:
        raise RunFailed(one_line(f"the first step fails: {err or type(err).__name__}")) from None
    print(f"{args.scene}: valid ({', '.join(scene.physics())}; {run.specimen.n_particles} spheres; output {out})")
    print(estimate.line())
    return 0


def cmd_list(args) -> int:
    from cosim import registry

    rows = registry.describe()
    if not rows:
        print("no component backends are installed")
    width = max((len(n) for n, _ in rows), default=0)
    for name, doc in rows:
        print(f"{name:<{width}}  {doc}")
    schemes = registry.couplers()
    print("coupling schemes: " + (", ".join(sorted(schemes)) if schemes else "none installed"))
    if getattr(args, "verbose", False):
        print_declarations(registry)
    return 0


def print_declarations(registry) -> None:
    """What each registered backend declares (``cosim list -v``): section, reads, fields, material constants."""
    for name, (package, decl) in registry.declarations().items():
        if decl is None:
            print(f"\n{name} ({package}): declares nothing (no fields, materials or options model of its own)")
            continue
        print(f"\n{name} ({package}): section [{decl.physics}]" + (", on the shared mesh" if decl.on_mesh else ""))
        if decl.reads:
            print("  reads: " + ", ".join(f"{r.field}{'' if r.required else ' (optional)'}" for r in decl.reads))
        print("  writes: " + (", ".join(decl.writes) or "nothing"))
        for spec in decl.fields:
            print(f"  field {spec.name} [{spec.unit}] {spec.entity} {spec.shape}: {spec.description}")
        for const in decl.materials:
            print(f"  material {const.name} [{const.unit}] in [{const.low:g}, {const.high:g}]: {const.description}")


class Progress:
    """Run progress in simulated time: tqdm on a terminal, else one line at most every ``interval`` s on stderr.

    Driven by the coupler's time, not a step count, so that adaptive runs (whose macro step grows or is
    halved) show the true fraction done; the time left is the simulated time still to run over the rate
    of the last interval (a growing step shows up at once, which the rate since the start would hide).
    """

    def __init__(self, start: float, end: float, name: str, enabled: bool = True,
                 interval: float = PROGRESS_INTERVAL, stream=None):
        self.t0, self.end, self.interval = float(start), float(end), interval
        self.stream = stream if stream is not None else sys.stderr
        self.steps, self.time = 0, float(start)
        self._last = time.monotonic()
        self._last_time = self.time
        self.bar = None
        self.lines = enabled and not _isatty(self.stream)
        if enabled and not self.lines:
            from tqdm import tqdm

            self.bar = tqdm(total=self.end - self.t0, unit="s", desc=name, file=self.stream,
                            bar_format="{l_bar}{bar}| {n:.4g}/{total:.4g} s simulated [{elapsed}<{remaining}]")

    def update(self, t: float) -> None:
        """One macro step done, the coupler now at simulated time ``t`` [s]."""
        self.steps += 1
        t = min(float(t), self.end)
        if self.bar is not None:
            self.bar.update(t - self.time)
        self.time = t
        if self.lines:
            now = time.monotonic()
            done = self.time >= self.end * (1 - 1e-12)
            if now - self._last >= self.interval or done:
                print(self.line(now), file=self.stream, flush=True)
                self._last, self._last_time = now, self.time

    def line(self, now: float) -> str:
        from cosim.estimate import format_duration

        rate = (self.time - self._last_time) / max(now - self._last, 1e-9)  # simulated s per wall s, last interval
        left = (self.end - self.time) / rate if rate > 0 else float("inf")
        span = max(self.end - self.t0, 1e-300)
        return (f"cosim: t = {self.time:.4g} s of {self.end:.4g} s ({100.0 * (self.time - self.t0) / span:.0f}%), "
                f"macro step {self.steps}, {rate:.3g} simulated s per s, about {format_duration(left)} left")

    def where(self) -> str:
        """Where a run stopped: the simulated time reached and the macro steps done."""
        return f"at t = {self.time:.4g} s of {self.end:.4g} s (after {self.steps} macro steps)"

    def close(self) -> None:
        if self.bar is not None:
            self.bar.close()


def _isatty(stream) -> bool:
    try:
        return stream.isatty()
    except (AttributeError, ValueError):
        return False


def cmd_run(args) -> int:
    from cosim.estimate import estimate_cost
    from cosim.run import execute, load_restart, partial_path, postprocess

    scene_path = Path(args.scene)
    restart = load_restart(args.restart) if args.restart else None
    scene, out, run, coupler = prepare(args, restart)
    start = 0.0 if restart is None else float(restart.tree["time"])
    try:
        estimate = estimate_cost(scene, run, coupler, probe=restart is None)  # probe steps are restored: bit-neutral
    except (StepFailed, ArithmeticError) as err:  # the first step cannot be taken: the run fails at once
        raise RunFailed(one_line(f"the first step fails: {err or type(err).__name__}; nothing was written")) from None
    print(estimate.line(), flush=True)
    bar = Progress(start, scene.time.end, scene_path.stem, enabled=not args.no_progress)
    args.progress, args.out, args.partial_output = bar, out, partial_path(out)  # for the error handler of main
    summary = execute(scene, run, coupler, out, restart=restart, progress=lambda c, r: bar.update(c.time))
    bar.close()
    print(summary.text)
    problems = summary.problems + postprocess(scene, out)
    if problems:
        raise PostprocessFailed(one_line("; ".join(problems), 240))
    return 0


def cmd_study(args) -> int:
    from cosim.study import cmd_study as run_study

    return run_study(args)



def _run_failure(args, err: BaseException) -> str:
    bar = getattr(args, "progress", None)
    where = ""
    if bar is not None:
        where = f" {bar.where()}"
    kept_in = getattr(args, "partial_output", None) or getattr(args, "out", None)  # where the run loop left the frames
    kept = f"; the frames written so far are in {kept_in}" if kept_in else ""
    return one_line(f"run failed{where}: {err or type(err).__name__}{kept}", 240)


def main(argv=None) -> int:
    args = _parser().parse_args(argv)
    logging.basicConfig(level=logging.INFO if getattr(args, "verbose", False) else logging.WARNING,
                        format="%(name)s: %(message)s")
    commands = {"run": cmd_run, "validate": cmd_validate, "list": cmd_list, "study": cmd_study}
    try:
        return commands[args.command](args)
    except SceneError as err:
        print(f"cosim: {one_line(err)}", file=sys.stderr)
        return EXIT_INPUT
    except RunFailed as err:
        bar = getattr(args, "progress", None)
        done = f"{bar.where()}, " if bar is not None else ""
        print(f"cosim: {one_line(f'run failed {done}{err}', 480)}", file=sys.stderr)  # it names two paths
        return EXIT_RUN_FAILED
    except PostprocessFailed as err:
        print(f"cosim: {err}", file=sys.stderr)
        return EXIT_POSTPROCESS
    except KeyboardInterrupt:
        print("cosim: interrupted" + (f"; the frames written so far are in {args.out}" if getattr(args, "out", None) else ""),
              file=sys.stderr)
        return EXIT_INTERRUPTED
    except (StepFailed, ArithmeticError, MemoryError, OSError, RuntimeError) as err:
        if getattr(args, "progress", None) is None:  # before the first step: the input cannot be run
            if args.debug:
                raise
            print(f"cosim: {one_line(f'{type(err).__name__}: {err}')}", file=sys.stderr)
            return EXIT_INPUT
        print(f"cosim: {_run_failure(args, err)}", file=sys.stderr)
        return EXIT_RUN_FAILED
    except Exception as err:  # a bug: one line unless --debug
        if args.debug:
            raise
        print(f"cosim: unexpected {type(err).__name__}: {one_line(err, 120)} (run with --debug for the traceback)",
              file=sys.stderr)
        return EXIT_UNEXPECTED


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
