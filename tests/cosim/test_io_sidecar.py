"""XDMF sidecars read by VTK's own reader (vtkXdmfReader, the one ParaView uses): every frame's time,
the cells and the cell fields of the mesh sidecar; the particles (points with radius) and bonds
(lines with bond.state) of a mechanics-only run; the sidecar written once, at close."""

from pathlib import Path

import h5py
import numpy as np
import pytest

from cosim.cli import main
from cosim.fields import FieldStore
from cosim.io import RunWriter, sidecar_paths
from cosim.mesh import SharedMesh

vtk = pytest.importorskip("vtk")
from vtkmodules.vtkCommonExecutionModel import vtkStreamingDemandDrivenPipeline  # noqa: E402

SCENARIOS = Path(__file__).resolve().parents[2] / "scenarios"


def _read(path):
    """(times, reader) of an XDMF file as VTK sees it."""
    vtk.vtkObject.GlobalWarningDisplayOff()
    r = vtk.vtkXdmfReader()
    r.SetFileName(str(path))
    r.UpdateInformation()
    times = r.GetOutputInformation(0).Get(vtkStreamingDemandDrivenPipeline.TIME_STEPS())
    return list(times or []), r


def _at(reader, t):
    reader.UpdateTimeStep(t)
    return reader.GetOutputDataObject(0)


def _array(data, name):
    from vtkmodules.util.numpy_support import vtk_to_numpy

    arr = data.GetArray(name)
    assert arr is not None, f"no array {name!r}"
    return vtk_to_numpy(arr)


def test_vtk_reads_every_frame_and_the_cell_fields(tmp_path):
    mesh = SharedMesh.structured_box([[0, 0, 0], [1, 1, 1]], (2, 2, 3), solid=False)
    f = FieldStore({"cell": mesh.n_cells})
    path = tmp_path / "run.h5"
    times = [0.0, 0.1, 0.25, 10.0, 1e-7]  # not integers, one tiny: the sidecar must print them exactly
    times.sort()
    with RunWriter(path) as w:
        w.write_mesh(mesh)
        for k, t in enumerate(times):
            f["cell.temperature"] = 300.0 + k + np.arange(mesh.n_cells) / 100
            w.write_frame(t, f)
        assert not sidecar_paths(path)["mesh"].exists()  # not per frame: written at close
    text = sidecar_paths(path)["mesh"].read_text()
    assert "np.float64" not in text
    got, reader = _read(sidecar_paths(path)["mesh"])
    assert got == times  # every frame, times bit for bit
    for k, t in enumerate(times):
        grid = _at(reader, t)
        assert grid.GetNumberOfCells() == mesh.n_cells and grid.GetNumberOfPoints() == len(mesh.nodes)
        temp = _array(grid.GetCellData(), "cell.temperature")
        assert np.array_equal(temp, 300.0 + k + np.arange(mesh.n_cells) / 100)  # frame k's own row
        assert np.array_equal(_array(grid.GetCellData(), "cell_kind"), mesh.cell_kind)
    with h5py.File(path) as h:
        assert h["time"].attrs["unit"] == "s"
        assert h["mesh/0/node_positions"].shape[0] == 0  # a static mesh stores its nodes once


def test_moving_mesh_frames_have_their_own_node_positions(tmp_path):
    mesh = SharedMesh.structured_box([[0, 0, 0], [1, 1, 1]], (2, 2, 2), solid=False)
    f = FieldStore({"cell": mesh.n_cells})
    f["cell.temperature"] = np.zeros(mesh.n_cells)
    path = tmp_path / "moving.h5"
    nodes0 = mesh.nodes.copy()
    with RunWriter(path) as w:
        w.write_mesh(mesh)
        w.write_frame(0.0, f)
        w.write_frame(1.0, f)  # not moved yet
        mesh.move_nodes(nodes0 * 1.5, 1.0)
        w.write_frame(2.0, f)
    with h5py.File(path) as h:
        pos = h["mesh/0/node_positions"][()]
    assert pos.shape[0] == 3 and np.array_equal(pos[0], nodes0) and np.array_equal(pos[2], nodes0 * 1.5)
    _, reader = _read(sidecar_paths(path)["mesh"])
    from vtkmodules.util.numpy_support import vtk_to_numpy

    # exact: VTK reads the float64 node positions of each frame as written
    assert np.array_equal(vtk_to_numpy(_at(reader, 0.0).GetPoints().GetData()), nodes0)
    assert np.array_equal(vtk_to_numpy(_at(reader, 2.0).GetPoints().GetData()), nodes0 * 1.5)


def test_mechanics_only_run_has_particle_and_bond_sidecars(tmp_path):
    out = tmp_path / "bar.h5"
    assert main(["run", str(SCENARIOS / "uniaxial_tension_bar.toml"), "--no-progress", "--set", "time.end=1.5e-4",
                 "--set", "output.postprocess=''", "-o", str(out)]) == 0
    paths = sidecar_paths(out)
    assert not paths["mesh"].exists()  # mechanics only: no mesh
    with h5py.File(out) as h:
        n_particles = h["particles/position"].shape[1]
        n_bonds = h["bonds/pairs"].shape[0]
        state = h["fields/bond.state"][()]
        times = list(h["time"][:])
        radius = h["particles/radius"][()]
        wall = h["stats/mechanics/wall_time"][()]
    assert wall[0] == 0.0 and np.all(np.isfinite(wall))  # frame 0 took no step: 0 s, not NaN
    got, reader = _read(paths["particles"])
    assert got == times and len(times) == 4
    pts = _at(reader, times[-1])
    assert pts.GetNumberOfPoints() == n_particles
    assert np.array_equal(_array(pts.GetPointData(), "particle.radius"), radius[-1])
    got, reader = _read(paths["bonds"])
    assert got == times
    lines = _at(reader, times[-1])
    assert lines.GetNumberOfCells() == n_bonds and n_bonds > 0
    assert np.array_equal(_array(lines.GetCellData(), "bond.state"), state[-1])
