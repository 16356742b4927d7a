"""One HDF5 file per run, flushed after every frame, with an XDMF sidecar for ParaView.

Layout (F frames, M cells, P particles):

- ``/mesh/<epoch>/nodes`` (N, 3) float64 [m], ``cells`` (M, 4) int64, ``cell_kind`` (M,) int8
  (0 fluid, 1 solid), ``cell_particle`` (M,) int64 (−1 for fluid); epoch ``0``, ``1``, … per remesh.
  A moving mesh also writes ``/mesh/<epoch>/node_positions`` (F_e, N, 3), one row per frame of that epoch.
- ``/time`` (F,) [s] and ``/frame_epoch`` (F,) int64. ``len(/time)`` is the number of complete frames:
  it is extended last, after the frame's data are written.
- ``/fields/<field name>`` with the frame as first axis (e.g. ``/fields/cell.temperature`` (F, M));
  attributes ``unit`` and ``entity``. Rows of an entity whose size changes at a remesh are padded with NaN.
- ``/particles/position`` (F, P, 3) [m] and ``/particles/radius`` (F, P) [m] when particles are written.
- ``/stats/<component>/substeps`` and ``/stats/<component>/wall_time`` (F,) per frame.
- root attributes ``scene`` (the scene as TOML text) and ``versions`` (package versions, TOML text).
"""

from __future__ import annotations

from pathlib import Path

import h5py
import numpy as np

from cosim.fields import field_spec


def package_versions() -> dict[str, str]:
    from importlib.metadata import PackageNotFoundError, version

    out = {}
    for name in ("thmcosim", "numpy", "scipy", "numba", "h5py", "scikit-fem", "CoolProp", "thermo"):
        try:
            out[name] = version(name)
        except PackageNotFoundError:
            pass
    return out


class RunWriter:
    """Append frames to a run file; every frame is complete on disk when :meth:`write_frame` returns."""

    def __init__(self, path, scene_toml: str = "", fields: list[str] | None = None, particles: bool = True):
        self.path = Path(path)
        self.file = h5py.File(self.path, "w")
        self.file.attrs["scene"] = scene_toml
        self.file.attrs["versions"] = "\n".join(f'{k} = "{v}"' for k, v in package_versions().items())
        self.file.attrs["layout"] = "thmcosim run file 1"
        self.file.create_dataset("time", shape=(0,), maxshape=(None,), dtype="f8", chunks=(1024,))
        self.file.create_dataset("frame_epoch", shape=(0,), maxshape=(None,), dtype="i8", chunks=(1024,))
        self.only = None if fields is None else set(fields)
        self.particles = particles
        self.epoch = -1
        self.mesh = None
        self.file.flush()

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
        g.attrs["first_frame"] = len(self.file["time"])
        self.mesh = mesh
        self.file.flush()
        return self.epoch

    # --- frames -----------------------------------------------------------------------------

    def _append(self, name: str, row: np.ndarray, unit: str = "", entity: str = "") -> None:
        f = self.file
        frame = len(f["time"])
        row = np.asarray(row)
        if name not in f:
            maxshape = (None,) + (None,) * row.ndim
            chunks = (1, *[max(1, s) for s in row.shape]) if row.ndim else (1024,)
            fill = np.nan if row.dtype.kind == "f" else 0
            ds = f.create_dataset(name, shape=(0, *row.shape), maxshape=maxshape, dtype=row.dtype, chunks=chunks, fillvalue=fill)
            ds.attrs["unit"] = unit
            ds.attrs["entity"] = entity
        ds = f[name]
        shape = list(ds.shape)
        shape[0] = frame + 1
        for k, s in enumerate(row.shape):
            shape[k + 1] = max(shape[k + 1], s)
        if tuple(shape) != ds.shape:
            ds.resize(tuple(shape))
        # frames before this dataset existed (or rows beyond a smaller entity) keep the fill value
        ds[(frame, *[slice(0, s) for s in row.shape])] = row

    def write_frame(self, t: float, fields, stats: dict | None = None) -> None:
        """Write the fields of ``fields`` (a FieldStore) at time ``t`` [s], then commit the frame."""
        for name in fields.names():
            if self.only is not None and name not in self.only:
                continue
            spec = field_spec(name)
            self._append(f"fields/{name}", fields[name], spec.unit, spec.entity)
        if self.particles and "particle.position" in fields:
            self._append("particles/position", fields["particle.position"], "m", "particle")
            if "particle.radius" in fields:
                self._append("particles/radius", fields["particle.radius"], "m", "particle")
        for comp, (substeps, wall) in (stats or {}).items():
            self._append(f"stats/{comp}/substeps", np.int64(substeps), "1", "global")
            self._append(f"stats/{comp}/wall_time", np.float64(wall), "s", "global")
        if self.mesh is not None:
            g = self.file[f"mesh/{self.epoch}/node_positions"]
            g.resize((g.shape[0] + 1, *g.shape[1:]))
            g[-1] = self.mesh.nodes
        # commit: extend the frame axes last, so a reader never sees a half-written frame
        for name, value in (("frame_epoch", self.epoch), ("time", t)):
            ds = self.file[name]
            ds.resize((ds.shape[0] + 1,))
            ds[-1] = value
        self.file.flush()
        if self.mesh is not None:
            write_xdmf(self.file, self.path.with_suffix(".xdmf"))

    def close(self) -> None:
        if self.file.id.valid:
            self.file.close()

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
                out["particles"][name] = ds[: min(n, ds.shape[0])]
        if "mesh" in f:
            for epoch, g in f["mesh"].items():
                out["mesh"][int(epoch)] = {k: g[k][()] for k in ("nodes", "cells", "cell_kind", "cell_particle")}
        return out


