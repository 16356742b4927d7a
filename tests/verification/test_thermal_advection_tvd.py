"""TVD advection (thermal.advection_scheme = "minmod" / "van_leer") against Ogata & Banks (1961):
a column of water with uniform velocity v, the inlet held at T1 (first-type condition), diffusivity
D, semi-infinite:

    (T - T0)/(T1 - T0) = 1/2 [erfc((z - v t) / (2 sqrt(D t))) + exp(v z / D) erfc((z + v t) / (2 sqrt(D t)))]

The numerical diffusivity is the D that fits the computed profile best. Run this file to print the
study at 20-640 cells: ``python tests/verification/test_thermal_advection_tvd.py``.
"""

import numpy as np
import pytest
from scipy.optimize import minimize_scalar
from scipy.special import erfc
from thermal_helpers import fields_for

from cosim.component import BuildContext
from cosim.mesh import SharedMesh
from solvers.thermal import create_fvm

V, D, LENGTH, T_END = 1e-4, 5e-7, 0.1, 300.0  # [m/s], [m^2/s], [m], [s]: Peclet vL/D = 20
RHO, CP = 1000.0, 4180.0
T0, T1 = 300.0, 301.0


def ogata_banks(z, t, diffusivity):
    s = 2.0 * np.sqrt(diffusivity * t)
    with np.errstate(over="ignore", invalid="ignore"):
        second = np.where(V * z / diffusivity < 700, np.exp(np.minimum(V * z / diffusivity, 700)) * erfc((z + V * t) / s), 0.0)
    return T0 + (T1 - T0) * 0.5 * (erfc((z - V * t) / s) + np.nan_to_num(second))


def column(n, advection_scheme, time_scheme="tr_bdf2", courant=0.5):
    """The computed column at T_END and its cell centroids' z."""
    h = LENGTH / n
    mesh = SharedMesh.structured_box([[0, 0, 0], [h, h, LENGTH]], (1, 1, n), solid=False)
    comp = create_fvm({"initial_temperature": T0, "scheme": time_scheme, "advection": True, "advection_scheme": advection_scheme,
                       "boundary": {"zmin": {"kind": "temperature", "value": T1}},
                       "fluid": {"density": RHO, "heat_capacity": CP, "thermal_conductivity": D * RHO * CP}},
                      BuildContext(None, []))
    store = fields_for(mesh)
    velocity = np.array([0.0, 0.0, V])
    faces = mesh.channel_face
    store["channel.mass_flux"] = RHO * mesh.face_area[faces] * (mesh.face_normal[faces] @ velocity)
    store["boundary.mass_flux"] = RHO * mesh.boundary_area * (mesh.boundary_normal @ velocity)  # + out
    store["contact_channel.mass_flux"] = np.zeros(0)
    comp.initialize(mesh, store)
    steps = int(np.ceil(T_END / (courant * h / V)))
    for _ in range(steps):
        comp.step(T_END / steps)
    return mesh.centroids[:, 2], comp.cell_temperature()


def fitted(z, t):
    """(max error vs Ogata-Banks with D [K], the best-fitting numerical diffusivity [m^2/s])."""
    best = minimize_scalar(lambda d: float(np.sum((t - ogata_banks(z, T_END, d)) ** 2)), bounds=(0.2 * D, 5 * D),
                           method="bounded", options={"xatol": 1e-12})
    return float(np.abs(t - ogata_banks(z, T_END, D)).max()), float(best.x)


@pytest.fixture(scope="module")
def errors():
    return {scheme: [fitted(*column(n, scheme)) for n in (20, 40, 80)] for scheme in ("upwind", "van_leer", "minmod")}


def test_limited_advection_diffuses_less_than_upwind(errors):
    # upwinding adds v h / 2 of numerical diffusivity (h = 5 ... 1.25 mm: +50 ... +12% of D); the
    # limited schemes take most of it away: at every resolution their fitted D is closer to 5e-7
    for i in range(3):
        up = abs(errors["upwind"][i][1] - D)
        for scheme in ("van_leer", "minmod"):
            assert abs(errors[scheme][i][1] - D) < 0.5 * up, (scheme, i, errors)


def test_limited_advection_converges_faster(errors):
    h = LENGTH / np.array([20, 40, 80])
    order = {s: np.polyfit(np.log(h), np.log([e[0] for e in errors[s]]), 1)[0] for s in errors}
    # upwind is first order; van Leer measurably above it (smooth profile, limiter active only at the front)
    assert 0.7 < order["upwind"] < 1.3, order
    assert order["van_leer"] > order["upwind"] + 0.3, order


def test_limited_advection_stays_bounded():
    # the correction is part of the step the monotone limiter bounds: no new extrema at Courant 2
    _, t = column(40, "van_leer", courant=2.0)
    assert t.min() >= T0 - 1e-9 and t.max() <= T1 + 1e-9, (t.min() - T0, t.max() - T1)


if __name__ == "__main__":
    print(f"Ogata-Banks column, v = {V} m/s, D = {D} m^2/s, t = {T_END} s, TR-BDF2 at Courant 0.5")
    print(f"{'cells':>6} {'scheme':<9} {'max error K':>12} {'fitted D':>11} {'D_num / D':>10}")
    for n in (20, 40, 80, 160, 320, 640):
        for scheme in ("upwind", "minmod", "van_leer"):
            err, d_fit = fitted(*column(n, scheme))
            print(f"{n:>6} {scheme:<9} {err:>12.4g} {d_fit:>11.4g} {d_fit / D:>10.4f}", flush=True)
