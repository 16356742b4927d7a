"""One run of a ``cosim study``: ``cosim run`` in a child process of its own, in a temporary folder
of its own, measured (wall time, ``/stats`` per component, peak memory) and summarised by the
scene's metrics. Executed in this process (``--serial``) or on a dask worker alike, so both give
the same metrics.

Peak memory is the peak resident set size of the run's own process: ``ru_maxrss`` of the rusage
that ``os.wait4`` returns for that child (tracemalloc is not used: it would slow the run).
"""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from cosim.scene import scene_from_dict

STATUS_OK = "ok"


def load_metrics(name: str):
    """The :class:`cosim.study.SceneMetrics` registered as ``name`` in ``cosim.metrics``, or None."""
    ep = available_metrics().get(name)
    return None if ep is None else ep.load()


def available_metrics() -> dict:
    from importlib.metadata import entry_points

    return {ep.name: ep for ep in entry_points(group="cosim.metrics")}


def _child_env() -> dict:
    env = dict(os.environ)
    for var in ("OMP_NUM_THREADS", "NUMBA_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
        env.setdefault(var, "1")  # one thread per run: a worker is one core
    return env


def _last_line(path: Path) -> str:
    lines = [ln.strip() for ln in path.read_text(errors="replace").splitlines() if ln.strip()] if path.exists() else []
    return lines[-1] if lines else ""


def execute_run(spec: dict) -> dict:
    """Run one grid point in a child ``cosim run`` and summarise its run file; never raises.

    ``spec``: ``index``, ``scene`` (the scene dictionary), ``metrics`` (entry name), ``timeout``
    [s] or None, ``keep`` (folder to copy the run file into, or None). Returns the row (status,
    message, measurements, metric values) and the metric profile under ``"_profile"``.
    """
    import tomli_w

    row: dict = {"run": spec["index"], "status": "failed", "message": ""}
    folder = Path(tempfile.mkdtemp(prefix=f"cosim-study-{spec['index']:03d}-"))
    try:
        scene_file, run_file = folder / "scene.toml", folder / "run.h5"
        scene_file.write_text(tomli_w.dumps(spec["scene"]))
        cmd = [sys.executable, "-m", "cosim.cli", "run", str(scene_file), "-o", str(run_file), "--no-progress"]
        with open(folder / "stdout.txt", "wb") as out, open(folder / "stderr.txt", "wb") as err:
            start = time.perf_counter()
            child = subprocess.Popen(cmd, stdout=out, stderr=err, stdin=subprocess.DEVNULL, env=_child_env(), cwd=folder)
            status, usage = _wait(child, spec.get("timeout"))
            row["wall_time_s"] = time.perf_counter() - start
        row["peak_memory_MB"] = usage.ru_maxrss / 1024.0 if usage is not None else float("nan")  # Linux: KiB
        if status is None:
            row.update(status="timeout", message=f"stopped after {spec['timeout']:g} s (--timeout)")
            return row
        code = os.waitstatus_to_exitcode(status)
        if code != 0:
            line = _last_line(folder / "stderr.txt") or _last_line(folder / "stdout.txt")
            line = line.replace(str(folder), "<run folder>")  # the same message wherever the run ran
            row.update(status="refused" if code == 2 else "failed", message=line or f"exit status {code}")
            return row
        scene = scene_from_dict(spec["scene"])
        row.update(run_stats(run_file, round(scene.time.end / scene.coupling.dt)))
        metrics = load_metrics(spec["metrics"])
        if metrics is not None:
            values, profile = metrics.summarise(run_file, scene)
            row.update(values)
            row["_profile"] = profile
        if spec.get("keep"):
            Path(spec["keep"]).mkdir(parents=True, exist_ok=True)
            shutil.copy2(run_file, Path(spec["keep"]) / f"run_{spec['index']:03d}.h5")
        row["status"] = STATUS_OK
    except Exception as err:  # a broken run file or metric is a failed row, not a failed study
        row.update(status="failed", message=f"{type(err).__name__}: {str(err).strip().splitlines()[0] if str(err).strip() else ''}")
    finally:
        shutil.rmtree(folder, ignore_errors=True)
    return row


def _wait(child: subprocess.Popen, timeout: float | None):
    """``(wait status, rusage)`` of the child via ``os.wait4`` (its own peak memory); ``(None, None)``
    if it ran past ``timeout`` [s] and was killed."""
    deadline = None if timeout is None else time.monotonic() + timeout
    while True:
        pid, status, usage = os.wait4(child.pid, os.WNOHANG)
        if pid:
            child.returncode = os.waitstatus_to_exitcode(status)  # reaped here: Popen must not wait again
            return status, usage
        if deadline is not None and time.monotonic() > deadline:
            child.kill()
            os.wait4(child.pid, 0)
            child.returncode = -9
            return None, None
        time.sleep(0.02)


def run_stats(run_file, macro_steps: int) -> dict:
    """Per-component wall time [s] and sub-steps of the whole run, and their total ``component_time_s``
    (the solvers' own time, without start-up, mesh building and output).

    ``/stats`` holds the macro step of each written frame only (every ``output.every``-th, and the
    last), so the totals are the mean over the recorded macro steps times ``macro_steps``: exact
    with ``output.every = 1``, an estimate otherwise (exact when every macro step costs the same).
    ``stats_sampled`` is the fraction of the macro steps recorded.
    """
    import h5py
    import numpy as np

    out = {}
    with h5py.File(run_file, "r") as f:
        n = len(f["time"])
        recorded = 0
        for comp, g in f.get("stats", {}).items():
            if comp == "coupling":  # the coupler's own record (dt, iterations, retries), not a component
                continue
            wall = g["wall_time"][:n]
            seen = np.isfinite(wall)  # frames before a component's first step: NaN
            seen[0] = False  # the initial frame records no macro step (its wall time is 0)
            recorded = max(recorded, int(seen.sum()))
            scale = macro_steps / max(int(seen.sum()), 1)
            out[f"time.{comp}_s"] = float(wall[seen].sum() * scale)
            out[f"substeps.{comp}"] = int(round(g["substeps"][:n][seen].sum() * scale))
        out["frames"] = n
    out["stats_sampled"] = recorded / macro_steps if macro_steps else float("nan")
    out["component_time_s"] = sum(v for k, v in out.items() if k.startswith("time."))
    return out
