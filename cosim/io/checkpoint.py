"""Checkpoints in HDF5: trees of arrays and scalars (nested dicts, lists, tuples) written and read back
bit for bit, and the shared mesh as such a tree.

A tree is what ``Component.save_state()`` returns (cosim.testing.assert_state_is_data): numpy arrays
(not of object dtype), numpy scalars, Python ``bool`` / ``int`` / ``float`` / ``complex`` / ``str`` /
``None``, nested in ``dict`` (string keys), ``list`` and ``tuple``. Each node is one HDF5 object with
an attribute ``kind``; a dict's member names are ``k:<key>`` with ``%`` and ``/`` escaped, and its
attribute ``keys`` keeps their order. Types come back as written: a tuple as a tuple, a ``np.float32`` scalar as
a ``np.float32``, a 0-d array as a 0-d array.

Anything else (an object, a function, a sparse matrix) raises :class:`CheckpointError` whose one
line names where in the tree it is, e.g. ``components['hydraulics']['solver']``.
"""

from __future__ import annotations

import h5py
import numpy as np

__all__ = ["CheckpointError", "write_tree", "read_tree", "mesh_tree", "mesh_from_tree"]

_STR = h5py.string_dtype("utf-8")


class CheckpointError(ValueError):
    """A tree holds something that is not data; the message names its place in the tree."""


def _name(key: str) -> str:
    return "k:" + key.replace("%", "%25").replace("/", "%2F")


def _key(name: str) -> str:
    return name[2:].replace("%2F", "/").replace("%25", "%")


def _fail(path: str, what: str) -> None:
    raise CheckpointError(f"{path}: {what} is not data (arrays and scalars in dicts, lists, tuples); "
                          "it cannot go into a checkpoint")


def write_tree(group: h5py.Group, tree, path: str = "state") -> None:
    """Write the members of the dict ``tree`` into the (empty) HDF5 ``group``; ``path`` names the root in errors."""
    if not isinstance(tree, dict):
        _fail(path, f"a {type(tree).__name__} at the root (a dict is needed)")
    group.attrs["kind"] = "dict"
    group.attrs["keys"] = [_name(str(k)) for k in tree]  # the key order (HDF5 lists members by name)
    for k, v in tree.items():
        if not isinstance(k, str):
            _fail(f"{path}[{k!r}]", f"the key {k!r} (not a string)")
        _write(group, _name(k), v, f"{path}[{k!r}]")


def _write(parent: h5py.Group, name: str, value, path: str) -> None:
    if isinstance(value, dict):
        g = parent.create_group(name)
        write_tree(g, value, path)
        return
    if isinstance(value, (list, tuple)):
        g = parent.create_group(name)
        g.attrs["kind"] = "list" if isinstance(value, list) else "tuple"
        g.attrs["length"] = len(value)
        for i, v in enumerate(value):
            _write(g, str(i), v, f"{path}[{i}]")
        return
    if value is None:
        ds = parent.create_dataset(name, data=h5py.Empty("f8"))
        kind = "none"
    elif isinstance(value, bool):
        ds, kind = parent.create_dataset(name, data=np.bool_(value)), "bool"
    elif isinstance(value, int):
        if not -2**63 <= value < 2**63:
            _fail(path, f"the integer {value} (beyond int64)")
        ds, kind = parent.create_dataset(name, data=np.int64(value)), "int"
    elif isinstance(value, float):
        ds, kind = parent.create_dataset(name, data=np.float64(value)), "float"
    elif isinstance(value, complex):
        ds, kind = parent.create_dataset(name, data=np.complex128(value)), "complex"
    elif isinstance(value, str):
        ds, kind = parent.create_dataset(name, data=value, dtype=_STR), "str"
    elif isinstance(value, (np.ndarray, np.generic)):
        arr = np.asarray(value)
        if arr.dtype.kind in "OUVM m":
            _fail(path, f"an array of dtype {arr.dtype}")
        ds = parent.create_dataset(name, data=arr)
        kind = "array" if isinstance(value, np.ndarray) else "scalar"
    else:
        _fail(path, f"a {type(value).__module__}.{type(value).__qualname__}")
    ds.attrs["kind"] = kind


