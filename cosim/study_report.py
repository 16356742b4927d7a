"""The results of a ``cosim study``: errors against the chosen reference, the table (CSV, and Parquet
if pyarrow is importable), the Pareto plot (error against wall time, the front drawn), the
convergence plot and the fitted orders. The Pareto plot comes twice: against the run's wall time
(``pareto.png``: start-up, specimen, mesh, run and output, what a user waits for) and against the
components' own step time (``pareto_components.png``: the solver cost alone, which start-up hides
on small scenes).

**Fitted order.** For each numeric varied key and each combination of the other varied values
with at least two runs of finite, positive error, the slope ``p`` of the least-squares line
``log(error) = p log(value) + c`` (``np.polyfit``): the error goes as ``value^p``. For a time step
``p`` is the order of the scheme; for ``mesh.resolution`` (surface points per sphere, so the cell
size goes as ``resolution^(-1/2)``) the order in the cell size is ``-2 p``. The reference run of a
``finest`` study (error 0 by definition) is left out of its own fit.
"""

from __future__ import annotations

import csv
import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from cosim.scene import SceneError, scene_from_dict
from cosim.study import STATUS_OK, Plan, finer_when_smaller, load_metrics, numeric_size

if __import__("sys").version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover
    import tomli as tomllib


@dataclass
class Reference:
    """What the errors of a study are measured against."""

    kind: str  #: "analytic", "finest", "file" or "none" (a scene without metrics: cost only)
    metrics: object = None
    error_name: str = ""  #: the metric reported as ``error``
    file: Path | None = None
    profile: dict | None = None  #: the profile of a reference run file


def resolve_reference(plan: Plan, text: str | None) -> Reference:
    """The reference of ``--reference`` (default: analytic where the scene has it, else finest); one line if impossible."""
    metrics = load_metrics(plan.metrics_name)
    if metrics is None:
        if text is not None:
            raise SceneError(f"--reference {text}: scene {plan.scene_name!r} has no metrics (entry-point group "
                             "cosim.metrics); only time and memory can be measured: drop --reference")
        return Reference("none")
    if text is None:
        text = "analytic" if metrics.analytic_error else "finest"
    if text == "analytic":
        if not metrics.analytic_error:
            raise SceneError(f"--reference analytic: scene {plan.scene_name!r} has no analytic solution; "
                             "use --reference finest or --reference RUN.h5")
        return Reference("analytic", metrics, metrics.analytic_error)
    if text == "finest":
        numeric = [k for k in plan.keys if all(numeric_size(v[k]) is not None for v in plan.values)]
        if not numeric:
            raise SceneError(f"--reference finest: no varied key is numeric ({', '.join(plan.keys)}), so no run is "
                             "finest; use --reference RUN.h5")
        return Reference("finest", metrics, metrics.reference_error)
    path = Path(text)
    if not path.is_file():
        raise SceneError(f"--reference {text!r}: not 'analytic', 'finest' or an existing run file")
    try:
        import h5py

        with h5py.File(path, "r") as f:
            scene_text = f.attrs.get("scene", "")
        scene = scene_from_dict(tomllib.loads(scene_text))
        _, profile = metrics.summarise(path, scene)
    except SceneError as err:
        raise SceneError(f"--reference {text!r}: its scene is invalid ({err})") from None
    except Exception as err:
        raise SceneError(f"--reference {text!r}: cannot be read as a run of this scene ({type(err).__name__}: {err})") from None
    return Reference("file", metrics, metrics.reference_error, path, profile)


# --- errors -------------------------------------------------------------------------------------

def group_key(plan: Plan, k: int, numeric: list[str]) -> tuple:
    return tuple(str(plan.values[k][key]) for key in plan.keys if key not in numeric)


def numeric_keys(plan: Plan) -> list[str]:
    return [key for key in plan.keys if all(numeric_size(v[key]) is not None for v in plan.values)]


def finest_runs(plan: Plan, rows: list[dict]) -> dict[tuple, int]:
    """The finest successful run of each group of runs sharing their non-numeric varied values."""
    numeric = numeric_keys(plan)

    def fineness(k):  # larger tuple = finer
        return tuple(-numeric_size(plan.values[k][key]) if finer_when_smaller(key) else numeric_size(plan.values[k][key])
                     for key in numeric)

    best: dict[tuple, int] = {}
    for k, row in enumerate(rows):
        if row["status"] != STATUS_OK:
            continue
        g = group_key(plan, k, numeric)
        if g not in best or fineness(k) > fineness(best[g]):
            best[g] = k
    return best


def _compare_into(row: dict, reference: Reference, profile: dict, label: str) -> None:
    try:
        row.update(reference.metrics.compare(row["_profile"], profile))
        row["error"] = row.get(reference.error_name, math.nan)
    except Exception as err:  # e.g. a run of another duration than its reference
        row["error"] = math.nan
        row["message"] = f"comparison with {label}: {err}"
    row["reference"] = label


