"""The initial exchange on the issue's thermal + mechanics case: a warm bonded bar with fixed ends.

Before the fix the DEM took its reference temperature before thermal had published and fell back
to 293.15 K, so a bar at 333.16 K swelled by beta * 40 K at the first exchange and its bonds broke.
Now every component publishes before any reads, and the DEM takes T_ref at its first receive.
"""

import numpy as np
import pytest

from cosim.build import build_coupler, build_run
from cosim.scene import scene_from_dict

WARM = 333.16

SCENE = {
    "specimen": {"size": [0.004, 0.004, 0.008], "radius_range": [0.0006, 0.0009], "porosity": 0.4, "overlap": 0.4,
                 "seed": 3},
    "mesh": {"resolution": 8},
    "materials": {"concrete": {"thermal_expansion": 1e-3}},  # 100 x concrete's, so that a 40 K error breaks bonds at once
    "mechanics": {"backend": "dem", "boundaries": [{"region": "zmin", "kind": "fixed"}, {"region": "zmax", "kind": "fixed"}]},
    "thermal": {"backend": "fvm", "scheme": "implicit", "initial_temperature": WARM,
                "boundary": {"zmin": {"kind": "temperature", "value": 293.16}, "zmax": {"kind": "temperature", "value": 293.16}}},
    "coupling": {"dt": 2e-5},
    "time": {"end": 1e-4},
}


@pytest.mark.parametrize("scheme", ["lie", "strang", "jacobi", "implicit"])
def test_dem_reference_is_the_published_initial_temperature_and_no_bond_breaks(scheme):
    scene = scene_from_dict({**SCENE, "coupling": {**SCENE["coupling"], "scheme": scheme}})
    run = build_run(scene)
    dem = next(c for c in run.components if c.name == "mechanics")
    coupler = build_coupler(scene, run)
    coupler.initialize()
    assert "particle.temperature" in coupler.fields  # published by thermal before anyone read
    coupler.advance()
    np.testing.assert_allclose(dem._t_ref, WARM, rtol=1e-14)  # the bar's temperature (round-off of thermal's volume mean)
    # r0 (1 + beta (T - T_ref)): within beta * 0.1 K (the held ends cool the end spheres by mK in 20 us),
    # against beta * 40 K = 4 % with the old default T_ref
    np.testing.assert_allclose(dem.radii, run.specimen.radii, rtol=1e-3 * 0.1)
    coupler.run(scene.time.end)
    assert int(np.count_nonzero(coupler.fields["bond.state"])) == 0  # no bond breaks at the first exchange


def test_a_wrong_reference_would_break_bonds_at_once():
    """The old fallback, T_ref = 293.15 K while the bar is at 333.16 K, forced through the option:
    the same run then breaks bonds in its first 0.1 ms (so the test above can fail)."""
    scene = scene_from_dict({**SCENE, "mechanics": {**SCENE["mechanics"], "reference_temperature": 293.15}})
    run = build_run(scene)
    coupler = build_coupler(scene, run)
    coupler.run(scene.time.end)
    assert int(np.count_nonzero(coupler.fields["bond.state"])) > 0


def test_implicit_iterates_the_temperature_and_restores_the_moving_mesh():
    """Implicit on the same bar: particle.temperature is the coupling field (the DEM reads it,
    thermal reads nothing back), so with the plain fixed point the second iteration reproduces
    the first one's output and the step converges in 2 iterations; the mesh nodes restored at each iteration end where a
    Lie step (thermal first) puts them, to round-off."""
    results = {}
    for scheme in ("implicit", "lie"):
        order = ["thermal", "mechanics"]  # thermal steps on the unmoved mesh in both
        scene = scene_from_dict({**SCENE, "coupling": {**SCENE["coupling"], "scheme": scheme, "order": order,
                                                        "acceleration": "none"}})
        run = build_run(scene)
        coupler = build_coupler(scene, run)
        coupler.run(4e-5)
        results[scheme] = (coupler.mesh.nodes.copy(), coupler.records)
    assert results["implicit"][1][0].iterations == 2 and all(r.iterations == 2 for r in results["implicit"][1])
    # 1e-15 m on nodes of a 1e-2 m bar: round-off (the thermal solver's kept factors make its solve path,
    # direct or refined to 1e-13, depend on the factorisations made, which the iterations change; 7.7e-18 m)
    np.testing.assert_allclose(results["implicit"][0], results["lie"][0], rtol=0, atol=1e-15)



