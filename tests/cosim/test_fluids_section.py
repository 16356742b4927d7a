"""[fluids]: each pore fluid chosen once in the scene and shared by the hydraulics and the thermal backend."""

import pytest

from cosim.build import build_components, build_specimen
from cosim.scene import SceneError, scene_from_dict

BASE = {"specimen": {"size": [0.01, 0.002, 0.002]}, "mesh": {"structured": [4, 1, 1]},
        "hydraulics": {"backend": "vpn"}, "thermal": {"backend": "fvm", "initial_temperature": 300.0},
        "coupling": {"dt": 1e-6}, "time": {"end": 1e-6}}


def _components(data):
    scene = scene_from_dict(data)
    return {c.name: c for c in build_components(scene, build_specimen(scene))}


def test_one_water_serves_hydraulics_and_thermal():
    comps = _components({**BASE, "fluids": {"water": {"eos": "linear"}}})
    water = comps["hydraulics"].liquid
    assert type(water).__name__ == "LinearFluid"
    fluid = comps["thermal"].options.fluid
    # the thermal constants not given are the same model's rho, lambda, c_p at 0.101325 MPa and the initial 300 K
    assert fluid.density == float(water.density(101325.0, 300.0))
    assert fluid.thermal_conductivity == float(water.thermal_conductivity(101325.0, 300.0))
    assert fluid.heat_capacity == float(water.isobaric_heat_capacity(101325.0, 300.0))
    assert fluid.gas_density == float(comps["hydraulics"].gas.density(101325.0, 300.0))


def test_without_fluids_the_default_is_the_papers_water_on_its_liquid_root_everywhere():
    comps = _components(BASE)
    water = comps["hydraulics"].liquid
    assert type(water).__name__ == "PengRobinsonFluid"
    assert comps["thermal"].options.fluid.density == float(water.density(101325.0, 300.0))


def test_a_transport_table_keeps_the_default_equation_of_state_and_its_root():
    scene = scene_from_dict({**BASE, "fluids": {"water": {"transport": {"dynamic_viscosity": 1e-3,
                                                                         "thermal_conductivity": 0.6,
                                                                         "isobaric_heat_capacity": 4180.0}}}})
    assert scene.fluids.water.eos == "peng_robinson" and scene.fluids.water.parameters()["root"] == "liquid"
    comps = _components(scene.model_dump())
    assert comps["thermal"].options.fluid.heat_capacity == 4180.0  # from the scene's one water


@pytest.mark.parametrize("change, message", [
    ({"fluids": {"water": {"eos": "nonsense"}}}, r"^fluids.water.eos = 'nonsense': unknown equation of state; allowed: "),
    ({"fluids": {"water": {"eos": "linear", "bulk": 1.0}}}, r"^fluids.water: equation of state 'linear': "),
    ({"fluids": {"water": {"eos": "linear"}}, "hydraulics": {"backend": "vpn", "liquid": {"fluid": "water"}}},
     r"^hydraulics.liquid: the scene chooses its fluids once, in \[fluids\]"),
])
def test_bad_or_repeated_fluid_choices_are_refused_in_one_line(change, message):
    with pytest.raises(SceneError, match=message):
        _components({**BASE, **change})


def test_a_saved_scene_reads_back_with_the_same_fluid_choice():
    import tomllib

    own = {**BASE, "hydraulics": {"backend": "vpn", "liquid": {"backend": "linear", "fluid": "water"}}}
    again = scene_from_dict(tomllib.loads(scene_from_dict(own).to_toml()))
    assert "fluids" not in again.model_fields_set  # its hydraulics.liquid is still the one choice
    assert type(_components(again.model_dump(exclude={"fluids"}))["hydraulics"].liquid).__name__ == "LinearFluid"
    chosen = scene_from_dict(tomllib.loads(scene_from_dict({**BASE, "fluids": {"water": {"eos": "linear"}}}).to_toml()))
    assert chosen.fluids.water.eos == "linear" and "fluids" in chosen.model_fields_set
