"""Shared fixtures: small specimens and meshes built once per session."""

import pytest

from cosim.mesh import build_mesh
from cosim.specimen import random_packing


@pytest.fixture(scope="session")
def small_specimen():
    """About 180 spheres, radii 1-1.5 mm, in a 10 x 10 x 20 mm box, porosity 0.3 (concrete-like overlap)."""
    return random_packing([0.01, 0.01, 0.02], (0.001, 0.0015), porosity=0.3, overlap=0.4, seed=1)


@pytest.fixture(scope="session")
def small_mesh(small_specimen):
    return build_mesh(small_specimen)
