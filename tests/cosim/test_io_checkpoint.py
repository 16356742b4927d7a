"""Checkpoint trees in HDF5: every kind of data back bit for bit and with its type; anything else
refused in one line naming its place; the shared mesh as a tree; the latest checkpoint replaces the last."""

import h5py
import numpy as np
import pytest
from scipy import sparse

from cosim.fields import FieldStore
from cosim.io import CheckpointError, RunWriter, read_tree, write_tree
from cosim.io.checkpoint import mesh_from_tree, mesh_tree
from cosim.mesh import SharedMesh
from cosim.testing import states_equal


def _round_trip(tree, tmp_path):
    with h5py.File(tmp_path / "t.h5", "w") as f:
        write_tree(f.create_group("c"), tree)
    with h5py.File(tmp_path / "t.h5", "r") as f:
        return read_tree(f["c"])


def test_every_kind_of_data_comes_back_bit_for_bit_with_its_type(tmp_path):
    special = np.array([np.nan, -0.0, 5e-324, np.inf, -np.inf, 1 / 3])
    tree = {
        "u": special, "empty": np.zeros((0, 3)), "ints": np.arange(5, dtype=np.int8), "flags": np.array([True, False]),
        "0d": np.array(2.5), "f32": np.float32(0.1), "i64": np.int64(-7), "time": 0.1 + 0.2, "n": 3, "yes": True,
        "none": None, "name": "thermal ✓", "z": 1 + 2j, "nested": {"a/b": [1, (2.0, None)], "%": {"deep": special[:2]}},
        "order": {"z": 1, "a": 2, "m": 3},
    }
    back = _round_trip(tree, tmp_path)
    assert states_equal(tree, back) is None
    assert list(back) == list(tree) and list(back["order"]) == ["z", "a", "m"]  # key order kept
    assert type(back["f32"]) is np.float32 and type(back["i64"]) is np.int64
    assert type(back["time"]) is float and type(back["n"]) is int and back["yes"] is True and back["none"] is None
    assert isinstance(back["0d"], np.ndarray) and back["0d"].shape == ()
    assert isinstance(back["nested"]["a/b"], list) and isinstance(back["nested"]["a/b"][1], tuple)
    assert back["name"] == "thermal ✓" and back["z"] == 1 + 2j
    assert np.signbit(back["u"][1]) and back["u"][2] == 5e-324  # -0.0 and a subnormal survive


@pytest.mark.parametrize("bad, where", [
    ({"solver": {"lu": sparse.eye(3).tocsr()}}, "state['solver']['lu']"),
    ({"cache": [1, object()]}, "state['cache'][1]"),
    ({"names": np.array(["a", "b"])}, "state['names']"),
    ({"f": lambda x: x}, "state['f']"),
    ({3: 1.0}, "state[3]"),
])
def test_what_is_not_data_is_refused_in_one_line_naming_its_place(tmp_path, bad, where):
    with h5py.File(tmp_path / "t.h5", "w") as f, pytest.raises(CheckpointError) as err:
        write_tree(f.create_group("c"), bad)
    msg = str(err.value)
    assert msg.startswith(where) and "\n" not in msg and "not data" in msg


def test_mesh_tree_rebuilds_the_same_mesh(tmp_path):
    mesh = SharedMesh.structured_box([[0, 0, 0], [1, 1, 2]], (2, 2, 3), solid=False)
    mesh.move_nodes(mesh.nodes * 1.01, 0.5)
    mesh.set_spheres(np.zeros((2, 3)), np.ones(2))
    back = mesh_from_tree(_round_trip({"mesh": mesh_tree(mesh)}, tmp_path)["mesh"])
    for key in ("nodes", "cells", "volumes", "built_volumes", "face_area", "channel_vp", "boundary_tag",
                "sphere_radii", "centroids"):
        assert np.array_equal(getattr(back, key), getattr(mesh, key)), key
    assert not np.array_equal(back.volumes, back.built_volumes)  # the moved mesh keeps its build-time reference


def test_latest_checkpoint_replaces_the_last(tmp_path):
    path = tmp_path / "run.h5"
    f = FieldStore({"cell": 2})
    f["cell.temperature"] = np.ones(2)
    with RunWriter(path, sidecar=False) as w:
        w.write_frame(0.0, f)
        w.write_checkpoint({"k": 1}, time=0.0)
        w.write_frame(1.0, f)
        w.write_checkpoint({"k": 2, "u": np.arange(3.0)}, time=1.0)
    with h5py.File(path) as h:
        assert list(h) .count("checkpoint") == 1 and "checkpoint.new" not in h
        assert h["checkpoint"].attrs["frames"] == 2 and h["checkpoint"].attrs["time"] == 1.0
        assert read_tree(h["checkpoint"])["k"] == 2
