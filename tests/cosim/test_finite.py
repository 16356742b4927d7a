"""The compiled non-finite check (:mod:`cosim.finite`) against numpy's ``np.isfinite`` (the second method)."""

import numpy as np
import pytest

from cosim.finite import any_non_finite, count_non_finite, first_non_finite


@pytest.mark.parametrize("bad", [np.nan, np.inf, -np.inf])
def test_a_non_finite_value_in_the_last_entry_is_found(bad):
    values = np.linspace(0.0, 1.0, 41_515)  # the length of a contact-channel field of the 2k benchmark
    values[-1] = bad
    assert count_non_finite(values) == 1
    assert first_non_finite(values) == len(values) - 1


def test_the_row_of_a_2d_field_is_its_entity():
    positions = np.zeros((2273, 3))
    assert first_non_finite(positions) is None
    positions[2272, 2] = np.nan  # the last entry: row 2272
    positions[1500, 1] = np.inf  # an earlier row wins
    assert first_non_finite(positions) == 1500
    assert first_non_finite(positions[::2]) == 750  # a strided view: rows of the view
    assert first_non_finite(positions.astype(np.float32)) == 1500


def test_other_dtypes_and_shapes():
    assert first_non_finite(np.array([1, 2, 3])) is None  # integers hold no NaN
    assert first_non_finite(np.array(np.nan)) == 0  # a global (0-d) field is one row
    assert first_non_finite(np.zeros((0, 3))) is None
    assert first_non_finite(np.array([1.0 + 0j, complex(0, np.inf)])) == 1  # complex: numpy's path
    assert first_non_finite(np.array([1.0, np.nan], dtype=">f8")) == 1  # non-native byte order: numpy's path
    assert first_non_finite(np.array([-0.0, 1e308, -1e308, 5e-324])) is None  # extremes that are finite


def test_counts_agree_with_numpy_on_random_placements():
    rng = np.random.default_rng(3)
    for _ in range(50):
        values = rng.normal(size=int(rng.integers(1, 5000))) * 10.0 ** rng.integers(-300, 300)
        hits = rng.integers(0, len(values), size=int(rng.integers(0, 4)))
        values[hits] = rng.choice([np.nan, np.inf, -np.inf], size=len(hits))
        assert count_non_finite(values) == np.count_nonzero(~np.isfinite(values))
        assert any_non_finite(values) == (not np.isfinite(values).all())
