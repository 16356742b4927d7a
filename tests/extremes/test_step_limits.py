"""The extremes matrix, step limits: the explicit pore network and the DEM at 0.99x and 1.01x of
their own ``max_dt``. At 0.99x the step runs stably; at 1.01x it is refused with one sentence
(:class:`cosim.component.StepTooLargeError`) and leaves the state unchanged (the contract of
``cosim/component.py``). The thermal explicit step is in test_extremes.py.

Bounds and conservation: the explicit network's update is a convex combination of the pore
pressures below its step limit (discrete maximum principle) and its fluxes are antisymmetric, so
a closed network keeps its mass to round-off and its pressures inside their initial range. The
DEM's leapfrog conserves a shadow energy below its stability limit: with no damping and no
boundary, kinetic + elastic energy stays close to its initial value; above the limit a mode grows
geometrically.
"""

import numpy as np
import pytest

from cosim.component import StepTooLargeError
from cosim.fields import FieldStore
from cosim.mesh import SharedMesh
from cosim.specimen import random_packing
from solvers.hydraulics import create_vpn
from solvers.mechanics.dem import DemMechanics

LINEAR_WATER = {"backend": "linear", "fluid": "water"}


def _same_state(a, b) -> bool:
    """Two save_state() results hold the same data (dicts, tuples or arrays, compared exactly)."""
    if isinstance(a, dict):
        return a.keys() == b.keys() and all(_same_state(a[k], b[k]) for k in a)
    if isinstance(a, (list, tuple)):
        return len(a) == len(b) and all(_same_state(x, y) for x, y in zip(a, b))
    if isinstance(a, np.ndarray) or isinstance(b, np.ndarray):
        return np.array_equal(np.asarray(a), np.asarray(b), equal_nan=True)
    return a == b or (a != a and b != b)


@pytest.fixture
def closed_network():
    """A closed 4 x 2 x 2 box of pores (96), random pressures 0.1-1 MPa, compressible water."""
    mesh = SharedMesh.structured_box([[0, 0, 0], [4e-3, 2e-3, 2e-3]], (4, 2, 2), solid=False)
    comp = create_vpn({"liquid": LINEAR_WATER})
    comp.initialize(mesh, FieldStore())
    comp.impose(pressure=np.random.default_rng(7).uniform(1e5, 1e6, mesh.n_vp))
    return comp


def test_explicit_network_at_0_99_max_dt_is_bounded_and_conserves_mass(closed_network):
    comp = closed_network
    mass0 = sum(comp.total_masses())
    low, high = comp.pressure.min(), comp.pressure.max()
    for _ in range(2000):
        comp.step(0.99 * comp.max_dt())
    p = comp.pressure
    assert np.isfinite(p).all()
    # 1e-9 relative: the EOS round trip P -> rho -> P of the linear water (K eps ~ 2e-7 Pa on 1 MPa)
    assert p.min() >= low * (1 - 1e-9) and p.max() <= high * (1 + 1e-9), (p.min(), p.max(), low, high)
    # antisymmetric fluxes: round-off only, ~1e-16 per step over 2000 steps
    assert abs(sum(comp.total_masses()) - mass0) <= 1e-12 * mass0
    assert p.max() - p.min() < 0.1 * (high - low)  # and it did diffuse (a step that did nothing would pass the rest)
    # (with the guard bypassed, 1.5x max_dt overflows to a non-finite pressure within 200 steps)


def test_explicit_network_at_1_01_max_dt_is_refused_unchanged(closed_network):
    comp = closed_network
    comp.step(comp.max_dt())  # a first step at the limit itself is accepted
    before = comp.save_state()
    with pytest.raises(StepTooLargeError) as err:
        comp.step(1.01 * comp.max_dt())
    assert str(err.value).count("\n") == 0 and "max_dt" in str(err.value)
    assert _same_state(comp.save_state(), before)


@pytest.fixture(scope="module")
def specimen():
    return random_packing([3e-3, 3e-3, 4e-3], (0.4e-3, 0.6e-3), n=30, overlap=0.3, seed=5)


def _shaken(specimen):
    """The bonded packing, undamped, at safety 1 (max_dt = min sqrt(m/K)), random velocities of 1 mm/s."""
    dem = DemMechanics(specimen, options={"damping": 0.0, "safety": 1.0})
    dem.initialize(None, FieldStore())
    state = dem.save_state()
    state["_v"] = np.random.default_rng(3).normal(scale=1e-3, size=state["_v"].shape)
    dem.restore_state(state)
    return dem


def test_dem_at_0_99_max_dt_keeps_its_energy(specimen):
    dem = _shaken(specimen)
    dt = 0.99 * dem.max_dt()
    dem.step(dt)
    e0 = dem.kinetic_energy() + dem.elastic_energy()
    worst = 0.0
    for _ in range(3000):
        dem.step(dt)
        worst = max(worst, abs(dem.kinetic_energy() + dem.elastic_energy() - e0) / e0)
    assert np.isfinite(dem.positions).all() and (dem.bond_state == 0).all()
    # 0.5: leapfrog's half-step velocities make the measured energy oscillate by O((omega dt)^2)
    # (measured 0.32 at 0.99x); min sqrt(m/K) keeps a margin below leapfrog's 2/omega_max: with the
    # guard bypassed the drift is 0.50 at 1.5x, 0.93 at 2x and 1e7 at 3x (unstable)
    assert worst < 0.5, worst


def test_dem_at_1_01_max_dt_is_refused_unchanged(specimen):
    dem = _shaken(specimen)
    dem.step(dem.max_dt())
    before = dem.save_state()
    with pytest.raises(StepTooLargeError) as err:
        dem.step(1.01 * dem.max_dt())
    assert str(err.value).count("\n") == 0 and "stable limit" in str(err.value)
    assert _same_state(dem.save_state(), before)
