"""A macro step rolled back after a remesh (an adaptive retry) goes back to the old mesh, and every
component with it: the coupled thermal + hydraulics bar with advection steps on after the rollback,
bit-identically to a step never remeshed (the contract: a refused step leaves the state unchanged).

Before, the pore network and the heat solver stayed bound to the new mesh and met the old mesh's
fields (hydraulics: ``IndexError`` on ``cell.volume_rate``; thermal: the old channel fluxes in the
advection operator, ``operands could not be broadcast``)."""

from pathlib import Path

import numpy as np
import pytest

from cosim.run import build
from cosim.scene import load_scene

SCENE = Path(__file__).resolve().parents[2] / "scenarios" / "advection_cooling_bar.toml"
SMALL = ["specimen.size=[0.008, 0.008, 0.016]", "mesh.resolution=8", "time.end=2", "coupling.adaptive=true"]


@pytest.fixture(scope="module")
def coupled():
    run, c = build(load_scene(SCENE, SMALL))
    c.initialize()
    c.advance()
    return run, c


def _moved_packing(run):
    rng = np.random.default_rng(0)  # moved enough that the rebuilt mesh has other cell, pore and channel counts
    return run.specimen.positions + 3e-4 * rng.standard_normal(run.specimen.positions.shape)


def test_a_step_rolled_back_after_a_remesh_steps_on_as_if_never_remeshed(coupled):
    run, c = coupled
    thermal = next(x for x in c.components if x.name == "thermal")
    assert thermal.advection  # the upwind operator is built from the received channel fluxes
    snap = c._snapshot()
    old_sizes = c.mesh.entity_sizes()

    c.advance()  # the reference: the same step, no remesh
    reference = {k: np.array(c.fields[k]) for k in ("cell.temperature", "vp.pressure")}

    c._restore(snap)
    c.fields["particle.position"] = _moved_packing(run)
    c._remesh(c.time)
    assert c.mesh.entity_sizes() != old_sizes
    c._restore(snap)  # as an adaptive retry does after a failure later in the macro step
    assert all(getattr(x, "mesh", c.mesh) is c.mesh for x in c.components)
    c.advance()
    for name, value in reference.items():
        np.testing.assert_array_equal(c.fields[name], value, err_msg=name)  # bit-identical: same state, same step
