"""Figures that README.md and BENCHMARKS.md state, held in the fast suite.

The specimen of these figures is ``random_packing([0.01, 0.01, 0.02], (0.001, 0.0015),
porosity=0.3, overlap=0.4, seed=1)``, the suite's ``small_specimen`` (tests/conftest.py); the
permeability is that of :func:`effective_permeability` with gap apertures and the default contact
channels, as the README's command and ``benchmarks/bench_permeability.py`` compute it.

* README: the permeability example "prints 1.16e-8 m^2" at 48 surface points per sphere, "1.24e-8
  at 96" (mesh seed 0, the default);
* BENCHMARKS (effective permeability against the mesh resolution): the means over mesh seeds 0, 1,
  2 of 9.037, 11.939 and 12.512 e-9 m^2 at 24, 48 and 96 points, which change by 32% and 4.8% per
  doubling. The last doubling (0.85% from 96 to 192) is the benchmark's measurement; the slow study
  ``test_gap_permeability_converges_over_mesh_seeds`` holds it below 2%.

The CoolProp table errors of BENCHMARKS are held by ``tests/verification/test_coolprop_tables.py``.
Which test holds each numeric claim of README.md, BENCHMARKS.md and docs/ is listed in
docs/mutation.md ("Documented claims").
"""

import numpy as np
import pytest

from cosim.mesh import build_mesh
from solvers.hydraulics.vpn.permeability import effective_permeability

RESOLUTIONS = (24, 48, 96)
SEEDS = (0, 1, 2)  #: bench_permeability.py's --seeds 3

#: BENCHMARKS' table, k gap [1e-9 m^2], mean over the three mesh seeds
TABLE_MEANS = {24: 9.037, 48: 11.939, 96: 12.512}

#: half a unit of the last printed digit, and 0.01e-9 m^2 more for the Delaunay's platform
#: round-off (the allowance of the README figures below)
PRINTED = 0.0005 + 0.01


@pytest.fixture(scope="module")
def permeabilities(small_specimen):
    """k [m^2] per (resolution, mesh seed)."""
    return {(res, seed): effective_permeability(build_mesh(small_specimen, res, seed=seed), "z",
                                                aperture="gap").permeability
            for res in RESOLUTIONS for seed in SEEDS}


def test_readme_permeability_example_prints_its_figures(permeabilities):
    # the README's three digits stand for +-0.5e-10; 0.1e-10 more for the Delaunay's platform round-off
    # (measured 1.1649e-8 and 1.2403e-8)
    assert permeabilities[48, 0] == pytest.approx(1.16e-8, abs=0.6e-10)
    assert permeabilities[96, 0] == pytest.approx(1.24e-8, abs=0.6e-10)


def test_benchmarks_permeability_means_and_their_changes_per_doubling(permeabilities):
    means = {res: 1e9 * np.mean([permeabilities[res, seed] for seed in SEEDS]) for res in RESOLUTIONS}
    for res in RESOLUTIONS:  # measured 9.037246, 11.939433, 12.512038
        assert means[res] == pytest.approx(TABLE_MEANS[res], abs=PRINTED), res
    # the changes as BENCHMARKS prints them (two digits: +-0.5 of the last); measured 32.1%, 4.80%
    first = (means[48] - means[24]) / means[24]
    second = (means[96] - means[48]) / means[48]
    assert first == pytest.approx(0.32, abs=0.005)
    assert second == pytest.approx(0.048, abs=0.0005)
