"""What the heat step at a DEM step keeps between its calls, and when it must not.

- The pores' homogenised fluid in one compiled pass (solvers.thermal.properties.homogenised_fluid_cells)
  against the array form it replaced (homogenised_fluid, then rho * c_p): bit for bit, no tolerance.
- The build after a receive is refused (the system is built again) when a received input changed, also
  when the caller wrote the new values into the very array it sent before: expected, the run that sent a
  new array with the same values, bit for bit, and not the run that sent nothing new (a stale build).
- The geometry lag kept for max_dt and the build after the receive is that of the nodes now: a move (new
  node arrays) gives the lag of the new nodes (geometry_lag's), not the kept one.
"""

import numpy as np
import pytest

from cosim.build import build_coupler, build_run
from solvers.thermal.finite_volume_operator import geometry_lag
from solvers.thermal.properties import homogenised_fluid, homogenised_fluid_cells
from tests.couplers.yade_like_scene import yade_like_scene

EDGE = 6e-3  # [m]: ~140 spheres, the small YADE-like scene of tests/solvers/thermal/test_explicit_limit.py
EXPLICIT = {"scheme": "explicit", "nonorthogonal_correction": False}
WATER_AIR = (0.6, 0.026, 4180.0, 1005.0)  # lambda_l, lambda_g [W/(m K)], c_p,l, c_p,g [J/(kg K)]


def _same(a, b):
    """Equal bit for bit (the signs of zeros and NaN where they are too)."""
    a, b = np.asarray(a), np.asarray(b)
    return a.shape == b.shape and a.dtype == b.dtype and a.tobytes() == b.tobytes()


@pytest.mark.parametrize("average", ["volume", "mass"])
def test_homogenised_fluid_cells_equal_the_array_form_bit_for_bit(average):
    rng = np.random.default_rng(4)
    n = 500
    fraction = rng.uniform(-0.2, 1.2, n)  # clipped to [0, 1] outside
    fraction[:4] = [0.0, -0.0, 1.0, np.nan]  # the clip keeps -0.0 and NaN
    rho_l, rho_g = rng.uniform(950.0, 1050.0, n), rng.uniform(0.5, 3.0, n)
    lam, rho_cp, cp = homogenised_fluid_cells(fraction, rho_l, rho_g, *WATER_AIR, average)
    rho_ref, lam_ref, cp_ref = homogenised_fluid(fraction, rho_l, rho_g, *WATER_AIR, heat_capacity_average=average)
    assert _same(lam, lam_ref) and _same(cp, cp_ref) and _same(rho_cp, rho_ref * cp_ref)
    assert np.isnan(cp[3]) and not np.isnan(cp[4:]).any()  # (the NaN went through, the others are numbers)
    # scalar inputs take the array form, broadcast to the pores
    lam_s, rho_cp_s, cp_s = homogenised_fluid_cells(0.5, 990.0, 1.2, *WATER_AIR, average)
    rho_ref, lam_ref, cp_ref = homogenised_fluid(0.5, 990.0, 1.2, *WATER_AIR, heat_capacity_average=average)
    assert _same(np.ravel(lam_s), np.ravel(lam_ref)) and _same(np.ravel(rho_cp_s), np.ravel(rho_ref * cp_ref))
    assert _same(np.ravel(cp_s), np.ravel(cp_ref))


def _coupled(thermal):
    run = build_run(yade_like_scene(EDGE, thermal))
    coupler = build_coupler(yade_like_scene(EDGE, thermal), run)
    comps = {c.name: c for c in run.components}
    coupler.initialize()
    coupler.dt = coupler.safety * comps["mechanics"].max_dt() * (1.0 - 1e-9)
    return coupler, comps["thermal"]


@pytest.mark.parametrize("thermal", [EXPLICIT, {}], ids=["explicit two-point", "default"])
def test_a_build_is_refused_when_a_received_array_was_changed_in_place(thermal):
    """After two coupled steps the heat receives the coupler's fields and steps, then receives them again
    with only every other channel flux 1% larger: written into the array it received ("in place"), or as a
    new array ("new"); "none" changes nothing. The larger fluxes change the advection operator, so the
    second step must build it again: "in place" must equal "new" bit for bit and differ from "none" (a
    stale build). 1%: a step of half the limit max_dt gives stays within the limit of the larger fluxes."""
    name = "channel.mass_flux"
    runs = {}
    for how in ("none", "in place", "new"):
        coupler, heat = _coupled(thermal)
        for _ in range(2):
            coupler.advance()
        fields = coupler.fields
        heat.receive(fields)
        dt = 0.5 * min(heat.max_dt(), coupler.dt)
        heat.step(dt)
        assert not heat._dirty  # (built for what it received)
        if how == "in place":
            held = fields._data[name]  # the store holds its arrays read-only: made writable here to stand
            held.flags.writeable = True  # for a source that changes an array it passed (the heat copies it)
            held[::2] *= 1.01  # the caller's array, the one received, changed in place
        elif how == "new":
            fields[name] = np.where(np.arange(len(fields[name])) % 2 == 0, 1.01, 1.0) * fields[name]
        heat.receive(fields)
        assert heat._dirty == (how != "none")
        heat.step(dt)
        runs[how] = heat.cell_temperature()
    assert np.array_equal(runs["in place"], runs["new"])
    if thermal == EXPLICIT:  # (the default step from the same pore state scales the fluxes by the mass the
        # network moved, none: its temperatures do not show them; there the refusal is the build flag above)
        assert not np.array_equal(runs["in place"], runs["none"])  # the larger fluxes changed the temperatures


def test_the_kept_geometry_lag_is_that_of_the_current_nodes():
    coupler, heat = _coupled({**EXPLICIT, "geometry_tolerance": 0.1})
    for _ in range(2):
        coupler.advance()
    reference = heat._conduction_cache[4]
    mesh = heat.mesh
    assert heat._geometry_lag_holds(reference)
    lag = heat.geometry_lag
    assert lag == geometry_lag(mesh.nodes, reference[0], mesh.cells, reference[1])  # kept for these nodes
    moved = mesh.nodes + 0.01 * reference[1].min() * np.array([1.0, 0.0, 0.0])  # a rigid shift: a new lag
    mesh.move_nodes(moved, 1.0)
    heat._geometry_lag_holds(reference)
    expected = geometry_lag(mesh.nodes, reference[0], mesh.cells, reference[1])
    assert heat.geometry_lag == expected and expected != lag
