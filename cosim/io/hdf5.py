"""One HDF5 file per run, flushed after every frame, with XDMF sidecars for ParaView (cosim.io.xdmf).

Layout (F frames, M cells, P particles):

- ``/mesh/<epoch>/nodes`` (N, 3) float64 [m], ``cells`` (M, 4) int64, ``cell_kind`` (M,) int8
  (0 fluid, 1 solid), ``cell_particle`` (M,) int64 (−1 for fluid); epoch ``0``, ``1``, … per remesh.
  ``/mesh/<epoch>/node_positions`` (F_e, N, 3): one row per frame of that epoch once the mesh has moved
  in it (0 rows: the nodes stayed at ``nodes``).
- ``/time`` (F,) [s] (attribute ``unit`` = ``"s"``) and ``/frame_epoch`` (F,) int64. ``len(/time)`` is the number of complete frames:
  it is extended last, after the frame's data are written.
- ``/fields/<field name>`` with the frame as first axis (e.g. ``/fields/cell.temperature`` (F, M));
  attributes ``unit`` and ``entity``. Rows of an entity whose size changes at a remesh are padded with NaN.
- ``/particles/position`` (F, P, 3) [m] and ``/particles/radius`` (F, P) [m] when particles are written.
  ``/particles/index`` (P,) int64 (0 … P−1, the point topology of the particle sidecar).
- ``/bonds/pairs`` (B, 2) int64, the two particles of each bond (the rows of ``bond.state``).
- ``/stats/<component>/substeps`` and ``/stats/<component>/wall_time`` (F,) per frame (0 at frame 0).
- ``/checkpoint``: the latest checkpoint (cosim.io.checkpoint), when ``[output] checkpoint_every`` is set.
- root attributes ``scene`` (the scene as TOML text), ``versions`` (package versions, TOML text)
  and ``layout`` (``"thmcosim run file 1"``: how a file written by cosim is recognised).
"""

from __future__ import annotations

from pathlib import Path

import h5py
import numpy as np
from h5py import h5s

from cosim.fields import field_spec

LAYOUT = "thmcosim run file 1"


def is_run_file(path) -> bool:
    """True if ``path`` is an HDF5 file written by cosim (root attribute ``layout``)."""
    try:
        with h5py.File(path, "r") as f:
            return str(f.attrs.get("layout", "")).startswith("thmcosim run file")
    except (OSError, ValueError):
        return False


def package_versions() -> dict[str, str]:
    from importlib.metadata import PackageNotFoundError, version

    out = {}
    for name in ("thmcosim", "numpy", "scipy", "numba", "h5py", "scikit-fem", "CoolProp", "thermo"):
        try:
            out[name] = version(name)
        except PackageNotFoundError:
            pass
    return out


def _write_row(ds, frame: int, row: np.ndarray) -> None:
    """``ds[frame, :r0, :r1, ...] = row`` through h5py's low-level calls (half the cost of the
    high-level indexing per frame, measured in benchmarks/bench_output.py)."""
    arr = np.ascontiguousarray(row).reshape((1, *row.shape))
    space = ds.id.get_space()
    space.select_hyperslab((frame, *([0] * row.ndim)), arr.shape)
    ds.id.write(h5s.create_simple(arr.shape), space, arr)