WET = {
    "specimen": {"size": [0.004, 0.004, 0.008], "radius_range": [0.0008, 0.0011], "porosity": 0.35, "overlap": 0.5,
                 "cut": True, "seed": 3},
    "mesh": {"resolution": 8},
    "hydraulics": {"backend": "vpn_implicit", "liquid": {"backend": "linear", "fluid": "water"},
                   "initial_pressure": 1e5, "boundary": {"zmin": {"kind": "pressure", "value": 1e5}}},
    "thermal": {"backend": "fvm", "scheme": "implicit", "initial_temperature": 323.16, "advection": True,
                "boundary": {"zmin": {"kind": "temperature", "value": 293.16}}},
    "coupling": {"dt": 1.0},
    "time": {"end": 1.0},
}


def test_the_pores_publish_their_state_at_thermal_initial_temperatures():
    """The network fills at the cells' initial temperatures (its initial_reads), so the coupler
    initialises thermal first and the water published in the exchange is the water at 323.16 K
    (linear water model: 992.0 kg/m^3, not the 998.2 of its default 293.15 K), the same that thermal's
    first operator holds."""
    from couplers.base import initialisation_order

    scene = scene_from_dict(WET)
    run = build_run(scene)
    hydraulics = next(c for c in run.components if c.name == "hydraulics")
    thermal = next(c for c in run.components if c.name == "thermal")
    assert [c.name for c in run.components].index("hydraulics") < [c.name for c in run.components].index("thermal")
    coupler = build_coupler(scene, run)  # the wiring switches the network's temperature read on
    assert [c.name for c in initialisation_order(coupler.components)] == ["thermal", "hydraulics"]
    coupler.initialize()
    published = np.asarray(coupler.fields["vp.liquid_density"])
    np.testing.assert_array_equal(published, hydraulics.liquid_density)  # the settled state, bit for bit
    np.testing.assert_array_equal(thermal._fluid_state[1], hydraulics.liquid_density)  # thermal's water
    expected = hydraulics.liquid.density(np.full(1, 1e5), np.full(1, 323.16))[0]  # the model at 0.1 MPa, 323.16 K
    np.testing.assert_allclose(published, expected, rtol=1e-12)  # round-off of mass / volume
    assert abs(expected - 998.2) > 5.0  # the test tells the two temperatures apart


def test_initialisation_order_puts_writers_first_and_keeps_the_given_order_otherwise():
    from types import SimpleNamespace as C

    from couplers.base import initialisation_order

    a = C(name="a", writes={"x"}, initial_reads=())
    b = C(name="b", writes={"y"}, initial_reads={"z"})  # waits for c
    c = C(name="c", writes={"z"}, initial_reads={"y"})  # and c for b: a cycle, the given order decides
    d = C(name="d", writes={"w"}, initial_reads={"x"})  # after a, which comes first anyway
    e = C(name="e", writes=set())  # no initial_reads attribute at all
    # the free ones in the given order first, then the cycle in the given order
    assert [k.name for k in initialisation_order([a, b, c, d, e])] == ["a", "d", "e", "b", "c"]
    f = C(name="f", writes={"v"}, initial_reads={"u"})
    g = C(name="g", writes={"u"}, initial_reads=())
    assert [k.name for k in initialisation_order([f, a, g])] == ["a", "g", "f"]
