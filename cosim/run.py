"""The run loop: drive a coupler to ``time.end``, writing frames, checkpoints and the run file safely.

Safety of the output (what a failed or killed run leaves):

- frames go to ``<stem>.partial.h5`` beside the target ``<stem>.h5``; only a run that reaches its end
  renames it onto the target, so a failed or killed run never touches an earlier result and
  keeps its frames (and its last checkpoint) in the partial file for inspection or ``--restart``;
- the target must end in ``.h5`` / ``.hdf5``, must not be the scene file or a folder, and must not
  be an existing file that cosim did not write (unless ``overwrite``);
- derived files are named from the stem with other suffixes (``<stem>.xdmf``,
  ``<stem>.particles.xdmf``, ``<stem>.bonds.xdmf``, ``<stem>.png``), so they never collide with the
  run file; the sidecars are written once, after the rename (linear in the frame count).

Frames: the initial frame, then every ``[output] every`` macro steps, or at each multiple of
``[output] interval`` [s] (exactly at those times when the coupler's ``run`` takes ``stop_times``,
else at the first step that reaches one), and the last step and every remesh. Checkpoints:
every ``[output] checkpoint_every`` macro steps the coupler's state (couplers/checkpoint.py, found
through the entry-point group ``cosim.checkpoint``) replaces ``/checkpoint`` in the run file.
"""

from __future__ import annotations

import importlib
import inspect
import math
import shutil
from dataclasses import dataclass, field
from importlib.metadata import entry_points
from pathlib import Path

import h5py
import numpy as np

from cosim.io import RunWriter, is_run_file, write_sidecars
from cosim.io.checkpoint import CheckpointError, mesh_from_tree, read_tree
from cosim.scene import SceneError

RUN_SUFFIXES = (".h5", ".hdf5")
CHECKPOINT_GROUP = "cosim.checkpoint"


class RunFailed(RuntimeError):
    """A run that stopped before its end; the message is one line saying where its frames are kept."""


@dataclass
class RunSummary:
    path: Path
    steps: int
    frames: int
    wall: dict[str, float]
    problems: list[str] = field(default_factory=list)  #: one line each: derived files that failed

    @property
    def text(self) -> str:
        wall = ", ".join(f"{k} {v:.2f} s" for k, v in self.wall.items())
        return f"wrote {self.path} ({self.steps} macro steps, {self.frames} frames; wall time {wall})"


# --- paths -----------------------------------------------------------------------------------

def partial_path(out) -> Path:
    """``<stem>.partial.h5`` beside ``<stem>.h5``: where a run writes until it has finished."""
    out = Path(out)
    return out.with_name(f"{out.stem}.partial{out.suffix}")


def check_output_path(out, scene_path=None, overwrite: bool = False) -> None:
    """SceneError (one line naming the path) unless ``out`` may receive a run file."""
    out = Path(out)
    if out.suffix.lower() not in RUN_SUFFIXES:
        raise SceneError(f"output {str(out)!r}: a run file must end in .h5 or .hdf5")
    if out.is_dir():
        raise SceneError(f"output {str(out)!r} is a folder; give a file name ending in .h5")
    if not out.parent.exists():
        raise SceneError(f"output {str(out)!r}: folder {str(out.parent)!r} does not exist")
    if scene_path is not None and out.exists() and Path(scene_path).exists() and out.samefile(scene_path):
        raise SceneError(f"output {str(out)!r} is the scene file; give another output file")
    if out.name.endswith(f".partial{out.suffix}"):
        raise SceneError(f"output {str(out)!r}: names ending in .partial{out.suffix} are kept for unfinished runs")
    if out.exists() and not overwrite and not is_run_file(out):
        raise SceneError(f"output {str(out)!r} exists and was not written by cosim; remove it or pass --overwrite")


# --- restart ---------------------------------------------------------------------------------

@dataclass
class Restart:
    """The last checkpoint of a run file: its tree and the frames written before it."""

    path: Path
    tree: dict
    frames: int
    time: float

    def mesh(self):
        return None if self.tree["mesh"] is None else mesh_from_tree(self.tree["mesh"])