class RunWriter:
    """Append frames to a run file; every frame is complete on disk when :meth:`write_frame` returns.

    ``sidecar``: write the XDMF sidecars (cosim.io.xdmf) at :meth:`close`, naming this file; a
    writer of a temporary file that is renamed afterwards passes False and writes them after the rename.
    """

    def __init__(self, path, scene_toml: str = "", fields: list[str] | None = None, particles: bool = True,
                 *, sidecar: bool = True, _file=None):
        self.path = Path(path)
        self.only = None if fields is None else set(fields)
        self.particles = particles
        self.sidecar = sidecar
        self.epoch = -1
        self.mesh = None
        self._datasets: dict[str, list] = {}  # name -> [h5py dataset, its shape]
        self._handles: dict = {}
        if _file is not None:  # resume(): an existing run file
            self.file = _file
            self._frame = len(_file["time"])
            return
        self._frame = 0
        self.file = h5py.File(self.path, "w")
        self.file.attrs["scene"] = scene_toml
        self.file.attrs["versions"] = "\n".join(f'{k} = "{v}"' for k, v in package_versions().items())
        self.file.attrs["layout"] = LAYOUT
        self.file.create_dataset("time", shape=(0,), maxshape=(None,), dtype="f8", chunks=(1024,)).attrs["unit"] = "s"
        self.file.create_dataset("frame_epoch", shape=(0,), maxshape=(None,), dtype="i8", chunks=(1024,))
        self.file.flush()

    @classmethod
    def resume(cls, path, frames: int, mesh=None, fields: list[str] | None = None, particles: bool = True,
               *, scene_toml: str | None = None, sidecar: bool = True) -> "RunWriter":
        """Reopen the run file ``path`` to append after its first ``frames`` frames (later ones are
        dropped, and mesh epochs that start after them); ``mesh``: the mesh of the last kept epoch."""
        f = h5py.File(path, "a")
        try:
            truncate_frames(f, frames)
            if scene_toml is not None:
                f.attrs["scene"] = scene_toml
        except Exception:
            f.close()
            raise
        w = cls(path, fields=fields, particles=particles, sidecar=sidecar, _file=f)
        w.epoch = max((int(e) for e in f.get("mesh", {})), default=-1)
        w.mesh = mesh if w.epoch >= 0 else None
        if w.mesh is not None:
            g = f[f"mesh/{w.epoch}"]
            w._epoch_nodes = g["nodes"][()]
            w._first_frame = int(g.attrs["first_frame"])
        f.flush()
        return w

    def write_bonds(self, pairs) -> None:
        """The particle pairs (B, 2) of the bonds, the rows of ``bond.state`` (for the bond sidecar)."""
        if "bonds" in self.file:
            del self.file["bonds"]
        self.file["bonds/pairs"] = np.asarray(pairs, dtype=np.int64).reshape(-1, 2)
        self.file.flush()

    def write_checkpoint(self, tree, **attrs) -> None:
        """Replace ``/checkpoint`` with ``tree`` (cosim.io.checkpoint); attributes ``frames`` and ``epoch``
        say which frames it follows. The previous checkpoint stays until the new one is complete."""
        from cosim.io.checkpoint import write_tree

        f = self.file
        if "checkpoint.new" in f:
            del f["checkpoint.new"]
        g = f.create_group("checkpoint.new")
        write_tree(g, tree, "checkpoint")
        g.attrs.update({"frames": self._frame, "epoch": self.epoch, **attrs})
        f.flush()
        if "checkpoint" in f:
            del f["checkpoint"]
        f.move("checkpoint.new", "checkpoint")
        f.flush()

    # --- mesh -------------------------------------------------------------------------------

    def write_mesh(self, mesh) -> int:
        """Start a new mesh epoch with ``mesh``; returns the epoch number."""
        self.epoch += 1
        g = self.file.create_group(f"mesh/{self.epoch}")
        g["nodes"] = mesh.nodes
        g["cells"] = mesh.cells
        g["cell_kind"] = mesh.cell_kind
        g["cell_particle"] = mesh.cell_particle
        g.create_dataset("node_positions", shape=(0, *mesh.nodes.shape), maxshape=(None, *mesh.nodes.shape),
                         dtype="f8", chunks=(1, *mesh.nodes.shape))
        g.attrs["first_frame"] = self._frame
        self.mesh = mesh
        self._epoch_nodes = np.array(mesh.nodes)
        self._first_frame = int(g.attrs["first_frame"])
        self.file.flush()
        return self.epoch

    # --- frames -----------------------------------------------------------------------------

    def _append(self, name: str, row: np.ndarray, unit: str = "", entity: str = "") -> None:
        """Write ``row`` as frame ``self._frame`` of dataset ``name`` (created, or widened, as needed).

        Dataset handles and shapes are cached: a frame costs one resize and one write per dataset."""
        frame = self._frame
        row = np.ascontiguousarray(row)
        cached = self._datasets.get(name)
        if cached is None:
            f = self.file
            if name not in f:
                maxshape = (None,) + (None,) * row.ndim
                chunks = (1, *[max(1, s) for s in row.shape]) if row.ndim else (1024,)
                fill = np.nan if row.dtype.kind == "f" else 0
                ds = f.create_dataset(name, shape=(0, *row.shape), maxshape=maxshape, dtype=row.dtype, chunks=chunks,
                                      fillvalue=fill)
                ds.attrs["unit"] = unit
                ds.attrs["entity"] = entity
            ds = f[name]
            cached = self._datasets[name] = [ds, tuple(ds.shape)]
        ds, shape = cached
        new = (max(shape[0], frame + 1), *[max(a, b) for a, b in zip(shape[1:], row.shape)])
        if new != shape:
            ds.id.set_extent(new)
            cached[1] = new
        # frames before this dataset existed (or rows beyond a smaller entity) keep the fill value
        _write_row(ds, frame, row)

    def write_frame(self, t: float, fields, stats: dict | None = None, coupling: dict | None = None) -> None:
        """Write the fields of ``fields`` (a FieldStore) at time ``t`` [s], then commit the frame.

        ``stats``: per component ``(sub-steps, wall time [s])`` of the frame's macro step;
        ``coupling``: the coupler's ``dt`` [s], fixed-point ``iterations`` and ``retries`` of that step
        (``/stats/coupling/<key>``)."""
        for name in fields.names():
            if self.only is not None and name not in self.only:
                continue
            spec = field_spec(name)
            self._append(f"fields/{name}", fields[name], spec.unit, spec.entity)
        if self.particles and "particle.position" in fields:
            if "particles/index" not in self.file:
                self.file["particles/index"] = np.arange(len(fields["particle.position"]), dtype=np.int64)
            self._append("particles/position", fields["particle.position"], "m", "particle")
            if "particle.radius" in fields:
                self._append("particles/radius", fields["particle.radius"], "m", "particle")
        for comp, (substeps, wall) in (stats or {}).items():
            self._append(f"stats/{comp}/substeps", np.int64(substeps), "1", "global")
            self._append(f"stats/{comp}/wall_time", np.float64(wall), "s", "global")
        for key, value in (coupling or {}).items():
            unit = "s" if key == "dt" else "1"
            self._append(f"stats/coupling/{key}", np.float64(value) if key == "dt" else np.int64(value), unit, "global")
        if self.mesh is not None:
            self._append_positions()
        # commit: extend the frame axes last, so a reader never sees a half-written frame. The data go to
        # the file first: HDF5 may write its cached metadata in any order on a flush (or an eviction), so
        # without this a run killed mid-flush can leave the frame axes one row ahead of a field
        self.file.flush()
        for name, value in (("frame_epoch", np.int64(self.epoch)), ("time", np.float64(t))):
            ds = self._handle(name)
            ds.id.set_extent((self._frame + 1,))
            _write_row(ds, self._frame, np.asarray(value))
        self._frame += 1
        self.file.flush()

    def _handle(self, name: str):
        ds = self._handles.get(name)
        if ds is None:
            ds = self._handles[name] = self.file[name]
        return ds

    def _append_positions(self) -> None:
        """A row of node positions per frame of the epoch once the mesh has moved (rows of the frames
        before, when it had not, are filled then); a mesh that never moves writes none."""
        g = self._handle(f"mesh/{self.epoch}/node_positions")
        if g.shape[0] == 0 and np.array_equal(self.mesh.nodes, self._epoch_nodes):
            return
        local = self._frame - self._first_frame
        if g.shape[0] < local:
            start = g.shape[0]
            g.resize((local, *g.shape[1:]))
            g[start:local] = self._epoch_nodes
        g.resize((local + 1, *g.shape[1:]))
        g[local] = self.mesh.nodes

    @property
    def frames(self) -> int:
        """Complete frames in the file."""
        return self._frame

    def close(self) -> None:
        """Close the file; then write its sidecars (one pass over the frames) unless ``sidecar=False``."""
        if self.file.id.valid:
            self.file.close()
            if self.sidecar:
                from cosim.io.xdmf import write_sidecars

                write_sidecars(self.path)

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()


