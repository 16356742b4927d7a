import numpy as np
import pytest

from cosim.specimen import (
    Specimen,
    lens_volume,
    load_packing,
    random_packing,
    sphere_volume,
    union_volume_monte_carlo,
)


def test_packing_reaches_target_porosity_and_overlap(small_specimen):
    s = small_specimen
    assert abs(s.porosity() - 0.3) < 0.01  # the growth stops at the first scale at or below the target
    d = np.linalg.norm(s.positions[s.bonds[:, 0]] - s.positions[s.bonds[:, 1]], axis=1)
    ri, rj = s.radii[s.bonds[:, 0]], s.radii[s.bonds[:, 1]]
    overlap = (ri + rj - d) / np.minimum(ri, rj)
    assert overlap.max() <= 0.4 + 0.02 + 1e-12  # the relaxation meets the limit to RELAX_TOLERANCE = 0.02
    assert np.all(s.positions - s.radii[:, None] >= s.box[0] - 1e-12)
    assert np.all(s.positions + s.radii[:, None] <= s.box[1] + 1e-12)
    assert s.coordination_number() > 4  # a bonded concrete-like packing is well connected


def test_packing_is_reproducible_by_seed():
    a = random_packing([0.01] * 3, (0.001, 0.0015), n=60, seed=3)
    b = random_packing([0.01] * 3, (0.001, 0.0015), n=60, seed=3)
    c = random_packing([0.01] * 3, (0.001, 0.0015), n=60, seed=4)
    assert np.array_equal(a.positions, b.positions) and np.array_equal(a.bonds, b.bonds)
    assert not np.array_equal(a.positions, c.positions)


def test_lens_volume_limits():
    """Closed form of the intersection of two spheres against its limits."""
    assert lens_volume(1.0, 1.0, 2.0) == 0.0
    assert np.isclose(lens_volume(1.0, 0.5, 0.2), sphere_volume(0.5))
    # two unit spheres at distance 1: V = 5 pi / 12 (textbook value)
    assert np.isclose(lens_volume(1.0, 1.0, 1.0), 5 * np.pi / 12, rtol=1e-14)


def test_pairwise_union_volume_against_monte_carlo(small_specimen):
    s = small_specimen
    mc, se = union_volume_monte_carlo(s.positions, s.radii, s.box, 400_000, seed=2)
    # 4 standard errors of the estimate plus 0.3% for triple overlaps, which the pairwise formula ignores
    assert abs(s.union_volume() - mc) < 4 * se + 3e-3 * mc


def test_save_and_load_round_trip(tmp_path, small_specimen):
    s = small_specimen
    for name in ("p.csv", "p.h5"):
        s.save(tmp_path / name)
        t = load_packing(tmp_path / name)
        assert np.array_equal(t.positions, s.positions) and np.array_equal(t.radii, s.radii)
        assert np.array_equal(t.box, s.box) and np.array_equal(t.bonds, s.bonds)


def test_bad_input_is_named():
    with pytest.raises(ValueError, match="porosity must lie in"):
        random_packing([0.01] * 3, (0.001, 0.002), porosity=1.5)
    with pytest.raises(ValueError, match="radius_range"):
        random_packing([0.01] * 3, (0.002, 0.001), n=10)
    with pytest.raises(ValueError, match="does not fit"):
        random_packing([0.001] * 3, (0.001, 0.002), n=2)
    with pytest.raises(ValueError, match="radii must be positive"):
        Specimen([[0, 0, 0]], [-1.0], [[0, 0, 0], [1, 1, 1]])
    with pytest.raises(FileNotFoundError, match="does not exist"):
        load_packing("/nonexistent/packing.csv")


def test_cannot_overfill():
    with pytest.raises(ValueError, match="cannot place"):
        random_packing([0.004] * 3, (0.001, 0.0011), n=40, overlap=0.0)


def test_low_porosity_cut_specimen_against_monte_carlo():
    """Spheres crossing the box faces (cut = True) and overlaps beyond the pairwise limit: the
    porosity (quasi-random union volume, clipped to the box) agrees with plain Monte Carlo."""
    s = random_packing([0.01, 0.01, 0.02], (0.001, 0.0015), porosity=0.1, overlap=0.6, seed=1, cut=True)
    assert np.any(s.positions - s.radii[:, None] < s.box[0])  # some spheres do cross the faces
    assert np.all((s.positions >= s.box[0]) & (s.positions <= s.box[1]))  # centres stay inside
    mc, se = union_volume_monte_carlo(s.positions, s.radii, s.box, 400_000, seed=3)
    # 4 standard errors of Monte Carlo plus 2e-3 for the Sobol estimate (2^17 points) used inside
    assert abs((1 - mc / s.box_volume) - s.porosity()) < 4 * se / s.box_volume + 2e-3
    assert abs(s.porosity() - 0.1) < 0.01
