"""Checkpoint and restore a coupler through its public attributes and the components' save/restore.

A checkpoint is a tree of data (cosim.io.checkpoint writes it into the run file)::

    {"time": float [s], "dt": float [s],
     "fields": {"sizes": {entity: int}, "data": {field name: array}},
     "mesh": cosim.io.checkpoint.mesh_tree(coupler.mesh) or None,
     "components": {name: component.save_state()},
     "records": {"class": "module:qualname", "count": int, "columns": {...}},
     "scheme_state": coupler.scheme_state}          # only if the coupler has one

Restoring needs a coupler built (and initialised) on the same scene and on the checkpoint's mesh
(``mesh_from_tree(tree["mesh"])``); every component's ``restore_state`` then gets its saved state,
the field store its arrays, and the clock, macro step and step records are set, so that the next
macro steps are bit-identical to those of the run that wrote the checkpoint.
"""

from __future__ import annotations

import dataclasses
import importlib

import numpy as np

from cosim.fields import ENTITIES
from cosim.io.checkpoint import CheckpointError, apply_mesh_tree, mesh_tree

__all__ = ["checkpoint", "restore"]


def checkpoint(coupler) -> dict:
    """The coupler's state as a tree of data (the module docstring); components' states are copied."""
    fields = coupler.fields
    tree = {
        "time": float(coupler.time),
        "dt": float(coupler.dt),
        "fields": {"sizes": {e: int(fields.size(e)) for e in ENTITIES if fields.size(e) is not None},
                   "data": {name: np.array(fields[name]) for name in fields.names()}},
        "mesh": None if getattr(coupler, "mesh", None) is None else mesh_tree(coupler.mesh),
        "components": {c.name: c.save_state() for c in coupler.components},
        "records": _records_tree(coupler.records),
    }
    if hasattr(coupler, "scheme_state"):
        tree["scheme_state"] = coupler.scheme_state
    return tree


def restore(coupler, tree: dict) -> None:
    """Put ``coupler`` (initialised, on the checkpoint's mesh) into the state of ``tree``."""
    names = [c.name for c in coupler.components]
    saved = list(tree["components"])
    if sorted(names) != sorted(saved):
        raise CheckpointError(f"the checkpoint holds components {saved}, the scene has {names}")
    if coupler.mesh is not None and tree["mesh"] is not None:
        apply_mesh_tree(coupler.mesh, tree["mesh"])
    elif (coupler.mesh is None) != (tree["mesh"] is None):
        raise CheckpointError("the checkpoint and the scene disagree on whether there is a mesh")
    for entity, n in tree["fields"]["sizes"].items():
        coupler.fields.set_size(entity, n, drop=True)  # the saved fields replace the store's
    for name, value in tree["fields"]["data"].items():
        coupler.fields[name] = value
    for comp in coupler.components:
        comp.restore_state(tree["components"][comp.name])
    coupler.time = float(tree["time"])
    coupler.dt = float(tree["dt"])
    coupler.records[:] = _records_from_tree(tree["records"], coupler.records)
    if "scheme_state" in tree:
        coupler.scheme_state = tree["scheme_state"]


# --- step records as columns (one array per attribute, not one group per step) --------------

def _records_tree(records) -> dict:
    cls = type(records[0]) if records else None
    out = {"class": "" if cls is None else f"{cls.__module__}:{cls.__qualname__}", "count": len(records), "columns": {}}
    if cls is None:
        return out
    for f in dataclasses.fields(cls):
        values = [getattr(r, f.name) for r in records]
        if all(isinstance(v, dict) for v in values):
            keys = list(dict.fromkeys(k for v in values for k in v))
            out["columns"][f.name] = {"dict": {k: np.array([v.get(k, np.nan) for v in values]) for k in keys}}
        else:
            out["columns"][f.name] = {"array": np.array(values)}
    return out


def _records_from_tree(tree: dict, current) -> list:
    n = int(tree["count"])
    if n == 0:
        return []
    module, _, qualname = tree["class"].partition(":")
    cls = importlib.import_module(module)
    for part in qualname.split("."):
        cls = getattr(cls, part)
    rows = [{} for _ in range(n)]
    for name, col in tree["columns"].items():
        if "dict" in col:
            for k, arr in col["dict"].items():
                for i, v in enumerate(arr.tolist()):
                    if not (isinstance(v, float) and np.isnan(v)):
                        rows[i].setdefault(name, {})[k] = v
            for row in rows:
                row.setdefault(name, {})
        else:
            for i, v in enumerate(col["array"].tolist()):
                rows[i][name] = v
    return [cls(**row) for row in rows]
