"""[coupling] and [mesh.remesh]: bounds with one-line errors naming the key, and the schemes by name."""

import pytest

from cosim.scene import SceneError, scene_from_dict

BASE = {"specimen": {"size": [1e-3, 1e-3, 4e-3]}, "mesh": {"structured": [1, 1, 2]},
        "thermal": {"backend": "fvm", "initial_temperature": 300.0}, "time": {"end": 1.0}}


def scene(coupling=None, mesh_remesh=None):
    data = {**BASE, "coupling": {"dt": 0.5, **(coupling or {})}}
    if mesh_remesh is not None:
        data["mesh"] = {**BASE["mesh"], "remesh": mesh_remesh}
    return scene_from_dict(data)


@pytest.mark.parametrize("coupling, message", [
    ({"tolerance": 0}, r"^coupling.tolerance = 0: allowed: a finite number > 0$"),
    ({"tolerance": -1e-3}, r"^coupling.tolerance = -0.001: allowed: a finite number > 0$"),
    ({"max_iterations": 0}, r"^coupling.max_iterations = 0: "),
    ({"acceleration": "anderson"}, r"^coupling.acceleration = 'anderson': allowed: 'none', 'aitken' or 'iqn-ils'$"),
    ({"dt_min": 2.0, "dt_max": 1.0}, r"^coupling: coupling.dt_min = 2.0 exceeds coupling.dt_max = 1.0"),
    ({"coupling_fields": ["cell.temperatur"]}, r"^coupling.coupling_fields = \['cell.temperatur'\]: unknown field 'cell.temperatur'"),
    ({"max_substeps": 0.5}, r"^coupling.max_substeps = 0.5: "),
    ({"scheme": "gauss"}, r"^coupling.scheme = 'gauss': unknown coupling scheme; allowed: implicit, jacobi, lie, strang$"),
])
def test_bad_coupling_input_is_one_line_naming_the_key(coupling, message):
    with pytest.raises(SceneError, match=message) as err:
        scene(coupling)
    assert "\n" not in str(err.value)


@pytest.mark.parametrize("remesh, message", [
    ({"quality": 0}, r"^mesh.remesh.quality = 0: "),
    ({"quality": 1.5}, r"^mesh.remesh.quality = 1.5: "),
    ({"min_interval": -1}, r"^mesh.remesh.min_interval = -1: "),
    ({"on_bond_brake": True}, r"^mesh.remesh.on_bond_brake: unknown key; did you mean on_bond_break\?$"),
])
def test_bad_remesh_input_is_one_line_naming_the_key(remesh, message):
    with pytest.raises(SceneError, match=message):
        scene(mesh_remesh=remesh)


def test_adaptive_end_need_not_be_whole_steps():
    s = scene({"dt": 0.3, "adaptive": True})
    assert s.coupling.adaptive and s.coupling.dt_max is None
    with pytest.raises(SceneError, match="whole number of macro steps"):
        scene({"dt": 0.3})


@pytest.mark.parametrize("scheme, cls", [("lie", "SequentialCoupler"), ("strang", "StrangCoupler"),
                                         ("jacobi", "JacobiCoupler"), ("implicit", "ImplicitCoupler")])
def test_every_scheme_is_built_by_name_and_runs(scheme, cls):
    from cosim.build import build_coupler, build_run

    s = scene({"scheme": scheme})
    coupler = build_coupler(s, build_run(s))
    assert type(coupler).__name__ == cls
    coupler.run(s.time.end)
    assert coupler.time == 1.0 and [r.dt for r in coupler.records] == [0.5, 0.5]
    assert coupler.backends == {"thermal": "thermal.fvm"}


def test_a_coupling_field_nobody_writes_is_a_scene_error():
    from cosim.build import build_coupler, build_run

    s = scene({"scheme": "implicit", "coupling_fields": ["vp.pressure"]})
    with pytest.raises(SceneError, match=r"^coupling.coupling_fields: vp.pressure is written by no component"):
        build_coupler(s, build_run(s))