def attach_errors(plan: Plan, rows: list[dict], reference: Reference) -> None:
    """Set ``error`` and ``reference`` on every successful row."""
    if reference.kind == "analytic":
        for row in rows:
            if row["status"] == STATUS_OK:
                row["error"] = row.get(reference.error_name, math.nan)
                row["reference"] = "analytic"
    elif reference.kind == "file":
        for row in rows:
            if row["status"] == STATUS_OK:
                _compare_into(row, reference, reference.profile, f"file {reference.file}")
    elif reference.kind == "finest":
        numeric = numeric_keys(plan)
        best = finest_runs(plan, rows)
        for k, row in enumerate(rows):
            if row["status"] == STATUS_OK:
                ref = best[group_key(plan, k, numeric)]
                _compare_into(row, reference, rows[ref]["_profile"], f"run {ref}")
                row["is_reference"] = ref == k


# --- fitted orders and the Pareto front --------------------------------------------------------

def fitted_orders(plan: Plan, rows: list[dict]) -> list[dict]:
    """Slope of log(error) against log(value) per numeric key and group of the other keys (module docstring)."""
    out = []
    for key in numeric_keys(plan):
        others = [k for k in plan.keys if k != key]
        groups: dict[tuple, list[int]] = {}
        for k, row in enumerate(rows):
            err = row.get("error", math.nan)
            if row["status"] == STATUS_OK and not row.get("is_reference") and np.isfinite(err) and err > 0:
                groups.setdefault(tuple(str(plan.values[k][o]) for o in others), []).append(k)
        for g, members in groups.items():
            x = np.array([numeric_size(plan.values[k][key]) for k in members])
            if len(np.unique(x)) < 2:
                continue
            y = np.array([rows[k]["error"] for k in members])
            slope = float(np.polyfit(np.log(x), np.log(y), 1)[0])
            out.append({"key": key, "others": ", ".join(f"{o}={v}" for o, v in zip(others, g)), "order": slope,
                        "points": len(members)})
    return out


def pareto_front(times, errors) -> np.ndarray:
    """Indices of the runs no other run beats in both wall time and error, by increasing time."""
    times, errors = np.asarray(times, float), np.asarray(errors, float)
    front, best = [], math.inf
    for k in np.lexsort((errors, times)):
        if errors[k] < best:
            front.append(int(k))
            best = errors[k]
    return np.array(front, dtype=int)


# --- outputs ------------------------------------------------------------------------------------

def columns(plan: Plan, rows: list[dict]) -> list[str]:
    first = ["run", "status", *plan.keys, "error", "reference", "wall_time_s", "component_time_s", "peak_memory_MB"]
    rest = sorted({c for r in rows for c in r if not c.startswith("_") and c not in first and c != "message"},
                  key=lambda c: (not c.startswith(("time.", "substeps.")), c))
    return first + rest + ["message"]


def _cell(plan: Plan, k: int, key: str):
    """A varied value for the table: a number as a number (typed in Parquet), anything else as given."""
    v = plan.values[k][key]
    return v if isinstance(v, (int, float)) and not isinstance(v, bool) else plan.points[k][key]


def write_table(plan: Plan, rows: list[dict], out: Path) -> list[Path]:
    cols = columns(plan, rows)
    table = [{**{k: _cell(plan, r["run"], k) for k in plan.keys}, **{c: r.get(c, "") for c in cols if c not in plan.keys}}
             for r in rows]
    written = [out / "study.csv"]
    with open(written[0], "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=cols)
        w.writeheader()
        w.writerows(table)
    try:
        import pyarrow as pa
        import pyarrow.parquet as pq
    except ImportError:
        return written
    data = {}
    for c in cols:
        vals = [t[c] for t in table]
        if all(isinstance(v, (int, float, bool)) or v == "" for v in vals) and any(v != "" for v in vals):
            vals = [math.nan if v == "" else float(v) for v in vals]
        else:
            vals = [str(v) for v in vals]
        data[c] = vals
    pq.write_table(pa.table(data), out / "study.parquet")
    return written + [out / "study.parquet"]


def _figure():
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=(6.4, 4.4), dpi=100)
    FigureCanvasAgg(fig)
    return fig


def _label(plan: Plan, k: int) -> str:
    return ", ".join(f"{key.rsplit('.', 1)[-1]}={plan.points[k][key]}" for key in plan.keys)


COSTS = {"wall_time_s": "wall time of the run [s]", "component_time_s": "time in the components' steps [s]"}


