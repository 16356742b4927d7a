"""``cosim study SCENE.toml --vary KEY=V1,V2,... [--vary ...]``: the speed-accuracy trade of a scene, measured.

The grid is the product of the ``--vary`` values, each combination applied to the scene as
overrides (after the ``--set`` ones common to every run). Every grid point is validated before any
run starts — the scene schema, then each component backend's own options (as ``cosim validate``
does) — so a key not in the schema or a value that fails validation is one line and exit 2.

Each run is ``cosim run`` in a child process of its own, in a temporary folder of its own (removed
afterwards unless ``--keep-runs``). Measured per run:

- ``wall_time_s``: the child process from start to exit (imports, specimen, mesh, run, output);
- ``time.<component>_s`` and ``substeps.<component>``: each component's own ``step`` time and
  sub-step count over the run, from ``/stats`` in the run file (which records the macro steps of
  the written frames: with ``output.every > 1`` the mean per recorded macro step times the number
  of macro steps, see :func:`cosim.study_run.run_stats`);
- ``peak_memory_MB``: the peak resident set size of the run's own process (``ru_maxrss`` of the
  rusage that ``os.wait4`` returns for that child; tracemalloc is not used, it would slow the run).

The scene's metrics (entry-point group ``cosim.metrics``, one per scene name, the scene file's stem;
see :class:`SceneMetrics` and ``scenarios/metrics.py``) turn each run file into named values and a
small profile. The error of a run is, by ``--reference``:

- ``analytic``: against the scene's analytic solution (refused, one line, for a scene without one);
- ``finest``: against the finest run of the grid among the runs that share its non-numeric values
  (so each backend or scheme is compared with its own finest run). Finer is larger for every
  numeric key but ``dt`` and ``safety`` (finer is smaller); a list value (``mesh.structured``)
  counts by the product of its entries;
- a run file ``RUN.h5``: against that run.

Runs go to dask.distributed: by default a LocalCluster of processes (``--workers``, default the
cores available, one thread each), ``--scheduler ADDRESS`` an existing cluster (start one with
``dask scheduler`` and, on each machine with this project installed, ``dask worker ADDRESS
--nthreads 1 --nworkers N``), ``--serial`` one after another from this process without dask. A run
is the same child process in every mode, so the metrics are identical. A failed run is a row with
its status and the last line it printed; the study goes on. Outputs in ``-o`` (default
``study/``): ``study.csv`` (and ``study.parquet`` if pyarrow is importable), ``pareto.png`` and
``pareto_components.png`` (error against wall time, and against the components' own time),
``convergence.png`` and ``orders.csv`` (see :mod:`cosim.study_report`).
"""

from __future__ import annotations

import copy
import itertools
import json
import os
import sys
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Callable

from cosim.scene import SceneError, apply_overrides, parse_value, scene_from_dict
from cosim.study_run import STATUS_OK, available_metrics, execute_run, load_metrics  # noqa: F401 (re-exported)

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover
    import tomli as tomllib

#: numeric keys whose last part is one of these are finer when smaller (all others: when larger)
FINER_WHEN_SMALLER = ("dt", "safety")


@dataclass(frozen=True)
class SceneMetrics:
    """How a scene's run files are judged (registered in the entry-point group ``cosim.metrics``).

    ``summarise(run_path, scene)`` returns ``(values, profile)``: named floats (the analytic errors
    among them, where the scene has an analytic solution) and a small dict of arrays and floats
    that ``compare(profile, reference_profile)`` turns into named errors against a reference run.
    """

    summarise: Callable
    compare: Callable
    analytic_error: str | None  #: name of the error vs the analytic solution in ``values``; None: no analytic solution
    reference_error: str  #: name of the main error in ``compare``'s result


# --- the grid --------------------------------------------------------------------------------

