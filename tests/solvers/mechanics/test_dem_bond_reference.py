"""The bonds' rest overlap under thermal expansion (``mechanics.bond_reference``).

Thermoelasticity (Duhamel-Neumann): a uniform temperature change of an unconstrained body causes no
stress; the body only scales by ``1 + beta dT``. For bonded spheres stress-free as built with overlaps
``u0`` this holds when the rest overlap scales with the radii (``"expanding"``, the default): the
packing scaled about any point by ``s = 1 + beta dT`` is then exactly stress-free. With the rest
overlap kept as built (``"fixed"``) the scaled packing loads every bond by ``kn beta dT u0``, and
bonds of different overlap want different contractions: a free bar of the §4 kind (overlaps up to
0.4 of the centre distance) cracks all through when cooled by a few tens of kelvin.
"""

import numpy as np
import pytest

from cosim.materials import Material
from cosim.specimen import bar_specimen
from solvers.mechanics.dem import DemMechanics
from tests.solvers.mechanics.test_dem_thermal_increment import cool_in_one_step

BETA = 8.3e-4  # [1/K] the §4 solid's linear expansion
DROP = 12.0  # [K] a 1% shrink (the §4 bar's mean cooling over 17 s is 39 K, d50 -3.23%)


@pytest.fixture(scope="module")
def bar():
    # 2.5 x 2.5 x 5 mm of 0.4-0.6 mm spheres, packed as the §4 bar (porosity 0.1, overlap 0.6, cut at the box)
    return bar_specimen(2.5e-3, 5e-3, (0.4e-3, 0.6e-3), porosity=0.1, overlap=0.6, cut=True, seed=3)


def cooled_free_bar(specimen, reference):
    """The bar with no boundary condition, quasi-static, cooled uniformly by DROP in one exchange
    (in sub-increments of 1e-4 of the radius as the §4 scene, 100 relaxations). Returns the DEM."""
    dem = DemMechanics(specimen, [Material(thermal_expansion=BETA)], options={
        "mode": "quasi_static", "thermal_expansion": True, "thermal_increment": 1e-4, "bond_reference": reference})
    return cool_in_one_step(dem, 372.16, DROP)


def bond_strength(specimen):
    """T Rmin^2 per bond [N] (DESIGN.md §1), the scale of a bond force."""
    r, b = specimen.radii, specimen.bonds
    return Material().tensile_strength * np.minimum(r[b[:, 0]], r[b[:, 1]]) ** 2


def test_a_uniformly_cooled_free_bar_is_stress_free_and_scaled(bar):
    dem = cooled_free_bar(bar, "expanding")
    s = 1 - BETA * DROP
    assert dem.broken_bond_counts() == (0, 0)
    fn, _ = dem.bond_forces()
    # the exact state carries no force; the relaxation stops at an unbalanced-force ratio of 1e-3
    # (mechanics.tolerance) and leaves ~1e-3 of the strengths in the bonds (1.2e-3 measured), against
    # bonds at their strength with the fixed reference (below)
    assert np.max(np.abs(fn) / bond_strength(bar)) < 1e-2
    # the shape: the packing as built scaled by s about its centroid, up to a rigid rotation (a free
    # body's rotation is not loaded: the relaxation leaves it where it drifted; removed by Kabsch's fit)
    x0, x = bar.positions - bar.positions.mean(axis=0), dem.positions - dem.positions.mean(axis=0)
    u, _, vt = np.linalg.svd((s * x0).T @ x)
    scaled = s * x0 @ (u @ vt)
    # 2e-3 of the largest shrink displacement: the relaxation's residual motion (4e-4 measured)
    assert np.max(np.abs(x - scaled)) < 2e-3 * np.max(np.abs((1 - s) * x0))
    assert np.allclose(dem.radii, s * bar.radii, rtol=1e-12)  # r0 (1 + beta dT)


def test_with_the_fixed_reference_the_same_cooling_cracks_the_free_bar(bar):
    """The defect the expanding reference removes: kn beta dT u0 against the bond strengths."""
    dem = cooled_free_bar(bar, "fixed")
    tension, _ = dem.broken_bond_counts()
    assert tension > 0.05 * len(bar.bonds), (tension, len(bar.bonds))  # a cracked free bar (0 with "expanding")


def test_the_option_is_validated(bar):
    with pytest.raises(ValueError, match="mechanics.bond_reference"):
        DemMechanics(bar, options={"bond_reference": "scaled"})
