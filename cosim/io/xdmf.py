"""XDMF 3 sidecars of a run file, for ParaView (and VTK's ``vtkXdmfReader``).

Written once, when a run file is closed (cost linear in the number of frames; never per frame):

- ``<stem>.xdmf``: the shared mesh (tetrahedra), one grid per frame, with every cell field of
  ``/fields`` and ``cell_kind`` / ``cell_particle``; the node positions of that frame when the mesh
  moves;
- ``<stem>.particles.xdmf``: the particles as points (``/particles/position``) with the radius and
  every ``particle.*`` field of that frame as point data (mechanics-only runs have no mesh, but
  have this);
- ``<stem>.bonds.xdmf``: the bonds as two-point lines between particle centres (``/bonds/pairs``)
  with ``bond.state`` per line, when the run file holds bonds.

Times are written as plain decimal numbers (``repr(float)``), which VTK's reader needs.
"""

from __future__ import annotations

from pathlib import Path

import h5py
import numpy as np


def sidecar_paths(run_path) -> dict[str, Path]:
    """The sidecars of the run file ``<stem>.h5``: ``mesh``, ``particles`` and ``bonds`` paths.

    Their suffixes differ from ``.h5`` / ``.hdf5``, so a sidecar never overwrites its run file."""
    p = Path(run_path)
    return {"mesh": p.with_suffix(".xdmf"), "particles": p.with_suffix(".particles.xdmf"),
            "bonds": p.with_suffix(".bonds.xdmf")}


def _hyperslab(file: str, dataset: str, frame: int, shape: tuple, number: str = "Float", precision: int = 8,
               rows: int | None = None) -> str:
    """Row ``frame`` of ``dataset`` (shape (F, R, ...)) as an XDMF hyperslab DataItem; ``rows``: only
    the first that many entities (rows past them are the NaN padding of a larger epoch)."""
    row = tuple(shape[1:]) if rows is None else (rows, *shape[2:])
    dims = " ".join(str(s) for s in row)
    nd = len(shape)
    start = " ".join([str(frame)] + ["0"] * (nd - 1))
    stride = " ".join(["1"] * nd)
    count = " ".join(["1"] + [str(s) for s in row])
    full = " ".join(str(s) for s in shape)
    return (f'<DataItem ItemType="HyperSlab" Dimensions="{dims}" Type="HyperSlab">'
            f'<DataItem Dimensions="3 {nd}" Format="XML">{start} {stride} {count}</DataItem>'
            f'<DataItem Dimensions="{full}" NumberType="{number}" Precision="{precision}" Format="HDF">'
            f'{file}:{dataset}</DataItem></DataItem>')


def _number(dtype) -> tuple[str, int]:
    dtype = np.dtype(dtype)
    kind = {"f": "Float", "i": "Int", "u": "UInt"}.get(dtype.kind, "Float")
    if kind == "Int" and dtype.itemsize == 1:
        kind = "Char"
    if kind == "UInt" and dtype.itemsize == 1:
        kind = "UChar"
    return kind, dtype.itemsize


def _attribute(name: str, center: str, item: str, ncomp: int) -> str:
    kind = "Scalar" if ncomp == 1 else ("Vector" if ncomp == 3 else "Matrix")
    return f'<Attribute Name="{name}" AttributeType="{kind}" Center="{center}">{item}</Attribute>'


def _document(grids: list[str]) -> str:
    return ('<?xml version="1.0"?>\n<Xdmf Version="3.0"><Domain><Grid Name="run" GridType="Collection" '
            'CollectionType="Temporal">\n' + "\n".join(grids) + "\n</Grid></Domain></Xdmf>\n")


def _write_text(path: Path, text: str) -> None:
    tmp = Path(str(path) + ".tmp")
    tmp.write_text(text)
    tmp.replace(path)


def _field_rows(h5file, entity: str, n: int) -> list[tuple[str, tuple]]:
    out = []
    for k, ds in h5file.get("fields", {}).items():
        if ds.attrs.get("entity") == entity and ds.ndim >= 2 and ds.shape[0] >= n:
            out.append((k, ds.shape, ds.dtype))
    return out