def load_restart(path) -> Restart:
    """The checkpoint of the run file ``path``; SceneError (one line) if there is none."""
    path = Path(path)
    if not path.is_file():
        partial = partial_path(path)
        hint = f" (a killed run left {partial}: restart from it)" if partial.is_file() else ""
        raise SceneError(f"--restart {str(path)!r}: no such file{hint}")
    if not is_run_file(path):
        raise SceneError(f"--restart {str(path)!r}: not a run file written by cosim")
    with h5py.File(path, "r") as f:
        if "checkpoint" not in f:
            raise SceneError(f"--restart {str(path)!r}: the run file has no checkpoint; "
                             "set [output] checkpoint_every to write them")
        g = f["checkpoint"]
        return Restart(path, read_tree(g), int(g.attrs["frames"]), float(g.attrs.get("time", math.nan)))


def _checkpoint_functions():
    eps = {ep.name: ep for ep in entry_points(group=CHECKPOINT_GROUP)}
    if not {"checkpoint", "restore"} <= set(eps):
        raise SceneError(f"no checkpoint functions installed (entry-point group {CHECKPOINT_GROUP})")
    return eps["checkpoint"].load(), eps["restore"].load()


def build(scene, restart: Restart | None = None):
    """``(run, coupler)`` for ``scene``; on a restart the coupler is built on the checkpoint's mesh."""
    from cosim.build import build_coupler, build_run

    run = build_run(scene)
    if restart is not None:
        t = float(restart.tree["time"])
        if not scene.time.end > t:
            raise SceneError(f"time.end = {scene.time.end}: the checkpoint of {str(restart.path)!r} is at t = {t} s; "
                             "give a later end to continue")
        names = sorted(restart.tree["components"])
        if names != sorted(c.name for c in run.components):
            raise SceneError(f"--restart {str(restart.path)!r}: its checkpoint holds {names}, "
                             f"the scene has {sorted(c.name for c in run.components)}")
        if (run.mesh is None) != (restart.tree["mesh"] is None):
            raise SceneError(f"--restart {str(restart.path)!r}: the checkpoint and the scene disagree on the mesh")
        if run.mesh is not None:
            saved = restart.tree["mesh"]
            if int(saved["epoch"]) == 0 and not np.array_equal(saved["cells"], run.mesh.cells):
                raise SceneError(f"--restart {str(restart.path)!r}: its mesh ({len(saved['cells'])} cells) is not "
                                 f"this scene's ({run.mesh.n_cells} cells)")
            run.mesh = restart.mesh()
    return run, build_coupler(scene, run)


# --- the loop --------------------------------------------------------------------------------

def _takes_stop_times(run_method) -> bool:
    try:
        return "stop_times" in inspect.signature(run_method).parameters
    except (TypeError, ValueError):
        return False


def _stats(record) -> dict:
    return {name: (record.substeps[name], record.wall[name]) for name in record.substeps}


def _coupling_stats(record) -> dict:
    """The macro step's length [s], fixed-point iterations and retries (a coupler's StepRecord)."""
    return {"dt": float(getattr(record, "dt", 0.0)), "iterations": int(getattr(record, "iterations", 1)),
            "retries": int(getattr(record, "retries", 0))}


def _open(scene, run, coupler, partial: Path, restart: Restart | None, restore) -> RunWriter:
    o = scene.output
    if restart is None:
        writer = RunWriter(partial, scene.to_toml(), o.fields, o.particles, sidecar=False)
        try:
            if run.mesh is not None:
                writer.write_mesh(run.mesh)
            coupler.initialize()
            bonds = getattr(run.specimen, "bonds", None)
            if bonds is not None and len(bonds) and coupler.fields.size("bond") == len(bonds):
                writer.write_bonds(bonds)
            writer.write_frame(coupler.time, coupler.fields, {c.name: (0, 0.0) for c in coupler.components},
                               {"dt": 0.0, "iterations": 0, "retries": 0})
        except BaseException:
            writer.close()
            raise
        return writer
    if not (partial.exists() and partial.resolve() == restart.path.resolve()):
        shutil.copyfile(restart.path, partial)
    coupler.initialize()
    try:
        restore(coupler, restart.tree)
    except (CheckpointError, ValueError, KeyError, TypeError) as err:
        msg = (str(err).strip().splitlines() or [type(err).__name__])[0]
        raise SceneError(f"--restart {str(restart.path)!r}: its checkpoint does not fit this scene ({msg})") from None
    return RunWriter.resume(partial, restart.frames, coupler.mesh, o.fields, o.particles,
                            scene_toml=scene.to_toml(), sidecar=False)