def write_xdmf(h5file, xdmf_path) -> None:
    """An XDMF 3 sidecar: a temporal collection of the mesh with every cell field per frame."""
    name = Path(h5file.filename).name
    n = len(h5file["time"])
    times = h5file["time"][:n]
    epochs = h5file["frame_epoch"][:n]
    cell_fields = [k for k, ds in h5file.get("fields", {}).items() if ds.attrs.get("entity") == "cell" and ds.ndim == 2]
    grids = []
    first = {}
    for frame in range(n):
        e = int(epochs[frame])
        g = h5file[f"mesh/{e}"]
        first.setdefault(e, frame)
        m, nn = g["cells"].shape[0], g["nodes"].shape[0]
        local = frame - int(g.attrs["first_frame"])
        attrs = []
        for fname in cell_fields:
            width = h5file[f"fields/{fname}"].shape[1]
            attrs.append(
                f'<Attribute Name="{fname}" Center="Cell"><DataItem ItemType="HyperSlab" Dimensions="{m}">'
                f'<DataItem Dimensions="3 2" Format="XML">{frame} 0 1 1 1 {m}</DataItem>'
                f'<DataItem Dimensions="{n} {width}" Format="HDF">{name}:/fields/{fname}</DataItem></DataItem></Attribute>'
            )
        for extra in ("cell_kind", "cell_particle"):
            attrs.append(f'<Attribute Name="{extra}" Center="Cell"><DataItem Dimensions="{m}" NumberType="Int" '
                         f'Precision="{g[extra].dtype.itemsize}" Format="HDF">{name}:/mesh/{e}/{extra}</DataItem></Attribute>')
        npos = g["node_positions"].shape[0]
        geometry = (
            f'<DataItem ItemType="HyperSlab" Dimensions="{nn} 3"><DataItem Dimensions="3 3" Format="XML">{local} 0 0 1 1 1 1 {nn} 3</DataItem>'
            f'<DataItem Dimensions="{npos} {nn} 3" Format="HDF">{name}:/mesh/{e}/node_positions</DataItem></DataItem>'
            if 0 <= local < npos else f'<DataItem Dimensions="{nn} 3" Format="HDF">{name}:/mesh/{e}/nodes</DataItem>'
        )
        grids.append(
            f'<Grid Name="frame {frame}" GridType="Uniform"><Time Value="{times[frame]!r}"/>'
            f'<Topology TopologyType="Tetrahedron" NumberOfElements="{m}"><DataItem Dimensions="{m} 4" NumberType="Int" '
            f'Precision="8" Format="HDF">{name}:/mesh/{e}/cells</DataItem></Topology>'
            f'<Geometry GeometryType="XYZ">{geometry}</Geometry>{"".join(attrs)}</Grid>'
        )
    text = ('<?xml version="1.0"?>\n<Xdmf Version="3.0"><Domain><Grid Name="run" GridType="Collection" '
            'CollectionType="Temporal">\n' + "\n".join(grids) + "\n</Grid></Domain></Xdmf>\n")
    tmp = Path(str(xdmf_path) + ".tmp")
    tmp.write_text(text)
    tmp.replace(xdmf_path)