def split_values(text: str) -> list[str]:
    """``"1,2,[3, 4]"`` -> ``["1", "2", "[3, 4]"]``: commas inside brackets or quotes do not split."""
    parts, depth, quote, start = [], 0, None, 0
    for k, ch in enumerate(text):
        if quote:
            quote = None if ch == quote else quote
        elif ch in "\"'":
            quote = ch
        elif ch in "[{":
            depth += 1
        elif ch in "]}":
            depth -= 1
        elif ch == "," and depth == 0:
            parts.append(text[start:k])
            start = k + 1
    parts.append(text[start:])
    return [p.strip() for p in parts]


def parse_vary(items: list[str]) -> dict[str, list[str]]:
    """``["mesh.resolution=16,24"]`` -> ``{"mesh.resolution": ["16", "24"]}`` (values as text)."""
    grid: dict[str, list[str]] = {}
    for item in items:
        key, sep, values = item.partition("=")
        key = key.strip()
        if not sep or not key or not values.strip():
            raise SceneError(f"--vary {item!r}: expected KEY=V1,V2,..., e.g. mesh.resolution=16,24,32")
        if key in grid:
            raise SceneError(f"--vary {key}: given twice; list all its values in one --vary")
        texts = split_values(values)
        if any(not t for t in texts):
            raise SceneError(f"--vary {item!r}: an empty value; separate values by single commas")
        grid[key] = texts
    if not grid:
        raise SceneError("cosim study: give at least one --vary KEY=V1,V2,...")
    return grid


def grid_points(grid: dict[str, list[str]]) -> list[dict[str, str]]:
    """The product of the varied values, the last key varying fastest."""
    keys = list(grid)
    return [dict(zip(keys, combo)) for combo in itertools.product(*(grid[k] for k in keys))]


def numeric_size(value) -> float | None:
    """A varied value as a number for ordering and fits: a number itself, a list of numbers the
    product of its entries (``mesh.structured = [20, 1, 1]`` -> 20), anything else None."""
    if isinstance(value, bool):
        return None
    if isinstance(value, (int, float)):
        return float(value)
    if isinstance(value, list) and value and all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in value):
        size = 1.0
        for v in value:
            size *= float(v)
        return size
    return None


def finer_when_smaller(key: str) -> bool:
    return key.rsplit(".", 1)[-1] in FINER_WHEN_SMALLER


# --- validation, before any run ----------------------------------------------------------------

@dataclass
class Plan:
    """A validated study: the scene text and name, the grid points and their scene dictionaries."""

    scene_path: Path
    scene_name: str
    metrics_name: str
    base: dict  #: the scene file's dictionary with the --set overrides
    keys: list[str]
    points: list[dict[str, str]]  #: the varied values as text, per run
    values: list[dict]  #: the varied values parsed, per run
    scenes: list[dict]  #: the full scene dictionary of each run (output settings of the study applied)


def _run_dict(base: dict, point: dict[str, str]) -> dict:
    data = apply_overrides(base, [f"{k}={v}" for k, v in point.items()])
    out = data.setdefault("output", {})
    if not isinstance(out, dict):
        raise SceneError("output: must be a table")
    out.pop("file", None)
    out.pop("postprocess", None)  # the study reads the run file itself; no per-run plots
    return data


def validate_point(data: dict, point: dict[str, str], specimens: dict) -> None:
    """The scene schema, then each backend's own options (as ``cosim validate``); SceneError naming the run."""
    from cosim.build import build_components, build_specimen

    label = ", ".join(f"{k}={v}" for k, v in point.items())
    try:
        scene = scene_from_dict(data)
        key = json.dumps([scene.specimen.model_dump(mode="json"), {k: m.model_dump(mode="json") for k, m in scene.materials.items()},
                          scene.mesh.structured], sort_keys=True, default=str)
        if key not in specimens:
            specimens[key] = build_specimen(scene)
        build_components(scene, specimens[key])
    except SceneError as err:
        raise SceneError(f"--vary {label}: {err}") from None
    except Exception as err:  # a specimen or backend that fails on this input: still one line
        reason = str(err).strip().splitlines()[0] if str(err).strip() else ""
        raise SceneError(f"--vary {label}: {type(err).__name__}: {reason}") from None


