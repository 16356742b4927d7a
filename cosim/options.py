"""One way to parse options: a strict pydantic base, the one error formatter and a per-face boundary model.

Every refusal of bad input -- in the scene schema (:mod:`cosim.scene`) and in every backend's options
(``solvers/*/options.py``) -- is one line of at most :data:`MAX_MESSAGE` characters naming the key
(dotted from the scene's root, ``thermal.boundary.zmin.value``), the value given and what is allowed
(the allowed range, the allowed words, or for a misspelt key the closest valid one: ``[therml]``
gives "did you mean thermal?").

A backend's options model derives from :class:`StrictOptions` and is parsed with :func:`parse`::

    class MyOptions(StrictOptions):
        rate: float = Field(1.0, gt=0, description="[1/s]")
        boundary: face_boundary(MyCondition, MyCondition()) = ...

    opts = parse(MyOptions, options, "myphysics")   # ValueError("myphysics.rate = -1: allowed: ...")
"""

from __future__ import annotations

import difflib
import math
import types
import typing
from typing import Any

import annotated_types
from pydantic import BaseModel, ConfigDict, ValidationError, create_model, model_validator

#: longest message [characters]; a longer one is cut with an ellipsis (one line on an 80-160 column terminal)
MAX_MESSAGE = 160

#: longest shown value [characters] (a whole table is never dumped)
_MAX_VALUE = 40


def one_line(text: str, limit: int = MAX_MESSAGE) -> str:
    """``text`` on one line of at most ``limit`` characters, cut in the middle (the key comes first
    and what is allowed last, so both are kept)."""
    text = " ".join(str(text).split())
    if len(text) <= limit:
        return text
    head = (limit - 5) * 3 // 5
    return text[:head] + " ... " + text[len(text) - (limit - 5 - head):]


def show_value(value: Any) -> str:
    """A short repr of a scene value; tables and long lists are abbreviated."""
    if isinstance(value, dict):
        return "{...}" if value else "{}"
    text = repr(value)
    return text if len(text) <= _MAX_VALUE else text[: _MAX_VALUE - 3] + "..."


def closest(name: str, allowed) -> str | None:
    """The allowed word closest to a misspelt ``name`` (difflib ratio >= 0.6), or None."""
    match = difflib.get_close_matches(str(name), [str(a) for a in allowed], n=1, cutoff=0.6)
    return match[0] if match else None


def unknown_key_message(key: str, name: str, allowed) -> str:
    """``key: unknown key; did you mean X?`` or, with no close match, the allowed keys."""
    allowed = list(allowed)
    guess = closest(name, allowed)
    if guess is not None:
        return one_line(f"{key}: unknown key; did you mean {guess}?")
    return one_line(f"{key}: unknown key; allowed: {', '.join(allowed) or 'none'}")


def non_finite_key(data: Any, prefix: str = "") -> tuple[str, float] | None:
    """The first (dotted key, value) in nested dicts/lists whose float value is inf or NaN, or None."""
    if isinstance(data, float):
        return None if math.isfinite(data) else (prefix or "value", data)
    if isinstance(data, dict):
        items = data.items()
    elif isinstance(data, (list, tuple)):
        items = enumerate(data)
    else:
        return None
    for k, v in items:
        found = non_finite_key(v, f"{prefix}.{k}" if prefix else str(k))
        if found is not None:
            return found
    return None


#: a refusal raised for one key of a table by :func:`refuse_coercion` starts with this marker
_KEY_MARK = "@key "


def _accepts(annotation, kind) -> bool:
    if annotation is kind:
        return True
    return any(_accepts(a, kind) for a in typing.get_args(annotation))


def refuse_coercion(model: type[BaseModel], data):
    """For a ``mode="before"`` model validator: refuse ``true``/``false`` or a string where a number
    is expected (pydantic would turn ``end = true`` into 1.0 and ``dt = "1"`` into 1.0)."""
    if not isinstance(data, dict):
        return data
    for key, value in data.items():
        field = model.model_fields.get(key)
        if field is None or not isinstance(value, (bool, str)):
            continue
        numeric = _accepts(field.annotation, float) or _accepts(field.annotation, int)
        if numeric and not _accepts(field.annotation, type(value)):
            raise ValueError(f"{_KEY_MARK}{key} = {show_value(value)}: allowed: a number")
    return data


# ------------------------------------------------------------------ walking a model along an error location


def _models_in(annotation) -> list[type[BaseModel]]:
    """The pydantic models an annotation can hold directly (through Optional / Union / Annotated)."""
    if isinstance(annotation, type) and issubclass(annotation, BaseModel):
        return [annotation]
    origin = typing.get_origin(annotation)
    if origin is typing.Annotated:
        return _models_in(typing.get_args(annotation)[0])
    if origin is typing.Union or origin is types.UnionType:
        return [m for a in typing.get_args(annotation) for m in _models_in(a)]
    return []