def read_run(path) -> dict:
    """The complete frames of a run file as plain arrays: ``time``, ``frame_epoch``, ``fields``,
    ``particles``, ``mesh`` (per epoch), ``scene`` (TOML text). Robust to a run killed mid-write."""
    with h5py.File(path, "r") as f:
        n = len(f["time"])
        out = {"time": f["time"][:n], "frame_epoch": f["frame_epoch"][:n], "scene": f.attrs.get("scene", ""),
               "fields": {}, "particles": {}, "mesh": {}}
        if "fields" in f:
            for name, ds in f["fields"].items():
                out["fields"][name] = ds[: min(n, ds.shape[0])]
        if "particles" in f:
            for name, ds in f["particles"].items():
                if name == "index":
                    continue
                out["particles"][name] = ds[: min(n, ds.shape[0])]
        if "mesh" in f:
            for epoch, g in f["mesh"].items():
                out["mesh"][int(epoch)] = {k: g[k][()] for k in ("nodes", "cells", "cell_kind", "cell_particle")}
        return out


def truncate_frames(f, frames: int) -> None:
    """Keep only the first ``frames`` frames of the open run file ``f`` (every dataset with a frame axis,
    node positions of each epoch); mesh epochs that start at or after ``frames`` are deleted."""
    n = len(f["time"])
    if not 0 <= frames <= n:
        raise ValueError(f"the run file has {n} frames; cannot keep {frames}")
    for name in ("time", "frame_epoch"):
        f[name].resize((frames,))
    for group in ("fields", "particles", "stats"):
        if group not in f:
            continue

        def cut(_, obj):
            if isinstance(obj, h5py.Dataset) and obj.maxshape and obj.maxshape[0] is None and obj.shape[0] > frames:
                obj.resize((frames, *obj.shape[1:]))
        f[group].visititems(cut)
    for epoch in list(f.get("mesh", {})):
        g = f[f"mesh/{epoch}"]
        first = int(g.attrs["first_frame"])
        if first >= frames and int(epoch) > 0:
            del f[f"mesh/{epoch}"]
            continue
        pos = g["node_positions"]
        keep = max(0, min(pos.shape[0], frames - first))
        pos.resize((keep, *pos.shape[1:]))


def write_xdmf(h5file, xdmf_path) -> None:
    """The mesh sidecar of an open run file, written to ``xdmf_path`` (see cosim.io.xdmf)."""
    from cosim.io.xdmf import _write_text, mesh_sidecar

    text = mesh_sidecar(h5file, Path(h5file.filename).name)
    if text is not None:
        _write_text(Path(xdmf_path), text)