def plan_study(scene_path, vary: list[str], sets: list[str] | None = None, validate: bool = True) -> Plan:
    """Read the scene, build the grid and (``validate``) check every point with :func:`validate_plan`;
    SceneError (one line) on bad input."""
    scene_path = Path(scene_path)
    if not scene_path.exists():
        raise SceneError(f"scene file {str(scene_path)!r} does not exist")
    try:
        raw = tomllib.loads(scene_path.read_text())
    except tomllib.TOMLDecodeError as err:
        raise SceneError(f"{scene_path}: not valid TOML ({err})") from None
    base = apply_overrides(raw, sets or [])
    grid = parse_vary(vary)
    points = grid_points(grid)
    scenes = [_run_dict(base, point) for point in points]
    values = [{k: parse_value(v) for k, v in p.items()} for p in points]
    plan = Plan(scene_path, scene_path.stem, metrics_name(scene_path.stem, base), base, list(grid), points, values, scenes)
    if validate:
        validate_plan(plan)
    return plan


def validate_plan(plan: Plan) -> None:
    """Every grid point against the scene schema and its backends' options (specimens built once per distinct one)."""
    specimens: dict = {}
    for point, data in zip(plan.points, plan.scenes):
        validate_point(data, point, specimens)


def metrics_name(stem: str, base: dict) -> str:
    """The scene's metrics entry: its file's stem, else the module of its ``output.postprocess``."""
    names = available_metrics()
    if stem in names:
        return stem
    post = str((base.get("output") or {}).get("postprocess") or "")
    module = post.partition(":")[0].rsplit(".", 1)[-1]
    return module if module in names else stem


# --- the study ---------------------------------------------------------------------------------

def execute(plan: Plan, *, serial=False, scheduler=None, workers=None, timeout=None, keep=None, progress=True) -> list[dict]:
    """Run every grid point (serially, on a LocalCluster or on ``scheduler``); rows in grid order."""
    from tqdm import tqdm

    specs = [{"index": k, "scene": copy.deepcopy(s), "metrics": plan.metrics_name, "timeout": timeout,
              "keep": None if keep is None else str(keep)} for k, s in enumerate(plan.scenes)]
    bar = tqdm(total=len(specs), unit="run", desc=plan.scene_name, disable=not progress)
    rows: dict[int, dict] = {}
    try:
        if serial:
            for spec in specs:
                rows[spec["index"]] = execute_run(spec)
                bar.update(1)
        else:
            _execute_on_dask(specs, rows, bar, scheduler, workers)
    finally:
        bar.close()
    return [rows[k] for k in range(len(specs))]


def _execute_on_dask(specs, rows, bar, scheduler, workers) -> None:
    levels = _quiet_distributed()
    client = cluster = None
    try:
        client, cluster = connect(scheduler, workers)
        from dask.distributed import as_completed

        tag = f"{os.getpid()}-{time.time_ns()}"
        futures = {client.submit(execute_run, spec, pure=False, key=f"cosim-run-{spec['index']}-{tag}"): spec
                   for spec in specs}
        for future in as_completed(futures):
            spec = futures[future]
            try:
                rows[spec["index"]] = future.result()
            except Exception as err:  # the worker died: the run is a failed row
                rows[spec["index"]] = {"run": spec["index"], "status": "failed",
                                       "message": f"worker: {type(err).__name__}: {err}"}
            bar.update(1)
    finally:
        if client is not None:
            client.close()
        if cluster is not None:
            cluster.close()
        for logger, level in levels.items():
            logger.setLevel(level)


def _quiet_distributed() -> dict:
    """Raise dask.distributed's loggers to ERROR (its start/stop chatter is not the study's output);
    returns their previous levels."""
    import logging

    try:
        import distributed  # noqa: F401 (its loggers exist once it is imported)
    except ImportError:
        return {}
    names = ["distributed"] + [n for n in logging.root.manager.loggerDict if n.startswith("distributed.")]
    levels = {logging.getLogger(n): logging.getLogger(n).level for n in names}
    for logger in levels:
        logger.setLevel(logging.ERROR)
    return levels


