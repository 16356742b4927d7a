"""Conformance checks of the Component contract, for this repository's backends and third-party ones.

Use it in a backend's test suite::

    from cosim.testing import check_component

    def make():                       # a fresh, initialised component on a small problem
        mesh = SharedMesh.structured_box(...)
        fields = FieldStore(mesh.entity_sizes()); fields.set_size("particle", 1)
        ...                           # the initial and prescribed values it reads
        comp = create_fvm({...}, context)
        comp.initialize(mesh, fields)
        return comp, fields

    def test_contract():
        check_component(make, dt=0.1)

:func:`check_component` asserts (each failure is an ``AssertionError`` naming the clause):

1. **pure exchange**: publishing twice gives bit-identical fields, and ``receive`` then ``publish``
   changes nothing either;
2. **state is data**: ``save_state()`` holds only numpy arrays, numbers, strings, booleans and None,
   nested in dicts, lists or tuples;
3. **bit-identical restore**: ``save_state`` → ``n`` steps → publish, then ``restore_state`` → the same
   steps → publish gives the same fields and the same state, bit for bit;
4. **a refused step leaves the state unchanged**: a step far beyond ``max_dt()`` (when it is finite)
   either succeeds or raises :class:`~cosim.component.StepFailed`, and after a refusal the state is
   bit-identical to before (any other exception is a failure);
5. optionally, **conservative remesh**: given ``remesh(comp, fields) -> None`` that moves the
   component to a new mesh and ``conserved(comp) -> dict[str, float]`` (total masses, energy), the
   totals agree before and after to ``rtol``.
"""

from __future__ import annotations

import math
import numbers

import numpy as np

from cosim.component import StepFailed
from cosim.fields import FieldStore  # noqa: F401  (annotations)

__all__ = ["check_component", "assert_state_is_data", "states_equal", "published", "fields_equal"]


def published(comp, template: FieldStore) -> dict[str, np.ndarray]:
    """What ``comp`` publishes, as copies, into a store with the sizes and contents of ``template``."""
    store = template.copy()  # same entity sizes, same inputs
    comp.publish(store)
    return {name: store[name].copy() for name in sorted(comp.writes) if name in store}


def fields_equal(a: dict, b: dict) -> list[str]:
    """Names whose arrays differ bit for bit (NaN equal to NaN), or that are in one dict only."""
    bad = sorted(set(a) ^ set(b))
    for name in sorted(set(a) & set(b)):
        x, y = np.asarray(a[name]), np.asarray(b[name])
        if x.shape != y.shape or x.dtype != y.dtype or not np.array_equal(x, y, equal_nan=x.dtype.kind in "fc"):
            bad.append(name)
    return bad


def assert_state_is_data(state, path: str = "state") -> None:
    """Fail unless ``state`` is arrays and scalars only, nested in dicts, lists or tuples."""
    if state is None or isinstance(state, (str, bool, numbers.Number, np.generic)):
        return
    if isinstance(state, np.ndarray):
        assert state.dtype != object, f"{path}: an object array is not data"
        return
    if isinstance(state, dict):
        for k, v in state.items():
            assert isinstance(k, str), f"{path}: dict key {k!r} is not a string"
            assert_state_is_data(v, f"{path}[{k!r}]")
        return
    if isinstance(state, (list, tuple)):
        for i, v in enumerate(state):
            assert_state_is_data(v, f"{path}[{i}]")
        return
    raise AssertionError(f"{path}: {type(state).__name__} is not an array or a scalar (state must be data)")


def states_equal(a, b, path: str = "state") -> str | None:
    """None if the two states are bit-identical, else the path of the first difference."""
    if isinstance(a, dict) and isinstance(b, dict):
        if set(a) != set(b):
            return f"{path}: keys {sorted(set(a) ^ set(b))}"
        for k in a:
            d = states_equal(a[k], b[k], f"{path}[{k!r}]")
            if d:
                return d
        return None
    if isinstance(a, (list, tuple)) and isinstance(b, (list, tuple)):
        if len(a) != len(b):
            return f"{path}: lengths {len(a)} and {len(b)}"
        for i, (x, y) in enumerate(zip(a, b)):
            d = states_equal(x, y, f"{path}[{i}]")
            if d:
                return d
        return None
    x, y = np.asarray(a), np.asarray(b)
    if x.shape != y.shape or x.dtype != y.dtype:
        return f"{path}: shape/dtype {x.shape} {x.dtype} vs {y.shape} {y.dtype}"
    if not np.array_equal(x, y, equal_nan=x.dtype.kind in "fc"):
        return path
    return None


def check_component(make, dt: float, n_steps: int = 2, remesh=None, conserved=None, rtol: float = 1e-12) -> None:
    """Assert the contract's clauses (module docstring) on components built by ``make()``.

    ``make()`` returns ``(component, fields)``: a fresh component, already initialised, and the
    store holding what it reads (the initial exchange done). ``dt`` is the step to take; it is
    split into sub-steps of at most ``max_dt()`` as a coupler would.
    """
    comp, fields = make()
    name = getattr(comp, "name", type(comp).__name__)

    # 1. pure exchange
    first, second = published(comp, fields), published(comp, fields)
    bad = fields_equal(first, second)
    assert not bad, f"{name}: publish is not pure: a second publish changed {bad}"
    comp.receive(fields)
    bad = fields_equal(first, published(comp, fields))
    assert not bad, f"{name}: receive then publish changed {bad}"

    # 2. state is data
    s0 = comp.save_state()
    assert_state_is_data(s0, f"{name}.save_state()")

    def advance():
        comp.receive(fields)
        limit = comp.max_dt()
        n = 1 if math.isinf(limit) else max(1, math.ceil(dt / limit - 1e-12))
        for _ in range(n_steps):
            for _ in range(n):
                comp.step(dt / n)
        return published(comp, fields), comp.save_state()

    # 3. restore -> step is bit-identical to step
    out1, state1 = advance()
    comp.restore_state(s0)
    diff = states_equal(s0, comp.save_state())
    assert diff is None, f"{name}: restore_state did not restore the saved state ({diff})"
    out2, state2 = advance()
    bad = fields_equal(out1, out2)
    assert not bad, f"{name}: restore then step differs from step in {bad}"
    diff = states_equal(state1, state2)
    assert diff is None, f"{name}: restore then step gives another state ({diff})"

    # 4. a refused step leaves the state unchanged
    limit = comp.max_dt()
    if math.isfinite(limit):
        before = comp.save_state()
        comp.receive(fields)
        try:
            comp.step(1e3 * limit)
        except StepFailed as err:
            assert str(err).strip(), f"{name}: StepFailed without a message"
            diff = states_equal(before, comp.save_state())
            assert diff is None, f"{name}: a refused step changed the state ({diff})"
        comp.restore_state(before)

    # 5. conservative remesh
    if remesh is not None and conserved is not None:
        totals = conserved(comp)
        remesh(comp, fields)
        after = conserved(comp)
        for key, value in totals.items():
            assert math.isclose(after[key], value, rel_tol=rtol, abs_tol=0.0), \
                f"{name}: remesh changed {key} from {value!r} to {after[key]!r} (rtol {rtol})"
