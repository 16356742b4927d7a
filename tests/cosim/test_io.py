"""Run files: layout, round trip, and a run killed with SIGKILL mid-way (issue 2 item 7)."""

import os
import signal
import subprocess
import sys
import textwrap
import time
from xml.etree import ElementTree

import h5py
import numpy as np

from cosim.fields import FieldStore
from cosim.io import RunWriter, read_run
from cosim.mesh import SharedMesh


def test_layout_and_round_trip(tmp_path):
    mesh = SharedMesh.structured_box([[0, 0, 0], [1, 1, 1]], (2, 2, 2))
    f = FieldStore({"cell": mesh.n_cells, "particle": 3})
    path = tmp_path / "run.h5"
    with RunWriter(path, scene_toml="[time]\nend = 2.0\n") as w:
        w.write_mesh(mesh)
        for k in range(3):
            f["cell.temperature"] = np.full(mesh.n_cells, 300.0 + k)
            f["particle.position"] = np.full((3, 3), float(k))
            f["particle.radius"] = np.ones(3)
            w.write_frame(float(k), f, {"thermal": (2, 0.01)})
    r = read_run(path)
    assert np.array_equal(r["time"], [0.0, 1.0, 2.0])
    assert r["fields"]["cell.temperature"].shape == (3, mesh.n_cells)
    assert np.allclose(r["fields"]["cell.temperature"][:, 0], [300, 301, 302])
    assert r["particles"]["position"].shape == (3, 3, 3)
    assert np.array_equal(r["mesh"][0]["cells"], mesh.cells)
    assert "end = 2.0" in r["scene"]
    with h5py.File(path) as h:
        assert h["fields/cell.temperature"].attrs["unit"] == "K"
        assert "numpy" in h.attrs["versions"]
        assert list(h["stats/thermal/substeps"][:]) == [2, 2, 2]
    root = ElementTree.parse(path.with_suffix(".xdmf")).getroot()  # well-formed XML
    grids = root.findall("./Domain/Grid/Grid")
    assert len(grids) == 3
    names = [a.get("Name") for a in grids[0].findall("Attribute")]
    assert "cell.temperature" in names and "cell_kind" in names
    # every HDF reference names a dataset that exists in the run file
    with h5py.File(path) as h:
        for item in root.iter("DataItem"):
            if item.get("Format") == "HDF":
                assert item.text.split(":", 1)[1] in h


def test_killed_run_leaves_complete_frames(tmp_path):
    path = tmp_path / "killed.h5"
    script = textwrap.dedent(f"""
        import numpy as np, sys
        from cosim.fields import FieldStore
        from cosim.io import RunWriter
        from cosim.mesh import SharedMesh
        mesh = SharedMesh.structured_box([[0, 0, 0], [1, 1, 1]], (8, 8, 8))
        f = FieldStore({{"cell": mesh.n_cells}})
        w = RunWriter({str(path)!r})
        w.write_mesh(mesh)
        k = 0
        while True:
            f["cell.temperature"] = np.full(mesh.n_cells, float(k))
            w.write_frame(float(k), f)
            if k == 5:
                print("ready", flush=True)
            k += 1
    """)
    proc = subprocess.Popen([sys.executable, "-c", script], stdout=subprocess.PIPE, text=True)
    assert proc.stdout.readline().strip() == "ready"
    time.sleep(0.3)
    os.kill(proc.pid, signal.SIGKILL)
    proc.wait()
    r = read_run(path)
    n = len(r["time"])
    assert n >= 6
    # every complete frame reads back with the values written for it
    assert np.array_equal(r["time"], np.arange(n, dtype=float))
    temps = r["fields"]["cell.temperature"]
    assert np.all(temps[:n] == np.arange(n)[:, None])