def connect(scheduler: str | None, workers: int | None, timeout: float = 10.0):
    """A dask Client: to ``scheduler`` (SceneError, one line, if none answers), else to a new
    LocalCluster of ``workers`` processes with one thread each. Returns ``(client, cluster or None)``."""
    import logging

    try:
        from dask.distributed import Client, LocalCluster
    except ImportError:
        raise SceneError("cosim study: dask.distributed is not installed (pip install 'thmcosim[study]'), or use --serial") from None
    if scheduler:
        try:
            return Client(scheduler, timeout=f"{timeout}s"), None
        except (OSError, TimeoutError, ValueError) as err:
            reason = str(err).strip().splitlines()[0] if str(err).strip() else type(err).__name__
            raise SceneError(f"--scheduler {scheduler!r}: no dask scheduler answers there ({reason})") from None
    n = workers or default_workers()
    cluster = LocalCluster(n_workers=n, threads_per_worker=1, processes=True, dashboard_address=None,
                           silence_logs=logging.ERROR)
    return Client(cluster), cluster


def default_workers() -> int:
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except AttributeError:  # pragma: no cover - not Linux
        return max(1, os.cpu_count() or 1)


def check_scheduler(scheduler: str, timeout: float = 10.0) -> None:
    """Exit 2 before any run when nothing answers at ``scheduler`` within ``timeout`` [s]."""
    client, _ = connect(scheduler, None, timeout)
    client.close()


# --- command line -------------------------------------------------------------------------------

def add_parser(sub) -> None:
    """The ``study`` subcommand's arguments (added to ``cosim``'s subparsers)."""
    st = sub.add_parser("study", help="run a grid of scene variants; table and plots of error against cost")
    st.add_argument("scene", help="scene TOML file")
    st.add_argument("--vary", action="append", default=[], metavar="KEY=V1,V2,...",
                    help="a scene key and its values (repeatable; the grid is their product)")
    st.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE",
                    help="override applied to every run, e.g. to shrink the scene (repeatable)")
    st.add_argument("--reference", default=None, metavar="analytic|finest|RUN.h5",
                    help="what errors are measured against (default: analytic where the scene has it, else finest)")
    st.add_argument("-o", "--output", default="study", help="output folder (default: study/)")
    mode = st.add_mutually_exclusive_group()
    mode.add_argument("--serial", action="store_true", help="run one after another from this process, without dask")
    mode.add_argument("--scheduler", metavar="ADDRESS", help="an existing dask scheduler, e.g. tcp://host:8786")
    st.add_argument("--connect-timeout", type=float, default=10.0, metavar="SECONDS",
                    help="how long to wait for --scheduler to answer (default 10 s)")
    st.add_argument("--workers", type=int, default=None, help="LocalCluster workers (default: the cores available)")
    st.add_argument("--timeout", type=float, default=None, help="stop a run after this many seconds (a 'timeout' row)")
    st.add_argument("--keep-runs", action="store_true", help="keep the run files in OUTPUT/runs/")
    st.add_argument("--no-progress", action="store_true", help="no progress bar")


def cmd_study(args) -> int:
    from cosim import study_report

    if args.workers is not None and args.workers < 1:
        raise SceneError(f"--workers = {args.workers}: must be at least 1")
    if args.timeout is not None and args.timeout <= 0:
        raise SceneError(f"--timeout = {args.timeout}: must be positive")
    plan = plan_study(args.scene, args.vary, args.overrides, validate=False)
    reference = study_report.resolve_reference(plan, args.reference)  # the cheap refusals first
    validate_plan(plan)
    out = Path(args.output)
    if out.exists() and not out.is_dir():
        raise SceneError(f"-o {str(out)!r}: exists and is not a folder")
    if args.scheduler:
        check_scheduler(args.scheduler, args.connect_timeout)
    out.mkdir(parents=True, exist_ok=True)
    rows = execute(plan, serial=args.serial, scheduler=args.scheduler, workers=args.workers, timeout=args.timeout,
                   keep=out / "runs" if args.keep_runs else None, progress=not args.no_progress and sys.stderr.isatty())
    result = study_report.finish(plan, rows, reference, out)
    print(result.summary())
    return 0