def _step(annotation, part):
    """The annotation one location ``part`` below ``annotation`` (a field, a dict value, a list item)."""
    origin = typing.get_origin(annotation)
    if origin is typing.Annotated:
        return _step(typing.get_args(annotation)[0], part)
    if origin is typing.Union or origin is types.UnionType:
        options = [a for a in typing.get_args(annotation) if a is not type(None)]
        models = _models_in(annotation)
        for model in models:  # a discriminated union names its tag in the location
            kind = model.model_fields.get("kind")
            if kind is not None and part in typing.get_args(kind.annotation):
                return model
        for model in models:
            if str(part) in model.model_fields:
                return model.model_fields[str(part)]
        return _step(options[0], part) if len(options) == 1 else None
    if origin in (dict,):
        return typing.get_args(annotation)[1]
    if origin in (list, tuple, set, frozenset):
        args = typing.get_args(annotation)
        return args[0] if args else None
    if isinstance(annotation, type) and issubclass(annotation, BaseModel):
        return annotation.model_fields.get(str(part))
    return None


def _walk(model: type[BaseModel], loc) -> tuple[Any, list[str]]:
    """(what sits at ``loc`` in ``model`` — a FieldInfo, a model or an annotation — and the clean key parts).

    Tags of discriminated unions (``pressure`` in ``boundary.xmin.pressure.value``) are dropped from the key.
    """
    node: Any = model
    parts: list[str] = []
    for part in loc:
        annotation = node.annotation if hasattr(node, "annotation") and not isinstance(node, type) else node
        nxt = _step(annotation, part)
        if isinstance(nxt, type) and issubclass(nxt, BaseModel) and "kind" in nxt.model_fields and \
                part in typing.get_args(nxt.model_fields["kind"].annotation):
            node = nxt  # a union tag: not part of the key
            continue
        parts.append(str(part))
        node = nxt
    return node, parts


def _allowed_keys(node) -> list[str]:
    annotation = node.annotation if hasattr(node, "annotation") and not isinstance(node, type) else node
    models = _models_in(annotation)
    keys: list[str] = []
    for m in models:
        keys += [k for k in m.model_fields if k not in keys]
    return keys


def _range(field) -> str | None:
    """The allowed interval of a bounded field, e.g. ``(0, 1]`` or ``> 0``, from its metadata."""
    if typing.get_origin(field) is typing.Annotated:  # a bounded element type, e.g. of a tuple
        infos = [a for a in typing.get_args(field)[1:] if hasattr(a, "metadata")]
        field = infos[0] if infos else None
    if not hasattr(field, "metadata"):
        return None
    lo = hi = None
    lo_open = hi_open = True
    for m in field.metadata:
        if isinstance(m, annotated_types.Gt):
            lo, lo_open = m.gt, True
        elif isinstance(m, annotated_types.Ge):
            lo, lo_open = m.ge, False
        elif isinstance(m, annotated_types.Lt):
            hi, hi_open = m.lt, True
        elif isinstance(m, annotated_types.Le):
            hi, hi_open = m.le, False
    if lo is None and hi is None:
        return None
    if hi is None:
        return f"{'>' if lo_open else '>='} {lo:g}"
    if lo is None:
        return f"{'<' if hi_open else '<='} {hi:g}"
    return f"{'(' if lo_open else '['}{lo:g}, {hi:g}{')' if hi_open else ']'}"


def _is_int(node) -> bool:
    annotation = getattr(node, "annotation", node)
    if typing.get_origin(annotation) is typing.Annotated:
        annotation = typing.get_args(annotation)[0]
    args = [a for a in typing.get_args(annotation) if a is not type(None)]
    return annotation is int or args == [int]


_WHAT = {
    "float_type": "a number", "float_parsing": "a number", "int_type": "a whole number", "int_parsing": "a whole number",
    "int_from_float": "a whole number", "bool_type": "true or false", "bool_parsing": "true or false",
    "string_type": "a string", "list_type": "a list", "tuple_type": "a list", "dict_type": "a table",
    "model_type": "a table", "model_attributes_type": "a table", "finite_number": "a finite number",
}


def _explain(e: dict, node) -> str:
    """What is allowed, for one pydantic error ``e`` at ``node``."""
    kind, ctx = e["type"], e.get("ctx") or {}
    if kind in ("greater_than", "greater_than_equal", "less_than", "less_than_equal", "finite_number"):
        interval = _range(node)
        number = "a whole number" if _is_int(node) else "a finite number"
        if interval is not None:
            return f"allowed: {number} {interval}"
        return "allowed: a finite number" if kind == "finite_number" else e["msg"]
    if kind == "literal_error":
        return f"allowed: {ctx.get('expected', '')}"
    if kind == "union_tag_invalid":
        return f"allowed kinds: {ctx.get('expected_tags', '')}"
    if kind in ("too_short", "too_long"):
        return f"expected {ctx.get('min_length', '')}..{ctx.get('max_length', '')} values, got {ctx.get('actual_length', '?')}"
    if kind in _WHAT:
        return f"allowed: {_WHAT[kind]}"
    return e["msg"].removeprefix("Value error, ").removeprefix("Assertion failed, ")


