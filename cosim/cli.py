"""Command line: ``cosim run SCENE.toml [--set key=value ...] [-o out.h5]``, ``cosim validate``, ``cosim list``.

Exit status: 0 success, 2 bad input (one line on stderr naming the key, the value and what is
allowed; nothing written), 3 a run that failed mid-way (its frames are kept in ``<stem>.partial.h5``;
an earlier ``<stem>.h5`` is unchanged) or whose post-processing failed after the run file was closed.
"""

from __future__ import annotations

import argparse
import logging
import sys
from pathlib import Path

from cosim.scene import SceneError, load_scene

log = logging.getLogger("cosim")


def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="cosim", description="thmcosim: thermo-hydro-mechanical co-simulation")
    sub = p.add_subparsers(dest="command", required=True)
    run = sub.add_parser("run", help="run a scene and write its HDF5 output")
    run.add_argument("scene", help="scene TOML file")
    run.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE",
                     help="override a scene value, e.g. --set thermal.scheme=implicit (repeatable)")
    run.add_argument("-o", "--output", help="output HDF5 file (default: [output] file, else <scene>.h5)")
    run.add_argument("--restart", metavar="RUN.h5", help="continue from the last checkpoint of this run file "
                     "(frames after it are dropped); the result is written safely to the output file")
    run.add_argument("--overwrite", action="store_true", help="replace an existing output file not written by cosim")
    run.add_argument("--no-progress", action="store_true", help="no progress bar")
    run.add_argument("-v", "--verbose", action="store_true")
    val = sub.add_parser("validate", help="check a scene without running it")
    val.add_argument("scene")
    val.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE")
    sub.add_parser("list", help="list the registered component backends and coupling schemes")
    from cosim.study import add_parser as add_study_parser

    add_study_parser(sub)
    return p


def _output_path(scene, scene_path: Path, explicit: str | None) -> Path:
    if explicit:
        return Path(explicit)
    if scene.output.file:
        return Path(scene.output.file)
    return Path(scene_path.stem + ".h5")


def cmd_validate(args) -> int:
    from cosim.build import build_components, build_specimen

    scene = load_scene(args.scene, args.overrides)
    specimen = build_specimen(scene)
    build_components(scene, specimen)
    print(f"{args.scene}: valid ({', '.join(scene.physics())}; {specimen.n_particles} spheres)")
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
    return 0


def cmd_run(args) -> int:
    from cosim.run import RunFailed, build, check_output_path, execute, load_restart, postprocess

    scene_path = Path(args.scene)
    scene = load_scene(scene_path, args.overrides)
    out = _output_path(scene, scene_path, args.output)
    check_output_path(out, scene_path, overwrite=args.overwrite)
    restart = load_restart(args.restart) if args.restart else None
    run, coupler = build(scene, restart)  # every input is validated before the output file is opened
    start = 0.0 if restart is None else restart.tree["time"]
    show = not args.no_progress and sys.stderr.isatty()
    from tqdm import tqdm

    bar = tqdm(total=round((scene.time.end - start) / scene.coupling.dt), unit="step", disable=not show,
               desc=scene_path.stem)
    try:
        summary = execute(scene, run, coupler, out, restart=restart, progress=lambda c, r: bar.update(1))
    except RunFailed as err:
        bar.close()
        print(f"cosim: {err}", file=sys.stderr)
        return 3
    bar.close()
    print(summary.text)
    problems = summary.problems + postprocess(scene, out)
    for line in problems:
        print(f"cosim: {line}", file=sys.stderr)
    return 3 if problems else 0


def cmd_study(args) -> int:
    from cosim.study import cmd_study as run_study

    return run_study(args)


def main(argv=None) -> int:
    args = _parser().parse_args(argv)
    logging.basicConfig(level=logging.INFO if getattr(args, "verbose", False) else logging.WARNING,
                        format="%(name)s: %(message)s")
    commands = {"run": cmd_run, "validate": cmd_validate, "list": cmd_list, "study": cmd_study}
    try:
        return commands[args.command](args)
    except SceneError as err:
        print(f"cosim: {err}", file=sys.stderr)
        return 2


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
