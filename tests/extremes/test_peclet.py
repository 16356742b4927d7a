"""The extremes matrix, Péclet >= 1e3: thermal advection (fvm, backward Euler) with upwind and TVD
(minmod, van Leer) face values through an open bar of water, warm water entering at zmin.

The bar (the open bar of tests/verification/test_thermal_open_bar.py): 4 x 4 x 20 mm of water,
2e-4 kg/s along z (v = 12.5 mm/s), zmin held at 350 K, zmax at 300 K, 300 K initially. Its Péclet
number v L rho c_p / lambda is 1.7e3 with lambda = 0.6 W/(m K) and 1.7e6 with 6e-4 (cell Péclet
1.7e2 and 1.7e5). Each case must stay within [300, 350] K (the held and initial temperatures: the
discrete maximum principle of a monotone scheme; an unlimited central face value would overshoot)
(upwind to round-off; TVD to TVD_OVERSHOOT, see there) and close its energy balance: stored change = conduction through the held faces + enthalpy in at
the inlet's held temperature - enthalpy out at the outlet cells' (eq. 4 summed over the cells;
the interior face fluxes cancel pairwise whatever the face value).
"""

import sys
from pathlib import Path

import numpy as np
import pytest

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "verification"))
from thermal_helpers import fields_for  # noqa: E402
from test_thermal_open_bar import darcy_fluxes  # noqa: E402

from cosim.component import BuildContext  # noqa: E402
from cosim.mesh import SharedMesh  # noqa: E402
from solvers.thermal import create_fvm  # noqa: E402
from solvers.thermal.finite_volume_operator import TEMPERATURE, boundary_face_conditions, face_normal_distances  # noqa: E402

T_IN, T_OUT, T0 = 350.0, 300.0, 300.0
TOTAL = 2e-4  # [kg/s]
WATER = {"density": 1000.0, "heat_capacity": 4180.0}
HELD = {"zmin": {"kind": "temperature", "value": T_IN}, "zmax": {"kind": "temperature", "value": T_OUT}}


def peclet(lam: float) -> float:
    v = TOTAL / (WATER["density"] * 0.004 * 0.004)
    return v * 0.02 * WATER["density"] * WATER["heat_capacity"] / lam


#: how far a TVD step may leave [300, 350] K: the monotone limiter bounds the TVD correction but adds
#: the upwind advection's share of the high- minus low-order difference unlimited (its module
#: docstring: "the bounds are then not guaranteed where the correction changes the advected
#: temperature"); measured at most 8.4 mK here. Without the limiter the overshoot was 13 K.
TVD_OVERSHOOT = 0.02  # [K]
#: upwind is an M-matrix step: bounded up to the sparse solves' round-off
UPWIND_OVERSHOOT = 1e-9  # [K]
#: energy balance per step, fraction of the enthalpy brought in. Upwind: 1e-10 (the open bar's bound;
#: the solves are at 1e-15). TVD: the limited step's held-face and outlet fluxes blend the low- and
#: high-order stage temperatures, so a balance written with the final temperatures closes only to
#: 6.2e-4 per step (measured, 1.2e-4 over the 40 steps; limited_correction.py); 1e-3 still fails a
#: correction that is not conservative (a source of its own: O(1) of the enthalpy in)
UPWIND_BALANCE, TVD_BALANCE = 1e-10, 1e-3


@pytest.mark.parametrize("lam", [0.6, 6e-4], ids=["Pe1.7e3", "Pe1.7e6"])
@pytest.mark.parametrize("advection_scheme, nonorthogonal_correction", [
    ("upwind", False), ("minmod", False), ("van_leer", False), ("minmod", True), ("van_leer", True)])
def test_high_peclet_advection_is_bounded_and_balances_energy(advection_scheme, nonorthogonal_correction, lam):
    assert peclet(lam) >= 1e3
    upwind = advection_scheme == "upwind"
    slack, balance = (UPWIND_OVERSHOOT, UPWIND_BALANCE) if upwind else (TVD_OVERSHOOT, TVD_BALANCE)
    mesh = SharedMesh.structured_box([[0, 0, 0], [0.004, 0.004, 0.02]], (2, 2, 10), solid=False)
    channel, boundary = darcy_fluxes(mesh, TOTAL)
    comp = create_fvm({"initial_temperature": T0, "boundary": HELD, "advection": True, "advection_scheme": advection_scheme,
                       "nonorthogonal_correction": nonorthogonal_correction, "fluid": {**WATER, "thermal_conductivity": lam}},
                      BuildContext(None, []))
    store = fields_for(mesh)
    store["channel.mass_flux"], store["boundary.mass_flux"] = channel, boundary
    store["contact_channel.mass_flux"] = np.zeros(0)
    comp.initialize(mesh, store)
    kind, value = boundary_face_conditions(mesh, comp.options.boundary)
    _, _, d = face_normal_distances(mesh)
    held = np.flatnonzero(kind == TEMPERATURE)
    inflow = boundary < 0
    dt = 0.05  # [s] a Courant number of 0.31 per 2 mm cell at 12.5 mm/s
    for _ in range(40):  # 2 s: the front crosses the 20 mm bar 1.25 times
        e0 = comp.energy()
        comp.step(dt)
        t = comp.cell_temperature()
        assert np.isfinite(t).all()
        assert t.min() >= T0 - slack and t.max() <= T_IN + slack, (t.min(), t.max())
        conduction = np.sum(lam * mesh.boundary_area[held] / d[held] * (value[held] - t[mesh.boundary_cell[held]]))
        enthalpy_in = np.sum(-boundary[inflow] * WATER["heat_capacity"] * value[inflow])
        enthalpy_out = np.sum(boundary[~inflow] * WATER["heat_capacity"] * t[mesh.boundary_cell[~inflow]])
        expected = dt * (conduction + enthalpy_in - enthalpy_out)  # backward Euler: fluxes at the new time
        assert abs((comp.energy() - e0) - expected) <= balance * dt * enthalpy_in, ((comp.energy() - e0) - expected)
    assert t.max() > T0 + 0.5 * (T_IN - T0)  # the warm front did arrive (a bar that ignores the flow would pass the rest)