def format_error_entry(e: dict, model: type[BaseModel], prefix: str = "") -> str:
    """One line for one entry of ``ValidationError.errors()`` raised by ``model``."""
    loc = list(e["loc"])
    if e["type"] == "missing" and loc and isinstance(loc[-1], int):  # a tuple given too few values
        node, parts = _walk(model, loc[:-1])
        key = ".".join([prefix, *parts] if prefix else parts) or "scene"
        return one_line(f"{key} = {show_value(e['input'])}: expected more values (got {len(e['input'])})")
    node, parts = _walk(model, loc)
    key = ".".join([prefix, *parts] if prefix else parts) or (prefix or "scene")
    if e["type"] == "extra_forbidden":
        parent, _ = _walk(model, loc[:-1])
        return unknown_key_message(key, loc[-1], _allowed_keys(parent) if loc[:-1] else list(model.model_fields))
    if e["type"] == "missing":
        return one_line(f"{key}: required key is missing")
    if e["type"] == "union_tag_invalid":  # a condition's kind: name the key, the value and the kinds allowed
        ctx = e.get("ctx") or {}
        tags = [t.strip(" '") for t in str(ctx.get("expected_tags", "")).split(",")]
        guess = closest(ctx.get("tag"), tags)
        hint = f"; did you mean {guess}?" if guess else ""
        return one_line(f"{key}.{str(ctx.get('discriminator', 'kind')).strip(chr(39))} = {show_value(ctx.get('tag'))}: "
                        f"allowed kinds: {', '.join(tags)}{hint}")
    explanation = _explain(e, node)
    if explanation.startswith(_KEY_MARK):  # one key of this table (refuse_coercion)
        return one_line(f"{key + '.' if key != 'scene' else ''}{explanation[len(_KEY_MARK):]}")
    if not loc and not prefix:  # a check across sections: its message names the keys
        return one_line(explanation)
    if isinstance(e.get("input"), dict):
        return one_line(f"{key}: {explanation}")
    return one_line(f"{key} = {show_value(e.get('input'))}: {explanation}")


def format_validation_error(err: ValidationError, model: type[BaseModel], prefix: str = "") -> str:
    """The one line for ``err`` (raised by validating ``model``); keys get ``prefix.`` in front.

    A misspelt key is reported before the required key it hides (``[specimn]`` says "did you mean
    specimen?", not "specimen: required").
    """
    errors = err.errors()
    first = next((e for e in errors if e["type"] == "extra_forbidden"), errors[0])
    return format_error_entry(first, model, prefix)


# ------------------------------------------------------------------ the strict base and the one parser


class StrictOptions(BaseModel):
    """Base of every options model: unknown keys, infinities, NaN and silent coercions (``true`` or
    ``"1"`` where a number is expected) are refused; parsed options are frozen."""

    model_config = ConfigDict(extra="forbid", frozen=True, allow_inf_nan=False)

    @model_validator(mode="before")
    @classmethod
    def _no_coercion(cls, data):
        return refuse_coercion(cls, data)


def parse(model: type[BaseModel], options, section: str, *, drop=()):
    """``options`` (a dict, None or already a ``model``) validated by ``model``; keys in ``drop`` are
    ignored (the scene's ``backend`` selector where the model has no such key). Bad input raises
    ``ValueError`` with the one line of :func:`format_validation_error`, keys prefixed ``section.``."""
    if isinstance(options, model):
        return options
    data = {k: v for k, v in dict(options or {}).items() if k not in drop}
    try:
        return model.model_validate(data)
    except ValidationError as err:
        raise ValueError(format_validation_error(err, model, prefix=section)) from None


class FaceBoundary(StrictOptions):
    """Conditions by specimen face (``xmin`` ... ``zmax``); see :func:`face_boundary`."""

    def items(self):
        from cosim.mesh.geometry import BOUNDARY_TAGS

        return [(tag, getattr(self, tag)) for tag in BOUNDARY_TAGS]


def face_boundary(condition, default, name: str = "Boundary", doc: str | None = None) -> type[FaceBoundary]:
    """A :class:`FaceBoundary` model with one key per specimen face, each a ``condition`` (a model,
    or an annotated union of the condition types a backend allows), ``default`` where not given."""
    from cosim.mesh.geometry import BOUNDARY_TAGS

    model = create_model(name, __base__=FaceBoundary, __doc__=doc or FaceBoundary.__doc__,
                         **{tag: (condition, default) for tag in BOUNDARY_TAGS})
    return model