def read_tree(group: h5py.Group) -> dict:
    """The dict tree written by :func:`write_tree` into ``group``."""
    names = [str(n) for n in group.attrs.get("keys", [])] or list(group)
    return {_key(name): _read(group[name]) for name in names}


def _read(obj):
    kind = obj.attrs["kind"]
    if kind == "dict":
        return read_tree(obj)
    if kind in ("list", "tuple"):
        items = [_read(obj[str(i)]) for i in range(int(obj.attrs["length"]))]
        return items if kind == "list" else tuple(items)
    if kind == "none":
        return None
    value = obj[()]
    if kind == "array":
        return np.asarray(value)
    if kind == "scalar":
        return value
    if kind == "str":
        return value.decode("utf-8") if isinstance(value, bytes) else str(value)
    return {"bool": bool, "int": int, "float": float, "complex": complex}[kind](value)


# --- the shared mesh as a tree ---------------------------------------------------------------

_MESH_ARRAYS = ("nodes", "cells", "cell_kind", "cell_particle", "box", "node_particle", "node_offset", "built_volumes",
                "boundary_tag", "contact_channel_vp", "contact_channel_pair", "contact_channel_length",
                "contact_channel_shape", "contact_channel_width")


def mesh_tree(mesh) -> dict:
    """The current epoch of a SharedMesh as data: topology, node positions now, what was fixed when it
    was built (reference volumes of its quality measure, boundary tags, which the moved nodes no
    longer give), the packing it follows and its contact channels."""
    tree = {k: np.array(getattr(mesh, k)) for k in _MESH_ARRAYS}
    tree["epoch"] = int(mesh.epoch)
    tree["sphere_centres"] = None if mesh.sphere_centres is None else np.array(mesh.sphere_centres)
    tree["sphere_radii"] = None if mesh.sphere_radii is None else np.array(mesh.sphere_radii)
    return tree


def mesh_from_tree(tree: dict):
    """A SharedMesh equal to the one :func:`mesh_tree` saved (geometry recomputed from the same nodes)."""
    from cosim.mesh import SharedMesh

    mesh = SharedMesh(tree["nodes"], tree["cells"], tree["cell_kind"], tree["cell_particle"], tree["box"],
                      node_particle=tree["node_particle"], node_offset=tree["node_offset"], epoch=tree["epoch"])
    apply_mesh_tree(mesh, tree)
    return mesh


def apply_mesh_tree(mesh, tree: dict) -> None:
    """Set the saved packing, contact channels and reference volumes on ``mesh``, which must have the
    saved topology and node positions (ValueError otherwise)."""
    if not (np.array_equal(mesh.cells, tree["cells"]) and np.array_equal(mesh.nodes, tree["nodes"])):
        raise ValueError("the checkpoint's mesh (cells, node positions) differs from the coupler's; "
                         "build the coupler on mesh_from_tree(checkpoint['mesh'])")
    mesh.built_volumes = np.array(tree["built_volumes"])
    mesh.boundary_tag = np.array(tree["boundary_tag"])
    for key in ("contact_channel_vp", "contact_channel_pair", "contact_channel_length", "contact_channel_shape",
                "contact_channel_width"):
        setattr(mesh, key, np.array(tree[key]))
    if len(mesh.contact_channel_vp):  # the sheets are topology only: the same cells give the same sheets
        from cosim.mesh.contacts import contact_sheets

        mesh.contact_sheets = contact_sheets(mesh)
    if tree["sphere_centres"] is not None:
        mesh.set_spheres(tree["sphere_centres"], tree["sphere_radii"])
