"""The implicit network's step in fewer passes (solvers/hydraulics/vpn/implicit_system.py, implicit.py): each
compiled pass against the numpy expressions it replaces, bit for bit (the same operations in the same order),
on a small box network in a moving mesh's step.

Expected values: the plain formulas of the module docstrings, evaluated by numpy here:
- the residual :math:`R = V^{n+1}\\rho(P) - m^n + \\Delta t\\,(\\text{outflow}(P) - \\dot m_{in})` and its
  scaled norm :math:`\\max_i |R_i| / \\max(m_i^n + 100\\,\\epsilon\\,\\Delta t\\,\\text{size}_i / \\text{tol}, 10^{-300})`
  (StepSystem.residual and StepSystem.scale).
"""

import numpy as np
import pytest

from cosim.fields import FieldStore
from cosim.mesh import SharedMesh
from solvers.hydraulics import create_vpn_implicit

BOX = [[0, 0, 0], [4e-3, 2e-3, 2e-3]]
LINEAR = {"gamma": 0.2, "liquid": {"backend": "linear", "fluid": "water"},
          "boundary": {"xmin": {"kind": "pressure", "value": 3e5}, "xmax": {"kind": "pressure", "value": 1e5}}}
DT = 1e-6  # [s]


def network(options=LINEAR):
    """A box network whose nodes have drifted once (a moving mesh's volume rates), and its step system at DT."""
    mesh = SharedMesh.structured_box(BOX, (8, 4, 4), solid=False)
    comp = create_vpn_implicit(options)
    fields = FieldStore()
    comp.initialize(mesh, fields)
    direction = np.random.default_rng(3).uniform(-1.0, 1.0, mesh.nodes.shape) * 4e-3
    fields["cell.volume_rate"] = mesh.move_nodes(mesh.nodes + 1e-3 * direction, DT)
    comp.receive(fields)
    return comp, comp._assemble(DT)


def plain_residual_norm(system, P):
    R, size = system.residual(P)
    return R, size, np.max(np.abs(R) / system.scale(size)), bool(np.all(np.isfinite(R)))


@pytest.mark.parametrize("options", [LINEAR, LINEAR | {"boundary": LINEAR["boundary"] | {
    "ymin": {"kind": "mass_flow", "value": 1e-7}}}], ids=["held faces", "with a mass inflow"])
def test_the_fused_residual_and_norm_are_the_plain_ones(options):
    comp, system = network(options)
    rng = np.random.default_rng(4)
    for P in (comp.pressure, comp.pressure + rng.normal(0.0, 1e4, comp.pressure.shape)):
        R, size, norm, finite = system.residual_norm(P, system.density(P))
        R0, size0, norm0, finite0 = plain_residual_norm(system, P)
        np.testing.assert_array_equal(R, R0)
        np.testing.assert_array_equal(size, size0)
        assert norm == norm0 and finite is finite0 is True
        assert norm > 0.0  # a moved mesh: the residual at the old pressures is not zero


def test_the_fused_norm_sees_a_non_finite_pressure():
    comp, system = network()
    P = comp.pressure.copy()
    P[5] = np.nan
    R, _, norm, finite = system.residual_norm(P, system.density(P))
    assert not finite and np.isnan(norm) and np.isnan(R[5])
    P[5] = np.inf
    _, _, _, finite = system.residual_norm(P, system.density(P))
    assert not finite


def plain_conservative_masses(comp, dt, P, g, gb, V_new, inflow):
    """The commit's masses as numpy forms them (implicit.py before its compiled pass, .implicit_passes)."""
    model, T = comp._model, comp.temperature
    n, i, j, hb = len(V_new), comp._i, comp._j, comp._held_vp
    flux = g * (P[i] - P[j])
    rho = model.density(P, T)
    m_new = V_new * rho
    compliance = V_new / model.dpressure_ddensity(rho, T)
    label, parts = comp._parts()
    held_out = gb * (P[hb] - comp._held_pressure)
    boundary_out = np.bincount(hb, held_out, n) - inflow
    target = np.bincount(label, comp._mass() - dt * boundary_out, parts)
    m_new += compliance * ((target - np.bincount(label, m_new, parts)) / np.bincount(label, compliance, parts))[label]
    return m_new, flux, held_out, boundary_out


@pytest.mark.parametrize("options", [LINEAR, LINEAR | {"boundary": LINEAR["boundary"] | {
    "ymin": {"kind": "mass_flow", "value": 1e-7}}}, {**LINEAR, "liquid": None}],
    ids=["held faces", "with a mass inflow", "Peng-Robinson water"])
def test_the_compiled_commit_masses_are_the_plain_ones(options):
    comp, system = network(options)
    P = comp.pressure + np.random.default_rng(5).normal(0.0, 1e3, comp.pressure.shape)
    args = (DT, P, system.g, system.gb, system.V_new, system.inflow)
    for got, expected in zip(comp._conservative_masses(*args), plain_conservative_masses(comp, *args)):
        np.testing.assert_array_equal(got, expected)
    # and the part shift of the convergence check: a part's summed residual over its compliance
    R, _ = system.residual(P)
    label, parts = comp._parts()
    model, T = comp._model, comp.temperature
    compliance = system.V_new / model.dpressure_ddensity(model.density(P, T), T)
    expected = float(np.max(np.abs(np.bincount(label, R, parts) / np.bincount(label, compliance, parts))))
    assert comp._part_shift(system, P, R) == expected > 0.0


def test_the_narrow_channel_ends_follow_the_network_s_arrays():
    # implicit_passes.narrow_ends: int32 copies of the channels' ends and held pores, the same values; a
    # network that replaces its channel arrays (a remesh, a changed channel set) gets new ones
    comp, _ = network()
    i, j, hb = comp._narrow_ends()
    assert i.dtype == j.dtype == hb.dtype == np.int32
    for narrow, wide in ((i, comp._i), (j, comp._j), (hb, comp._held_vp)):
        np.testing.assert_array_equal(narrow, wide)
    assert comp._narrow_ends()[0] is i  # kept while the arrays are the same objects
    comp._j = comp._j[::-1].copy()
    np.testing.assert_array_equal(comp._narrow_ends()[1], comp._j)