def plot_pareto(plan: Plan, rows: list[dict], reference: Reference, path: Path, cost: str = "wall_time_s") -> Path | None:
    """Error against ``cost`` (a column of :data:`COSTS`), one point per run, the front drawn."""
    ok = [k for k, r in enumerate(rows) if r["status"] == STATUS_OK and np.isfinite(r.get("error", math.nan)) and r["error"] > 0
          and np.isfinite(r.get(cost, math.nan)) and r[cost] > 0]
    if not ok:
        return None
    t = np.array([rows[k][cost] for k in ok])
    e = np.array([rows[k]["error"] for k in ok])
    fig = _figure()
    ax = fig.add_subplot()
    ax.loglog(t, e, "o", color="C0", ms=5)
    for tk, ek, k in zip(t, e, ok):
        note = ax.annotate(_label(plan, k), (tk, ek), fontsize=6, xytext=(3, 3), textcoords="offset points",
                           annotation_clip=False)
        note.set_in_layout(False)  # long labels must not squeeze the axes in tight_layout
    front = pareto_front(t, e)
    ax.step(t[front], e[front], where="post", color="C3", lw=1.2, label="Pareto front")
    ax.set_xlabel(COSTS[cost])
    ax.set_ylabel(f"{reference.error_name} (vs {reference.kind})")
    ax.set_title(f"{plan.scene_name}: error against cost", fontsize=10)
    ax.legend(fontsize=8)
    ax.grid(alpha=0.3, which="both")
    fig.tight_layout()
    fig.savefig(path)
    return path


def plot_convergence(plan: Plan, rows: list[dict], orders: list[dict], reference: Reference, path: Path) -> Path | None:
    if not orders:
        return None
    keys = sorted({o["key"] for o in orders}, key=plan.keys.index)
    fig = _figure()
    fig.set_size_inches(6.4 * min(len(keys), 2), 4.4)
    for a, key in enumerate(keys[:2]):
        ax = fig.add_subplot(1, min(len(keys), 2), a + 1)
        others = [k for k in plan.keys if k != key]
        for c, o in enumerate(o for o in orders if o["key"] == key):
            members = [k for k, r in enumerate(rows) if r["status"] == STATUS_OK and not r.get("is_reference")
                       and np.isfinite(r.get("error", math.nan)) and r["error"] > 0
                       and ", ".join(f"{n}={plan.values[k][n]}" for n in others) == o["others"]]
            x = np.array([numeric_size(plan.values[k][key]) for k in members])
            y = np.array([rows[k]["error"] for k in members])
            order = np.argsort(x)
            ax.loglog(x[order], y[order], "o-", color=f"C{c}", ms=4,
                      label=f"{o['others'] or 'all'}: slope {o['order']:.2f}")
        ax.set_xlabel(key + (" (product of entries)" if any(isinstance(v[key], list) for v in plan.values) else ""))
        ax.set_ylabel(f"{reference.error_name} (vs {reference.kind})")
        ax.legend(fontsize=7)
        ax.grid(alpha=0.3, which="both")
    fig.suptitle(f"{plan.scene_name}: convergence, fitted slopes (np.polyfit on log-log)", fontsize=10)
    fig.tight_layout()
    fig.savefig(path)
    return path


@dataclass
class StudyResult:
    plan: Plan
    rows: list[dict]
    reference: Reference
    orders: list[dict]
    files: list[Path] = field(default_factory=list)

    def summary(self) -> str:
        p = self.plan
        lines = [f"{p.scene_name}: {len(self.rows)} runs, {sum(r['status'] == STATUS_OK for r in self.rows)} ok; "
                 f"error = {self.reference.error_name or '(no metrics)'} against {self.reference.kind}"]
        for r in self.rows:
            err = r.get("error", math.nan)
            lines.append(f"  run {r['run']:>3} {_label(p, r['run']):<40} {r['status']:<8} "
                         + (f"error {err:.4g}  " if isinstance(err, float) and np.isfinite(err) else "")
                         + (f"{r['wall_time_s']:.2f} s  {r['peak_memory_MB']:.0f} MB" if "wall_time_s" in r else "")
                         + (f"  {r['message']}" if r.get("message") else ""))
        for o in self.orders:
            lines.append(f"  fitted slope d log(error) / d log({o['key']}) = {o['order']:.3f} ({o['points']} runs"
                         + (f"; {o['others']}" if o["others"] else "") + ")")
        lines.append("wrote " + ", ".join(str(f) for f in self.files))
        return "\n".join(lines)


def finish(plan: Plan, rows: list[dict], reference: Reference, out: Path) -> StudyResult:
    """Errors, table, plots and orders of a finished study, written to ``out``."""
    if reference.kind != "none":
        attach_errors(plan, rows, reference)
    orders = fitted_orders(plan, rows) if reference.kind != "none" else []
    files = write_table(plan, rows, out)
    if orders:
        with open(out / "orders.csv", "w", newline="") as f:
            w = csv.DictWriter(f, fieldnames=["key", "others", "order", "points"])
            w.writeheader()
            w.writerows(orders)
        files.append(out / "orders.csv")
    for made in (plot_pareto(plan, rows, reference, out / "pareto.png"),
                 plot_pareto(plan, rows, reference, out / "pareto_components.png", "component_time_s"),
                 plot_convergence(plan, rows, orders, reference, out / "convergence.png")):
        if made is not None:
            files.append(made)
    for r in rows:
        r.pop("_profile", None)
    return StudyResult(plan, rows, reference, orders, files)