def mesh_sidecar(h5file, name: str) -> str | None:
    """The text of the mesh sidecar of an open run file (``name``: the run file's name in the text)."""
    n = len(h5file["time"])
    if "mesh" not in h5file or n == 0:
        return None
    times = h5file["time"][:n]
    epochs = h5file["frame_epoch"][:n]
    fields = _field_rows(h5file, "cell", n)
    meta = {}
    for e in np.unique(epochs):
        g = h5file[f"mesh/{int(e)}"]
        meta[int(e)] = (g["cells"].shape[0], g["nodes"].shape[0], int(g.attrs["first_frame"]),
                        g["node_positions"].shape[0], g["cell_kind"].dtype, g["cell_particle"].dtype)
    grids = []
    for frame in range(n):
        e = int(epochs[frame])
        m, nn, first, npos, kind_dtype, part_dtype = meta[e]
        attrs = []
        for fname, shape, dtype in fields:
            if shape[1] < m:
                continue
            number, precision = _number(dtype)
            item = _hyperslab(name, f"/fields/{fname}", frame, shape, number, precision, rows=m)
            attrs.append(_attribute(fname, "Cell", item, int(np.prod(shape[2:], dtype=int))))
        for extra, dtype in (("cell_kind", kind_dtype), ("cell_particle", part_dtype)):
            number, precision = _number(dtype)
            attrs.append(_attribute(extra, "Cell", f'<DataItem Dimensions="{m}" NumberType="{number}" '
                                    f'Precision="{precision}" Format="HDF">{name}:/mesh/{e}/{extra}</DataItem>', 1))
        local = frame - first
        geometry = (_hyperslab(name, f"/mesh/{e}/node_positions", local, (npos, nn, 3)) if 0 <= local < npos else
                    f'<DataItem Dimensions="{nn} 3" NumberType="Float" Precision="8" Format="HDF">{name}:/mesh/{e}/nodes</DataItem>')
        grids.append(
            f'<Grid Name="frame {frame}" GridType="Uniform"><Time Value="{float(times[frame])!r}"/>'
            f'<Topology TopologyType="Tetrahedron" NumberOfElements="{m}"><DataItem Dimensions="{m} 4" NumberType="Int" '
            f'Precision="8" Format="HDF">{name}:/mesh/{e}/cells</DataItem></Topology>'
            f'<Geometry GeometryType="XYZ">{geometry}</Geometry>{"".join(attrs)}</Grid>')
    return _document(grids)


def particle_sidecars(h5file, name: str) -> tuple[str | None, str | None]:
    """The texts of the particle (points) and bond (lines) sidecars of an open run file."""
    n = len(h5file["time"])
    if "particles/position" not in h5file or n == 0 or h5file["particles/position"].shape[0] < n:
        return None, None
    times = h5file["time"][:n]
    pos = h5file["particles/position"]
    p = pos.shape[1]
    point_fields = [(f"/particles/{k}", f"particle.{k}", ds.shape, ds.dtype) for k, ds in h5file["particles"].items()
                    if k not in ("position", "index") and ds.shape[0] >= n]
    point_fields += [(f"/fields/{k}", k, s, d) for k, s, d in _field_rows(h5file, "particle", n)
                     if k not in ("particle.position", "particle.radius")]
    bonds = h5file["bonds/pairs"].shape[0] if "bonds/pairs" in h5file else 0
    state = h5file["fields/bond.state"] if "fields/bond.state" in h5file else None
    points, lines = [], []
    for frame in range(n):
        t = f'<Time Value="{float(times[frame])!r}"/>'
        geometry = f'<Geometry GeometryType="XYZ">{_hyperslab(name, "/particles/position", frame, pos.shape)}</Geometry>'
        attrs = "".join(
            _attribute(label, "Node", _hyperslab(name, path, frame, shape, *_number(dtype)),
                       int(np.prod(shape[2:], dtype=int)))
            for path, label, shape, dtype in point_fields if shape[1] == p)
        points.append(f'<Grid Name="frame {frame}" GridType="Uniform">{t}'
                      f'<Topology TopologyType="Polyvertex" NumberOfElements="{p}" NodesPerElement="1">'
                      f'<DataItem Dimensions="{p}" NumberType="Int" Precision="8" Format="HDF">{name}:/particles/index'
                      f'</DataItem></Topology>{geometry}{attrs}</Grid>')
        if bonds:
            battr = ""
            if state is not None and state.shape[0] >= n and state.shape[1] == bonds:
                battr = _attribute("bond.state", "Cell", _hyperslab(name, "/fields/bond.state", frame, state.shape,
                                                                    *_number(state.dtype)), 1)
            lines.append(f'<Grid Name="frame {frame}" GridType="Uniform">{t}'
                         f'<Topology TopologyType="Polyline" NumberOfElements="{bonds}" NodesPerElement="2">'
                         f'<DataItem Dimensions="{bonds} 2" NumberType="Int" Precision="8" Format="HDF">'
                         f'{name}:/bonds/pairs</DataItem></Topology>{geometry}{battr}</Grid>')
    return _document(points), (_document(lines) if bonds else None)


def write_sidecars(run_path, h5file=None) -> list[Path]:
    """Write every sidecar of the run file ``run_path`` beside it; returns the paths written.

    ``h5file``: the run file already open (e.g. still being written), else it is opened read-only."""
    run_path = Path(run_path)
    if h5file is None:
        with h5py.File(run_path, "r") as f:
            return write_sidecars(run_path, f)
    name = run_path.name
    paths = sidecar_paths(run_path)
    points, lines = particle_sidecars(h5file, name)
    written = []
    for key, text in (("mesh", mesh_sidecar(h5file, name)), ("particles", points), ("bonds", lines)):
        if text is not None:
            _write_text(paths[key], text)
            written.append(paths[key])
    return written
