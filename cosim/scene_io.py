"""Scene files: TOML text in, dotted ``key.sub=value`` overrides, validated :class:`~cosim.scene.Scene` out.

The model and its validation are in :mod:`cosim.scene`; this module reads and writes the files.
Every failure is a one-line :class:`~cosim.scene.SceneError`.
"""

from __future__ import annotations

import copy
import sys
from pathlib import Path

from cosim.options import one_line
from cosim.scene import Scene, SceneError, scene_from_dict

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover
    import tomli as tomllib


def parse_value(text: str):
    """A TOML value from text (``0.5``, ``true``, ``[1, 2]``, ``"x"``); a bare word is a string."""
    try:
        return tomllib.loads(f"v = {text}")["v"]
    except tomllib.TOMLDecodeError:
        return text


def apply_overrides(data: dict, overrides: list[str]) -> dict:
    """A copy of ``data`` with each ``key.sub=value`` override set (tables are created as needed)."""
    data = copy.deepcopy(data)
    for item in overrides:
        if "=" not in item:
            raise SceneError(one_line(f"override {item!r}: expected key=value, e.g. thermal.scheme=implicit"))
        key, value = item.split("=", 1)
        parts = key.strip().split(".")
        if not all(p.strip() for p in parts):
            raise SceneError(one_line(f"override {item!r}: expected key=value with a dotted key, e.g. thermal.scheme=implicit"))
        node = data
        for p in parts[:-1]:
            node = node.setdefault(p, {})
            if not isinstance(node, dict):
                raise SceneError(one_line(f"override {item!r}: {p} is not a table"))
        node[parts[-1]] = parse_value(value.strip())
    return data


def read_scene_text(path) -> str:
    """The text of a scene file; SceneError (one line) if it is missing, a folder, unreadable or not UTF-8."""
    path = Path(path)
    if not path.exists():
        raise SceneError(f"scene file {str(path)!r} does not exist")
    if path.is_dir():
        raise SceneError(f"scene {str(path)!r} is a folder; give a .toml file (see scenarios/)")
    try:
        raw = path.read_bytes()
    except OSError as err:
        raise SceneError(one_line(f"scene file {str(path)!r}: cannot be read ({err.strerror or err})")) from None
    try:
        return raw.decode("utf-8")
    except UnicodeDecodeError as err:
        line = raw[: err.start].count(b"\n") + 1
        raise SceneError(f"scene file {str(path)!r}: not UTF-8 text (byte 0x{raw[err.start]:02x} on line {line}); "
                         "save it as UTF-8") from None


def load_scene(path, overrides: list[str] | None = None) -> Scene:
    """Read and validate a TOML scene, with optional dotted overrides."""
    path = Path(path)
    text = read_scene_text(path)
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as err:
        raise SceneError(one_line(f"{path}: not valid TOML ({err})")) from None
    return scene_from_dict(apply_overrides(data, overrides or []))


def save_scene(scene: Scene, path) -> None:
    Path(path).write_text(scene.to_toml())
