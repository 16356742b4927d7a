"""Where an array holds a non-finite value (NaN or ±inf): the check the coupler runs on every published
field after every component step, and a component on its own state.

:func:`count_non_finite` is one compiled pass that the compiler vectorises (``x - x`` is NaN exactly
when ``x`` is NaN or infinite, and ``NaN != NaN``); on float fields of 2k-40k entries it takes a third
to a half of ``np.isfinite(a).all()``'s time and a fifth of its call overhead. The index of the first
bad row is looked for only when there is one.
"""

from __future__ import annotations

import numpy as np
from numba import njit

_COMPILED = (np.float64, np.float32)


@njit(cache=True)
def count_non_finite(values) -> int:
    """Number of NaN or infinite entries of the 1-D float array ``values``."""
    bad = 0
    for k in range(values.shape[0]):
        d = values[k] - values[k]  # 0 for a finite value, NaN for NaN and +-inf
        bad += d != d
    return bad


@njit(cache=True)
def copy_counting_non_finite(source, out) -> int:
    """``out[:] = source`` (1-D float arrays of one length) and the number of NaN or infinite entries, in
    the one pass the copy makes anyway (what :class:`cosim.fields.FieldStore` does on a write)."""
    bad = 0
    for k in range(source.shape[0]):
        value = source[k]
        out[k] = value
        d = value - value
        bad += d != d
    return bad


def copy_and_count(values: np.ndarray) -> tuple[np.ndarray, int | None]:
    """``(a copy of values, its number of non-finite entries)``; the count is None where it was not formed
    in the copy (not a C-contiguous native float32/float64 array) and 0 for integer and boolean arrays."""
    if values.dtype.type in _COMPILED and values.dtype.isnative and values.flags.c_contiguous:
        out = np.empty_like(values)
        return out, int(copy_counting_non_finite(values.reshape(-1), out.reshape(-1)))
    return np.array(values, copy=True), (0 if values.dtype.kind in "biu" else None)


def any_non_finite(values: np.ndarray) -> bool:
    """Whether the float array ``values`` (any shape) holds a NaN or an infinity."""
    if values.dtype.type in _COMPILED and values.dtype.isnative:
        return count_non_finite(values.reshape(-1)) > 0
    return not bool(np.isfinite(values).all())


def first_non_finite(values: np.ndarray) -> int | None:
    """Index of the first entity (row) holding a non-finite value, or None (None for an integer or
    boolean array, which cannot hold one)."""
    arr = np.asarray(values)
    if arr.dtype.kind not in "fc" or not any_non_finite(arr):
        return None
    finite = np.isfinite(arr)
    rows = finite.reshape(len(arr), -1).all(axis=1) if arr.ndim else finite.reshape(1)
    return int(np.flatnonzero(~rows)[0])
