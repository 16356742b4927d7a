import pytest

from cosim.scene import SceneError, apply_overrides, load_scene, scene_from_dict

BASE = {
    "specimen": {"size": [0.01, 0.01, 0.02], "radius_range": [0.001, 0.0015], "porosity": 0.3},
    "thermal": {"backend": "fvm", "scheme": "implicit"},
    "coupling": {"dt": 1.0},
    "time": {"end": 10.0},
}


def test_round_trip_through_toml(tmp_path):
    scene = scene_from_dict(BASE)
    path = tmp_path / "s.toml"
    path.write_text(scene.to_toml())
    again = load_scene(path)
    assert again == scene
    assert again.physics() == ["thermal"]  # missing sections mean that physics is off
    assert again.thermal.options() == {"scheme": "implicit"}


def test_overrides_set_dotted_keys_with_toml_values(tmp_path):
    path = tmp_path / "s.toml"
    path.write_text(scene_from_dict(BASE).to_toml())
    s = load_scene(path, ["thermal.scheme=explicit", "coupling.dt=0.5", "mesh.resolution=32"])
    assert s.thermal.options()["scheme"] == "explicit" and s.coupling.dt == 0.5 and s.mesh.resolution == 32


@pytest.mark.parametrize(
    "override, message",
    [
        ("coupling.dt=-1", r"^coupling.dt = -1: allowed: a finite number > 0$"),
        ("coupling.dtt=1", r"^coupling.dtt: unknown key; did you mean dt\?$"),
        ("specimen.porosity=1.5", r"^specimen.porosity = 1.5: allowed: a finite number \(0, 1\)$"),
        ("output.fields=['cell.temprature']", r"did you mean cell.temperature"),
        ("coupling.order=['mechanics']", r"not sections of this scene"),
    ],
)
def test_bad_input_gives_one_line_naming_key_and_value(override, message):
    with pytest.raises(SceneError, match=message) as err:
        scene_from_dict(apply_overrides(BASE, [override]))
    assert "\n" not in str(err.value)


def test_no_physics_is_refused():
    data = {k: v for k, v in BASE.items() if k != "thermal"}
    with pytest.raises(SceneError, match="no physics"):
        scene_from_dict(data)


def test_missing_file_and_bad_toml(tmp_path):
    with pytest.raises(SceneError, match="does not exist"):
        load_scene(tmp_path / "nope.toml")
    bad = tmp_path / "bad.toml"
    bad.write_text("[time\nend = 1")
    with pytest.raises(SceneError, match="not valid TOML"):
        load_scene(bad)
