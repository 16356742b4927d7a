"""Advection with inflow enthalpy through held faces and contact channels, and a moving mesh.

The open bar: water flowing along z through a structured box (prescribed, divergence-free mass
fluxes from a two-point Darcy solve: exact mass balance per cell), entering at zmin held at 350 K,
leaving at zmax held at 300 K. Its energy balance (stored change = conduction through the held
faces + enthalpy in - enthalpy out, eq. 4 summed over the cells) must close to 1e-10 relative.
"""

import numpy as np
import pytest
import scipy.sparse.linalg as spla
from thermal_helpers import fields_for

from cosim.component import BuildContext
from cosim.materials import Material
from cosim.mesh import SharedMesh
from solvers.thermal import create_fvm
from solvers.thermal.finite_volume_operator import TEMPERATURE, boundary_face_conditions, conduction_parts, face_normal_distances
from solvers.thermal.options import parse_options

T_IN, T_OUT, T0 = 350.0, 300.0, 300.0
WATER = {"density": 1000.0, "thermal_conductivity": 0.6, "heat_capacity": 4180.0}
HELD = {"zmin": {"kind": "temperature", "value": T_IN}, "zmax": {"kind": "temperature", "value": T_OUT}}


def darcy_fluxes(mesh, total):
    """Mass fluxes [kg/s] of a two-point potential flow from zmin (p = 2) to zmax (p = 1), scaled to
    ``total`` kg/s through the bar: (channel (C,), boundary (G,) positive out). Divergence-free per cell."""
    kind, value = boundary_face_conditions(mesh, parse_options({"boundary": {
        "zmin": {"kind": "temperature", "value": 2.0}, "zmax": {"kind": "temperature", "value": 1.0}}}).boundary)
    parts = conduction_parts(mesh, np.ones(mesh.n_cells), kind, value, correction=False)
    k_mat, s = parts.linear_matrix()
    p = spla.splu(k_mat.tocsc()).solve(s)
    q_int = parts.conductance * (parts.div @ p)
    q_bnd = np.zeros(len(mesh.boundary_cell))
    q_bnd[parts.dirichlet] = parts.boundary_conductance * (parts.select @ p - parts.held)
    scale = total / -q_bnd[q_bnd < 0].sum()
    return scale * q_int[mesh.channel_face], scale * q_bnd


def open_bar(total=2e-4, lam=0.6):
    mesh = SharedMesh.structured_box([[0, 0, 0], [0.004, 0.004, 0.02]], (2, 2, 10), solid=False)
    channel, boundary = darcy_fluxes(mesh, total)
    comp = create_fvm({"initial_temperature": T0, "boundary": HELD, "advection": True, "nonorthogonal_correction": False,
                       "fluid": {**WATER, "thermal_conductivity": lam}}, BuildContext(None, []))
    store = fields_for(mesh)
    store["channel.mass_flux"] = channel
    store["boundary.mass_flux"] = boundary
    store["contact_channel.mass_flux"] = np.zeros(0)
    comp.initialize(mesh, store)
    return mesh, comp, boundary


def test_the_prescribed_flow_balances_mass_in_every_cell():
    mesh, _, boundary = open_bar()
    channel, _ = darcy_fluxes(mesh, 2e-4)
    faces = mesh.face_cells[mesh.channel_face]
    net = np.bincount(faces[:, 0], channel, mesh.n_cells) - np.bincount(faces[:, 1], channel, mesh.n_cells)
    net += np.bincount(mesh.boundary_cell, boundary, mesh.n_cells)
    assert np.abs(net).max() < 1e-15 and abs(boundary.sum()) < 1e-15  # kg/s: LU round-off of 2e-4 kg/s


def test_open_bar_energy_balance_closes():
    mesh, comp, boundary = open_bar()
    kind, value = boundary_face_conditions(mesh, comp.options.boundary)
    _, _, d = face_normal_distances(mesh)
    held = np.flatnonzero(kind == TEMPERATURE)
    cp, dt = WATER["heat_capacity"], 0.5
    for _ in range(5):
        e0 = comp.energy()
        comp.step(dt)
        t = comp.cell_temperature()
        cells = mesh.boundary_cell[held]
        # conduction into the bar through the held faces, two-point (lambda A / d) (T_f - T_c)
        conduction = np.sum(WATER["thermal_conductivity"] * mesh.boundary_area[held] / d[held] * (value[held] - t[cells]))
        inflow = boundary < 0
        enthalpy_in = np.sum(-boundary[inflow] * cp * value[inflow])  # at the held inlet temperature
        enthalpy_out = np.sum(boundary[~inflow] * cp * t[mesh.boundary_cell[~inflow]])  # at the cell's
        expected = dt * (conduction + enthalpy_in - enthalpy_out)  # backward Euler: fluxes at the new time
        # 1e-10 of the enthalpy brought in (the requirement; LU and flux sums are at 1e-15)
        assert abs((comp.energy() - e0) - expected) <= 1e-10 * dt * enthalpy_in, ((comp.energy() - e0) - expected)


