"""Sealed pores in tension: vpn_implicit on the heat bar with 0.9 MPa across it and 30 K of cooling.

Expected values: a sealed part of the network keeps its mass (no channel leaves it, eq. 3) and its
pores their volume (rigid mesh), so each sealed pore keeps its density and its pressure follows the
EOS at that density, P(rho0, T) -- (dP/dT)_rho of the model, 5.5 MPa/K for Peng-Robinson +
Peneloux water, down to -140 MPa here, above its liquid spinodal (< -400 MPa at 293 K). The
face channels alone (contact channels closed) leave 81% of the pore space sealed in 178 parts
(issue 11), the case in which the Newton of vpn_implicit used to give up at the second step.
"""

import numpy as np
import pytest

from cosim.build import build_specimen
from cosim.fields import FieldStore
from cosim.mesh import build_mesh
from cosim.scene import load_scene
from solvers.hydraulics import create_vpn_implicit

HELD = {"zmin": {"kind": "pressure", "value": 1.0e6, "temperature": 293.16},
        "zmax": {"kind": "pressure", "value": 1.0e5, "temperature": 293.16}}


def _cool(contacts: bool):
    scene = load_scene("scenarios/heat_diffusion_bar.toml")
    spec = build_specimen(scene)
    mesh = build_mesh(spec, scene.mesh.resolution, seed=scene.specimen.seed)
    comp = create_vpn_implicit({"liquid": {"backend": "peng_robinson", "fluid": "water", "root": "liquid"},
                                "initial_pressure": 1e5, "read_temperature": True, "contact_channels": contacts,
                                "boundary": HELD})
    fields = FieldStore(mesh.entity_sizes())
    fields.set_size("particle", spec.n_particles)
    fields["cell.temperature"] = np.full(mesh.n_cells, 323.16)
    comp.initialize(mesh, fields)
    label, parts = comp._parts()
    live = np.isin(label, label[comp._held_vp])
    start = {"part_mass": np.bincount(label, comp._mass(), parts), "density": comp._density().copy()}
    for k in range(1, 101):  # coupling.dt = 1 s; the temperatures prescribed per step
        fields["cell.temperature"] = np.full(mesh.n_cells, 323.16 - 0.3 * k)
        comp.receive(fields)
        comp.step(1.0)
    return comp, label, parts, live, start


def _check(comp, label, parts, live, start):
    assert comp.time == pytest.approx(100.0, rel=1e-12)
    sealed_parts = np.setdiff1d(np.arange(parts), np.unique(label[live]))
    assert len(sealed_parts) > 0
    mass = np.bincount(label, comp._mass(), parts)
    rel = np.abs(mass - start["part_mass"])[sealed_parts] / start["part_mass"][sealed_parts]
    assert rel.max() <= 1e-12  # the bound; measured 1.6e-15
    expected = comp.liquid.pressure(start["density"], comp.temperature)
    sealed = ~live
    assert comp.pressure[sealed].min() < -1e8  # deep tension (PR water: 5.5 MPa/K over 30 K from 0.1 MPa)
    # 1e-9 of the tension: the pores of a sealed part trade round-off through their channels
    # (measured 1e-5 Pa of 1.4e8)
    np.testing.assert_allclose(comp.pressure[sealed], expected[sealed], rtol=0, atol=1e-9 * 1.5e8)
    assert np.all(np.isfinite(comp.pressure))


def test_sealed_pores_follow_their_eos_under_cooling():
    _check(*_cool(contacts=False))


@pytest.mark.slow
def test_the_same_with_contact_channels_open():
    _check(*_cool(contacts=True))  # 25 s here: one sealed pore left
