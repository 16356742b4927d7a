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


SCENARIOS = __import__("pathlib").Path(__file__).resolve().parents[2] / "scenarios"


@pytest.mark.parametrize(
    "override, message",
    [
        # (override of the shipped heat scene, the one line it must give: key, value, what is allowed)
        ("time.end=1e999", r"^time.end = inf: allowed: a finite number > 0$"),
        ("coupling.dt=inf", r"^coupling.dt = inf: allowed: a finite number > 0$"),
        ("coupling.dt=nan", r"^coupling.dt = nan: allowed: a finite number > 0$"),
        ("specimen.size=[1e999, 0.01, 0.05]", r"^specimen.size.0 = inf: allowed: a finite number \(0, 10\]$"),
        ("materials.solid.density=1e300", r"^materials.solid.density = 1e\+300: allowed: a finite number \[1, 100000\]$"),
        ("materials.solid.young_modulus=1e30", r"young_modulus = 1e\+30: allowed: a finite number \[1000, 1e\+13\]$"),
        ("materials.solid.density=1e-30", r"density = 1e-30: allowed"),
        ("specimen.porosity=1.0", r"^specimen.porosity = 1.0: allowed: a finite number \(0, 1\)$"),
        ("specimen.n=100", r"^specimen: porosity = 0.1 and n = 100 exclude each other"),
        ("specimen.radius_range=[0.002, 0.001]", r"need rmin <= rmax"),
        ("fluids.water.eos=nonsense", r"^fluids.water.eos = 'nonsense': unknown equation of state; allowed: coolprop, linear, "
                                      r"peng_robinson, thermo$"),
        ("fluids.wat.eos='linear'", r"^fluids.wat: unknown key; did you mean water\?$"),
        ("therml.scheme='implicit'", r"^therml: unknown key; did you mean thermal\?$"),
        ("specimn.seed=1", r"^specimn: unknown key; did you mean specimen\?$"),
        ("coupling.dts=1.0", r"^coupling.dts: unknown key; did you mean dt\?$"),
        ("time.end=true", r"^time.end = True: allowed: a number$"),
        ("mesh.structured=[0, 1, 1]", r"mesh.structured"),  # needs no spheres; the bound comes first
        ("coupling.dt=1e-12", r"^time.end / coupling.dt = 1e\+14 macro steps; at most 1e\+07"),
        ("prescribed.cell.nothing=1.0", r"^prescribed: unknown field 'cell.nothing'"),
    ],
)
def test_physical_bounds_refused_in_one_line(override, message):
    with pytest.raises(SceneError, match=message) as err:
        load_scene(SCENARIOS / "heat_diffusion_bar.toml", [override])
    text = str(err.value)
    assert "\n" not in text and len(text) <= 160


def test_structured_mesh_sizes_are_bounded():
    data = {"specimen": {"size": [0.01, 0.001, 0.001]}, "hydraulics": {"backend": "vpn"}, "coupling": {"dt": 1e-9},
            "time": {"end": 1e-8}}
    for structured, message in [([0, 1, 1], r"^mesh.structured.0 = 0: allowed: a whole number \[1, 10000\]$"),
                                ([-3, 1, 1], r"^mesh.structured.0 = -3: allowed"),
                                ([1000, 1000, 10], r"^mesh.structured = \[1000, 1000, 10\]: 6e\+07 cells; at most 2e\+06")]:
        with pytest.raises(SceneError, match=message):
            scene_from_dict({**data, "mesh": {"structured": structured}})
    assert scene_from_dict({**data, "mesh": {"structured": [20, 1, 1]}}).mesh.structured == (20, 1, 1)


def test_a_non_finite_value_in_a_backend_table_is_refused():
    """Backends validate their own tables later; an infinity or NaN anywhere is refused up front."""
    with pytest.raises(SceneError, match=r"^thermal.fluid.gas_density = inf: allowed: a finite number$"):
        load_scene(SCENARIOS / "heat_diffusion_bar.toml", ["thermal.fluid.gas_density=inf"])


def test_latin1_and_folders_are_one_line(tmp_path):
    path = tmp_path / "s.toml"
    path.write_bytes(b"[time]\nend = 1.0 # 20 \xb0C\n")
    with pytest.raises(SceneError, match=r"not UTF-8 text \(byte 0xb0 on line 2\)"):
        load_scene(path)
    with pytest.raises(SceneError, match="is a folder"):
        load_scene(tmp_path)
