"""Command line: ``cosim run SCENE.toml [--set key=value ...] [-o out.h5]``, ``cosim validate``, ``cosim list``.

Exit status: 0 success, 2 bad input (one line on stderr naming the key, the value and what is
allowed; nothing written), 1 a failure during the run (the output holds the frames written so far).
"""

from __future__ import annotations

import argparse
import importlib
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
    from cosim.build import build_coupler, build_run
    from cosim.io import RunWriter

    scene_path = Path(args.scene)
    scene = load_scene(scene_path, args.overrides)
    out = _output_path(scene, scene_path, args.output)
    if not out.parent.exists():
        raise SceneError(f"output {str(out)!r}: folder {str(out.parent)!r} does not exist")
    n_steps = round(scene.time.end / scene.coupling.dt)  # whole: the scene checked it
    run = build_run(scene)  # every input is validated before the output file is opened
    coupler = build_coupler(scene, run)
    show = not args.no_progress and sys.stderr.isatty()
    from tqdm import tqdm

    bar = tqdm(total=n_steps, unit="step", disable=not show, desc=scene_path.stem)
    with RunWriter(out, scene.to_toml(), scene.output.fields, scene.output.particles) as writer:
        if run.mesh is not None:
            writer.write_mesh(run.mesh)
        coupler.initialize()
        writer.write_frame(0.0, coupler.fields)
        every = scene.output.every

        def on_step(c, record):
            bar.update(1)
            k = len(c.records)
            if record.remeshed:
                writer.write_mesh(c.mesh)
            if k % every == 0 or k == n_steps or record.remeshed:
                stats = {name: (record.substeps[name], record.wall[name]) for name in record.substeps}
                writer.write_frame(c.time, c.fields, stats)

        coupler.run(scene.time.end, on_step)
    bar.close()
    total = {}
    for r in coupler.records:
        for name, w in r.wall.items():
            total[name] = total.get(name, 0.0) + w
    summary = ", ".join(f"{k} {v:.2f} s" for k, v in total.items())
    print(f"wrote {out} ({len(coupler.records)} macro steps; wall time {summary})")
    if scene.output.postprocess:
        module, _, func = scene.output.postprocess.partition(":")
        report = getattr(importlib.import_module(module), func or "postprocess")
        report(out, scene)
    return 0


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