def execute(scene, run, coupler, out_path, *, restart: Restart | None = None, progress=None) -> RunSummary:
    """Run ``coupler`` to ``scene.time.end`` writing the run file ``out_path`` safely (module docstring).

    ``restart``: continue from that checkpoint (frames after it are dropped). ``progress(coupler,
    record)`` is called after each macro step, once its frame and checkpoint are on disk.
    Raises :class:`RunFailed` (one line) if the run stops early; the partial file keeps its frames.
    """
    out = Path(out_path)
    partial = partial_path(out)
    o = scene.output
    end = float(scene.time.end)
    want_checkpoints = o.checkpoint_every is not None or restart is not None
    checkpoint, restore = _checkpoint_functions() if want_checkpoints else (None, None)
    try:
        writer = _open(scene, run, coupler, partial, restart, restore)
    except SceneError:
        raise
    except Exception as err:  # a component that cannot start (its initialisation failed)
        what = (str(err).strip().splitlines() or [type(err).__name__])[0]
        raise RunFailed(f"run did not start: {what}" + (f"; {out} is unchanged" if out.exists() else "")) from err
    interval = o.interval
    next_out = [math.inf if interval is None else interval * (math.floor(coupler.time / interval + 1e-9) + 1)]

    def on_step(c, record):
        k = len(c.records)
        last = c.time >= end * (1 - 1e-12)
        if record.remeshed:
            writer.write_mesh(c.mesh)
        if interval is None:
            due = k % o.every == 0
        else:
            due = c.time >= next_out[0] * (1 - 1e-12)
            if due:
                next_out[0] = interval * (math.floor(c.time / interval + 1e-9) + 1)
        if due or last or record.remeshed:
            writer.write_frame(c.time, c.fields, _stats(record), _coupling_stats(record))
        if o.checkpoint_every is not None and k % o.checkpoint_every == 0:
            try:
                writer.write_checkpoint(checkpoint(c), time=c.time)
            except CheckpointError as err:
                raise RunFailed(f"checkpoint: {err}") from None
        if progress is not None:
            progress(c, record)

    try:
        if interval is not None and _takes_stop_times(coupler.run):
            k0 = math.floor(coupler.time / interval + 1e-9) + 1
            stops = [interval * k for k in range(k0, math.floor(end / interval + 1e-9) + 1)]
            coupler.run(end, on_step, stops)
        else:
            coupler.run(end, on_step)
    except BaseException as err:
        frames = writer.frames
        writer.close()
        what = "interrupted" if isinstance(err, KeyboardInterrupt) else (str(err).strip().splitlines() or [type(err).__name__])[0]
        if isinstance(err, RunFailed):
            what = str(err)
        raise RunFailed(f"run stopped at t = {coupler.time:.6g} s: {what}; its {frames} frames are kept in {partial}"
                        + (f"; {out} is unchanged" if out.exists() else "")) from err
    frames = writer.frames
    writer.close()
    partial.replace(out)
    summary = RunSummary(out, len(coupler.records), frames, _wall(coupler.records))
    try:
        write_sidecars(out)
    except Exception as err:  # the run file is complete; a sidecar is derived and reported
        summary.problems.append(f"the XDMF sidecar of {out} could not be written: {type(err).__name__}: {err}")
    return summary


def _wall(records) -> dict[str, float]:
    total: dict[str, float] = {}
    for r in records:
        for name, w in r.wall.items():
            total[name] = total.get(name, 0.0) + w
    return total


def postprocess(scene, out) -> list[str]:
    """Call the scene's ``[output] postprocess`` on the finished run file; its failure as one line."""
    spec = scene.output.postprocess
    if not spec:
        return []
    module, _, func = spec.partition(":")
    try:
        report = getattr(importlib.import_module(module), func or "postprocess")
        report(out, scene)
    except KeyError as err:  # the report reads a field the run did not write
        return [f"postprocess {spec!r} failed: {err} is not in {out} (is it in output.fields?); the run file is complete"]
    except Exception as err:
        msg = (str(err).strip().splitlines() or [""])[0]
        return [f"postprocess {spec!r} failed ({type(err).__name__}: {msg}); the run file {out} is complete"]
    return []
