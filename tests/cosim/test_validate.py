"""validate checks what run checks and estimates the cost; the probe behind the estimate leaves no trace."""

from pathlib import Path

import numpy as np
import pytest

from cosim.build import build_coupler, build_run
from cosim.cli import main
from cosim.estimate import estimate_cost
from cosim.scene import apply_overrides, load_scene, scene_from_dict

SCENARIOS = Path(__file__).resolve().parents[2] / "scenarios"

#: the shipped scenes shrunk to a few macro steps (the probe is a property of the contract, not of the size)
SHRUNK = {
    "heat_diffusion_bar.toml": ["time.end=3.0", "mesh.resolution=8", "specimen.size=[0.01, 0.01, 0.02]"],
    "pressure_diffusion_bar.toml": ["time.end=7.5e-11"],
    "uniaxial_tension_bar.toml": ["time.end=1.5e-4"],
}


def _fields_after_run(name, probe):
    scene = load_scene(SCENARIOS / name, SHRUNK[name])
    run = build_run(scene)
    coupler = build_coupler(scene, run)
    if probe:
        estimate = estimate_cost(scene, run, coupler)
        assert estimate.wall_time() > 0 and all(n >= 1 for n in estimate.substeps.values())
    coupler.initialize()  # as the run loop does, probed or not
    coupler.run(scene.time.end)
    return {k: np.array(coupler.fields[k]) for k in coupler.fields.names()}


@pytest.mark.parametrize("name", sorted(SHRUNK))
def test_the_probe_leaves_the_results_bit_identical(name):
    """The contract: restore_state then step is bit-identical to step, so probing changes nothing."""
    plain = _fields_after_run(name, probe=False)
    probed = _fields_after_run(name, probe=True)
    assert plain.keys() == probed.keys()
    for key in plain:
        np.testing.assert_array_equal(plain[key], probed[key], err_msg=key)  # exact: same arithmetic


def test_validate_prints_the_estimate(capsys):
    code = main(["validate", str(SCENARIOS / "pressure_diffusion_bar.toml"), "--set", "time.end=7.5e-11"])
    out = capsys.readouterr().out
    assert code == 0 and "valid" in out
    line = out.strip().splitlines()[-1]
    assert line.startswith("estimate: 120 cells") and "3 macro steps" in line and "wall time" in line


def test_substeps_follow_the_explicit_limit():
    """An explicit heat scheme sub-cycles dt / (safety max_dt) times (the sequential coupler's rule)."""
    scene = load_scene(SCENARIOS / "heat_diffusion_bar.toml", SHRUNK["heat_diffusion_bar.toml"] + ["thermal.scheme='explicit'"])
    run = build_run(scene)
    coupler = build_coupler(scene, run)
    estimate = estimate_cost(scene, run, coupler, probe=False)
    thermal = coupler.components[0]
    expected = int(np.ceil(scene.coupling.dt / (scene.coupling.safety * thermal.max_dt()) - 1e-12))
    assert estimate.substeps["thermal"] == expected > 1
    assert estimate.wall_time() is None  # no probe, no wall time


@pytest.mark.parametrize("override, message", [
    (["coupling.dt=1e-12", "time.end=1.0"], "macro steps; at most"),  # 1e12 macro steps
    (["thermal.scheme='explicit'", "coupling.dt=1e6", "time.end=1e12"], "sub-steps"),  # explicit at a huge step
])
def test_runs_that_never_end_are_refused_up_front(override, message, capsys, tmp_path):
    code = main(["validate", str(SCENARIOS / "heat_diffusion_bar.toml"), "--no-probe",
                 "--set", "mesh.resolution=8", "--set", "specimen.size=[0.01, 0.01, 0.02]",
                 *[a for o in override for a in ("--set", o)]])
    err = capsys.readouterr().err
    assert code == 2 and message in err and err.count("\n") == 1


def test_validate_refuses_what_run_refuses(tmp_path, capsys):
    """A missing output folder and a prescribed field that a component writes fail validate too."""
    scene = str(SCENARIOS / "uniaxial_tension_bar.toml")
    assert main(["validate", scene, "-o", str(tmp_path / "no" / "x.h5")]) == 2
    assert "does not exist" in capsys.readouterr().err
    assert main(["validate", scene, "--set", "prescribed.particle.velocity=0.0"]) == 2
    assert "mechanics writes this field" in capsys.readouterr().err
    assert main(["validate", scene, "--set", "output.postprocess='scenarios.nothing_here:report'"]) == 2
    assert "cannot import" in capsys.readouterr().err


