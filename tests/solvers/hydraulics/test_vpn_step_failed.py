"""A step that cannot be taken raises cosim.component.StepFailed and leaves the state unchanged
(the contract, cosim/component.py), in both network backends."""

import numpy as np
import pytest

from cosim.component import StepFailed
from cosim.fields import FieldStore
from cosim.mesh import SharedMesh
from cosim.testing import states_equal
from solvers.hydraulics import create_vpn, create_vpn_implicit

BAR = [[0, 0, 0], [0.01, 0.0005, 0.0005]]


def _network(factory, options):
    mesh = SharedMesh.structured_box(BAR, (10, 1, 1), solid=False)
    fields = FieldStore(mesh.entity_sizes())
    fields.set_size("particle", 1)
    fields["cell.temperature"] = np.full(mesh.n_cells, 293.15)
    comp = factory({"read_temperature": True, "initial_pressure": 1e5,
                    "boundary": {"xmin": {"kind": "pressure", "value": 2e5}}} | options)
    comp.initialize(mesh, fields)
    return comp, fields


def test_implicit_newton_that_does_not_converge_fails_cleanly():
    # PR water cooled by 200 K in one step needs more than the 2 Newton iterations allowed
    comp, fields = _network(create_vpn_implicit, {"liquid": {"backend": "peng_robinson", "fluid": "water",
                                                             "root": "liquid"}, "max_newton_iterations": 2})
    fields["cell.temperature"] = np.full(len(fields["cell.temperature"]), 93.15)
    comp.receive(fields)
    before = comp.save_state()
    with pytest.raises(StepFailed, match="vpn_implicit"):
        comp.step(1.0)
    assert states_equal(before, comp.save_state()) is None


def test_explicit_non_finite_state_fails_cleanly():
    comp, fields = _network(create_vpn, {"liquid": {"backend": "linear", "fluid": "water"}})
    dt = comp.max_dt()
    comp.volume_rate = np.full_like(comp.volume, -np.inf)  # a broken input: the pores' volume to -inf
    comp._cached_rates = None
    before = comp.save_state()
    with pytest.raises(StepFailed, match="hydraulics.vpn"):
        comp.step(min(dt, 1e-15))
    assert states_equal(before, comp.save_state()) is None


def test_implicit_commit_that_fails_restores_the_pores(monkeypatch):
    # a non-finite state found while the step's masses are committed (_update_state raises): the pores, the
    # flux sums, the time and the outflow are those before the step (the kept factors are the solver's own
    # state, advanced by the solve as before)
    comp, fields = _network(create_vpn_implicit, {"liquid": {"backend": "linear", "fluid": "water"}})
    comp.step(1e-3)
    comp.receive(fields)
    comp.step(1e-3)
    before = comp.save_state()

    def broken(*args, **kwargs):
        raise FloatingPointError("pore 0 has a non-finite pressure")

    monkeypatch.setattr(comp, "_update_state", broken)
    with pytest.raises(StepFailed, match="vpn_implicit"):
        comp.step(1e-3)
    monkeypatch.undo()
    after = comp.save_state()
    assert before.pop("lu") is not None and after.pop("lu") is not None
    assert states_equal(before, after) is None
