"""Quasi-static relaxation after cracking (``kernels.hold_rattlers``, ``DemMechanics._relax_step``).

After the §4 bar cracks, free spheres with no bond and no contact carry the pore network's fluid
force (~0.05 N): with nothing to balance it the fictitious dynamics flung them away (17 mm within
one macro step) and the relaxation never reached its tolerance; spheres on one or two pairs (no
contact moments) rolled about them without end. Checked here: a loose sphere under a force stays
where it is and the step converges; a sphere on a single bond under a sideways force translates to
its force balance but does not spin; a relaxation that cannot converge raises StepFailed and
leaves the state as it was; ``rattler_contacts = 0`` gives back the old behaviour.
"""

import numpy as np
import pytest

from cosim.component import StepFailed
from cosim.fields import FieldStore
from cosim.specimen import Specimen
from solvers.mechanics.dem import DemMechanics

R = 1e-3  # [m]


def pair_and_loose(options=None):
    """A bonded pair, the first sphere fixed by an explicit group, and a third sphere 5 R away touching nothing."""
    spec = Specimen([[0, 0, 0], [1.9 * R, 0, 0], [0, 0, 5 * R]], [R, R, R], [[-2 * R] * 3, [4 * R, 2 * R, 7 * R]],
                    bonds=[[0, 1]])
    dem = DemMechanics(spec, options={"mode": "quasi_static", "boundaries": [{"indices": [0], "kind": "fixed"}],
                                      "fluid_forces": True, **(options or {})})
    fields = FieldStore()
    dem.initialize(None, fields)
    fields["particle.fluid_force"] = np.array([[0, 0, 0], [0, 1e-3, 0], [0, 0, 5e-2]])  # [N] sideways on the bonded one
    dem.receive(fields)
    return dem


def test_a_loose_sphere_under_a_force_is_held_and_the_step_converges():
    dem = pair_and_loose()
    x0 = dem.positions.copy()
    dem.step(1e-3)
    np.testing.assert_array_equal(dem.positions[2], x0[2])  # held (it would fly: F/m = 1,200 m/s^2)
    assert dem.last_unbalanced < dem.options.tolerance and dem.last_held == 1


def test_a_sphere_on_one_bond_translates_to_its_balance_but_does_not_spin():
    dem = pair_and_loose()
    dem.step(1e-3)
    assert np.all(dem.angular_velocities[1] == 0) and np.all(dem.orientations[1] == [1, 0, 0, 0])
    # the bond's shear spring takes the 1 mN: the sphere moved sideways by about F / ks (> 0, well below R)
    assert 0 < dem.positions[1, 1] < 0.01 * R


def test_without_rattler_handling_the_loose_sphere_runs_away_and_the_step_fails():
    dem = pair_and_loose({"rattler_contacts": 0, "max_iterations": 20_000})
    x0 = dem.positions.copy()
    state = dem.save_state()
    with pytest.raises(StepFailed, match="mechanics.max_iterations"):
        dem.step(1e-3)
    # the refused step leaves the state unchanged (the contract)
    np.testing.assert_array_equal(dem.positions, x0)
    for key, value in state.items():
        np.testing.assert_array_equal(dem.save_state()[key], value)