def test_a_scene_dictionary_with_bounds(tmp_path):
    base = scene_from_dict(apply_overrides({"specimen": {"size": [0.01, 0.01, 0.01]}, "mesh": {"structured": [2, 2, 2]},
                                            "hydraulics": {"backend": "vpn"}, "coupling": {"dt": 1e-9},
                                            "time": {"end": 1e-8}}, []))
    assert base.mesh.structured == (2, 2, 2)


def test_a_prescribed_mesh_field_without_a_mesh_is_refused(capsys):
    """Mechanics only builds no mesh, so a prescribed cell field has no rows to go to (found by the fuzz test)."""
    code = main(["validate", str(SCENARIOS / "uniaxial_tension_bar.toml"), "--set", "prescribed.cell.temperature=300.0"])
    err = capsys.readouterr().err
    assert code == 2 and "prescribed.cell.temperature: cell fields cannot be prescribed here: this scene has no mesh" in err


def test_adaptive_schedule_covers_the_span_in_growing_steps():
    """The §4 scene's schedule: 1e-4 s growing by 1.5 per step to 0.25 s, 17 s in all."""
    from cosim.estimate import adaptive_schedule

    schedule = adaptive_schedule(17.0, 1e-4, 0.25, 1.5)
    sizes = [h for h, _ in schedule]
    assert sizes[:3] == pytest.approx([1e-4, 1.5e-4, 2.25e-4])  # dt growth^k
    assert sizes[-1] == 0.25 and all(n == 1 for _, n in schedule[:-1])
    # growing steps: the first k with 1e-4 1.5^k >= 0.25 is 20 (1.5^19 = 2217 < 2500 <= 1.5^20 = 3325)
    assert len(schedule) - 1 == 20
    grown = sum(sizes[:-1])  # 1e-4 (1.5^20 - 1) / 0.5 = 0.665 s
    assert grown == pytest.approx(1e-4 * (1.5**20 - 1) / 0.5, rel=1e-12)  # geometric sum, round-off only
    assert schedule[-1][1] == int(np.ceil((17.0 - grown) / 0.25))  # the rest at dt_max


def test_an_adaptive_estimate_counts_the_growing_steps():
    """coupling.dt is only the first step of an adaptive run: the estimate counts the growth schedule."""
    from cosim.estimate import adaptive_schedule

    extra = ["coupling.adaptive=true", "coupling.dt=0.01", "coupling.dt_max=1.0", "time.end=3.0"]
    scene = load_scene(SCENARIOS / "heat_diffusion_bar.toml", SHRUNK["heat_diffusion_bar.toml"] + extra)
    run = build_run(scene)
    coupler = build_coupler(scene, run)
    estimate = estimate_cost(scene, run, coupler, probe=False)
    expected = sum(n for _, n in adaptive_schedule(3.0, 0.01, 1.0, coupler.growth))
    assert estimate.adaptive and estimate.macro_steps == expected < 300  # 300 = the count at the first step
    assert f"at least {expected} macro steps (adaptive)" in estimate.line()


class _CompilingOnce:
    """A component whose first sub-step is slow (compilation on a fresh cache) and the rest fast."""

    def __init__(self, first, later):
        self.waits, self.steps = [first], later

    def save_state(self):
        return None

    def restore_state(self, state):
        pass

    def receive(self, fields):
        pass

    def step(self, h):
        import time

        time.sleep(self.waits.pop() if self.waits else self.steps)


def test_a_long_first_probe_step_stands_for_the_run_only_when_the_run_is_short(monkeypatch):
    from cosim import estimate

    monkeypatch.setattr(estimate, "PROBE_BUDGET", 0.05)
    # a run of many sub-steps: the second sub-step is the figure (0.01 s), not the compiling first (0.2 s)
    assert estimate._probe(_CompilingOnce(0.2, 0.01), None, 1.0, run_substeps=100) < 0.1  # sleep's overshoot
    # a run of fewer than PROBE_SHARE sub-steps: the first one alone (a second would cost a share of the run)
    assert estimate._probe(_CompilingOnce(0.2, 0.01), None, 1.0, run_substeps=estimate.PROBE_SHARE - 1) >= 0.2
    # a first sub-step within the budget: the second is timed as before
    assert estimate._probe(_CompilingOnce(0.02, 0.001), None, 1.0, run_substeps=1) < 0.015  # sleep's overshoot
