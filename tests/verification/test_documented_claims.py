"""Figures that README.md states as what a command prints, held in the fast suite.

README: the permeability example (the suite's 181-sphere bar, gap apertures, 48 surface points per
sphere) "prints 1.16e-8 m^2". The convergence of that figure under refinement is held by
tests/solvers/hydraulics/test_vpn_permeability.py (24, 48, 96 points in the fast suite; 192 and
three mesh seeds in the slow study).
"""

import pytest

from cosim.mesh import build_mesh
from solvers.hydraulics.vpn.permeability import effective_permeability


def test_readme_permeability_example_prints_its_figure(small_specimen):
    # the README's specimen is random_packing([0.01, 0.01, 0.02], (0.001, 0.0015), porosity=0.3,
    # overlap=0.4, seed=1): the suite's small_specimen (tests/conftest.py)
    k = effective_permeability(build_mesh(small_specimen, 48), "z", aperture="gap").permeability
    # the README's three digits stand for +-0.5e-10; 0.1e-10 more for the Delaunay's platform round-off
    # (measured 1.1649e-8, at the edge of the rounding)
    assert k == pytest.approx(1.16e-8, abs=0.6e-10)