def test_inflow_brings_the_held_temperature_without_conduction():
    # no conduction (1e-9 W/(m K)): only the inflow enthalpy can warm the bar; 20 flow-through times
    mesh, comp, _ = open_bar(lam=1e-9)
    residence = 1000.0 * mesh.volumes.sum() / 2e-4  # [s] pore volume / volume flow
    for _ in range(40):
        comp.step(residence / 2)
    t = comp.cell_temperature()
    # backward Euler at half a residence time per step: 20 residence times bring the inlet's 350 K
    # to every cell to within 0.1 K (without inflow enthalpy the bar stays at 300 K)
    assert t.min() > T_IN - 0.1 and t.max() <= T_IN + 1e-9, (t.min(), t.max())


def test_contact_channels_carry_enthalpy_upwind():
    mesh = SharedMesh.structured_box([[0, 0, 0], [0.001, 0.001, 0.004]], (1, 1, 4), solid=False)
    source, target = 0, mesh.n_cells - 1  # two cells with no face between them
    mesh.contact_channel_vp = np.array([[mesh.cell_vp[source], mesh.cell_vp[target]]])
    comp = create_fvm({"advection": True, "nonorthogonal_correction": False,
                       "fluid": {**WATER, "thermal_conductivity": 1e-12}}, BuildContext(None, []))
    store = fields_for(mesh)
    t0 = np.full(mesh.n_cells, T0)
    t0[source] = T_IN
    store["cell.temperature"] = t0
    store["channel.mass_flux"] = np.zeros(mesh.n_channels)
    store["boundary.mass_flux"] = np.zeros(len(mesh.boundary_cell))
    store["contact_channel.mass_flux"] = np.array([1e-6])  # [kg/s] from the first pore to the second
    comp.initialize(mesh, store)
    dt = 0.1
    comp.step(dt)
    t = comp.cell_temperature()
    c = WATER["density"] * WATER["heat_capacity"] * mesh.volumes[target]
    g = 1e-6 * WATER["heat_capacity"]
    # backward Euler of C dT/dt = g (T_up - T): exact up to the 1e-12 W/(m K) conduction (~1e-10 K)
    assert t[target] == pytest.approx((c / dt * T0 + g * T_IN) / (c / dt + g), abs=1e-8)
    assert t[source] == pytest.approx(T_IN, abs=1e-8)  # the upwind pore loses nothing (advective form)


def moving_box():
    mesh = SharedMesh.structured_box([[0, 0, 0], [0.004, 0.004, 0.008]], (3, 3, 6))
    solid = Material(density=2600.0, thermal_conductivity=3.0, heat_capacity=800.0)
    return mesh, solid


def test_energy_is_conserved_as_cells_change_volume():
    mesh, solid = moving_box()
    comp = create_fvm({"scheme": "tr_bdf2"}, BuildContext(None, [solid]))  # adiabatic walls
    store = fields_for(mesh)
    store["cell.temperature"] = 300.0 + 30.0 * np.sin(np.pi * mesh.centroids[:, 2] / 0.008)
    comp.initialize(mesh, store)
    e0 = comp.energy()
    x0 = mesh.nodes.copy()
    for k in range(1, 6):  # a prescribed motion: stretch along z and shear in x, cells change volume
        x = x0.copy()
        x[:, 2] *= 1.0 + 0.05 * k
        x[:, 0] += 0.02 * k * x0[:, 2] * (x0[:, 0] > 0) * (x0[:, 0] < 0.004)
        mesh.move_nodes(x, 1.0)
        comp.step(1.0)
    assert np.ptp(mesh.volumes) > 0 and mesh.volumes.sum() > 1.2 * 0.004 * 0.004 * 0.008  # it did move
    # 1e-12 relative: per-cell heat kept through each move, flux sums at round-off of ~3e4 J
    assert abs(comp.energy() - e0) <= 1e-12 * abs(e0), (comp.energy() - e0) / e0


def test_the_operator_follows_the_moving_mesh():
    # explicit limit C / sum G: uniform scaling by s multiplies G by s and keeps C (each cell keeps its
    # mass, so its heat capacity), so the limit by 1/s (unchanged if the operator did not follow the nodes)
    mesh, solid = moving_box()
    comp = create_fvm({"scheme": "explicit"}, BuildContext(None, [solid]))
    comp.initialize(mesh, fields_for(mesh))
    before = comp.max_dt()
    mesh.move_nodes(mesh.nodes * 1.1, 1.0)
    assert comp.max_dt() == pytest.approx(before / 1.1, rel=1e-12)  # round-off of the geometry
