"""Quasi-static DEM with ``thermal_increment``: a step's thermal shrink is applied along its load path.

A chain of bonded spheres with both ends fixed carries ONE force in all its bonds (series springs),
so when it is cooled slowly the weakest bond (the smallest R_min^2 T) breaks first and the chain,
cut, carries nothing more: one crack (tests/solvers/mechanics/test_dem_verification.py checks the
drop at which it comes). Applied in one relaxation, a shrink well past that drop overloads every bond
at the first force evaluation and breaks them together; split into sub-increments it must give the
slow-cooling answer.
"""

import numpy as np
import pytest

from cosim.fields import FieldStore
from cosim.materials import Material
from cosim.specimen import Specimen
from solvers.mechanics.dem import DemMechanics

MAT = Material()
R = 1.0e-3  # [m]
CRITICAL = MAT.tensile_strength / (1.8 * MAT.young_modulus * MAT.thermal_expansion)  # [K] the equal-sphere chain at 1.8 R spacing, 131 K (test_dem_verification.py)


def cooled_once(drop, **options):
    """8 bonded spheres along x, the first (fixed) one of radius 0.9 R so that bond 0-1 is the weakest;
    both ends fixed; cooled by ``drop`` [K] in one exchange and one quasi-static step. Returns the DEM."""
    n = 8
    x = np.zeros((n, 3))
    x[:, 0] = np.arange(n) * 1.8 * R
    radii = np.full(n, R)
    radii[0] = 0.9 * R
    spec = Specimen(x, radii, [[-R, -R, -R], [x[-1, 0] + R, R, R]], [[k, k + 1] for k in range(n - 1)])
    dem = DemMechanics(spec, options={"mode": "quasi_static", "thermal_expansion": True, **options, "boundaries": [
        {"region": "xmin", "thickness": 0.5 * R, "kind": "fixed"},
        {"region": "xmax", "thickness": 0.5 * R, "kind": "fixed"}]})
    return cool_in_one_step(dem, 293.15, drop)


def cool_in_one_step(dem, start, drop):
    """Initialise ``dem`` at the uniform temperature ``start`` [K] (its reference), then cool every
    sphere by ``drop`` [K] in one exchange and one quasi-static step of 1 s. Returns ``dem``."""
    n = len(dem.radii)
    fields = FieldStore()
    fields.set_size("particle", n)
    fields["particle.temperature"] = np.full(n, start)
    dem.initialize(None, fields)
    dem.receive(fields)  # T_ref
    fields["particle.temperature"] = np.full(n, start - drop)
    dem.receive(fields)
    dem.step(1.0)
    return dem


def test_sub_increments_break_only_the_weakest_bond():
    drop = 1.5 * CRITICAL  # 50 % past the equal-sphere chain's crack (the weak bond's comes earlier)
    dem = cooled_once(drop, thermal_increment=1e-4)  # 1e-4 of radius: ~4% of the failure strain T / E_c = 2.4e-3
    assert dem.bond_state.tolist() == [1, 0, 0, 0, 0, 0, 0]  # the series chain: bond 0-1 alone, in tension
    assert dem.last_substeps == int(np.ceil(MAT.thermal_expansion * drop / 1e-4))
    # the radii end where the received temperature puts them
    assert np.allclose(dem._r / dem._r0, 1 - MAT.thermal_expansion * drop, rtol=1e-12)  # r0 (1 + beta dT), exact


def test_all_at_once_breaks_the_chain_in_several_places():
    """Why the option exists: the same step without it (every bond past its strength in one relaxation)."""
    dem = cooled_once(1.5 * CRITICAL)
    assert np.count_nonzero(dem.bond_state) > 1, dem.bond_state
