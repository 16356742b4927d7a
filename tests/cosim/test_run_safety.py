"""Output safety of `cosim run` (cosim/run.py): refused output paths, a failed or killed run never
destroys an earlier result and keeps its frames in <stem>.partial.h5, derived files never collide
with the run file, a post-processing failure is one line after the run file is closed (exit 4),
frames at a time interval."""

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import h5py
import numpy as np
import pytest

from cosim.cli import main
from cosim.component import StepFailed
from cosim.io import read_run

HERE = Path(__file__).resolve().parent

SCENE = """
[specimen]
size = [0.01, 0.01, 0.04]
[mesh]
structured = [2, 2, 4]
[thermal]
backend = "fvm"
scheme = "implicit"
initial_temperature = 323.16
advection = false
fluid = { density = 1000.0, thermal_conductivity = 0.6, heat_capacity = 4180.0, liquid_fraction = 1.0 }
[thermal.boundary]
zmin = { kind = "temperature", value = 293.16 }
[coupling]
dt = 0.5
[time]
end = 3.0
"""


@pytest.fixture
def scene(tmp_path):
    path = tmp_path / "heat.toml"
    path.write_text(SCENE)
    return path


def _run(scene, out, *extra):
    return main(["run", str(scene), "--no-progress", "-o", str(out), *extra])


def _one_line(capsys):
    err = capsys.readouterr().err.strip()
    assert err and err.count("\n") == 0 and "Traceback" not in err, err
    return err


@pytest.mark.parametrize("name, why", [
    ("heat.toml", ".h5 or .hdf5"),  # the scene file itself
    ("notes.txt", ".h5 or .hdf5"),
    ("out.png", ".h5 or .hdf5"),
    ("out.xdmf", ".h5 or .hdf5"),
    ("folder.h5", "is a folder"),
    ("foreign.h5", "not written by cosim"),
    ("missing/out.h5", "does not exist"),
    ("run.partial.h5", "unfinished runs"),
])
def test_refused_output_paths_exit_2_and_touch_nothing(tmp_path, scene, capsys, name, why):
    (tmp_path / "folder.h5").mkdir()
    (tmp_path / "notes.txt").write_text("keep me")
    with h5py.File(tmp_path / "foreign.h5", "w") as f:
        f["data"] = np.arange(3)
    before = {p: p.stat().st_mtime_ns for p in tmp_path.rglob("*")}
    assert _run(scene, tmp_path / name) == 2
    assert why in _one_line(capsys)
    assert {p: p.stat().st_mtime_ns for p in tmp_path.rglob("*")} == before  # nothing written or changed


def test_scene_file_renamed_h5_is_refused(tmp_path, capsys):
    scene = tmp_path / "heat.h5"
    scene.write_text(SCENE)
    assert _run(scene, scene) == 2 and "scene file" in _one_line(capsys)
    assert scene.read_text() == SCENE


def test_overwrite_replaces_a_foreign_file(tmp_path, scene):
    out = tmp_path / "foreign.h5"
    with h5py.File(out, "w") as f:
        f["data"] = np.arange(3)
    assert _run(scene, out, "--overwrite") == 0
    assert len(read_run(out)["time"]) == 7


def test_a_failed_run_keeps_the_earlier_result_and_its_frames(tmp_path, scene, capsys, monkeypatch):
    out = tmp_path / "heat.h5"
    assert _run(scene, out) == 0
    good = out.read_bytes()
    sidecar = out.with_suffix(".xdmf").read_text()
    from solvers.thermal.component_base import ThermalComponentBase as Base

    calls = {"n": 0}
    original = Base.step

    def failing(self, dt):
        calls["n"] += 1
        if calls["n"] == 2 + 4:  # after the estimate's two probe steps (restored), at the run's fourth step
            raise StepFailed("thermal: a made-up failure at the fourth step")
        return original(self, dt)

    monkeypatch.setattr(Base, "step", failing)
    capsys.readouterr()
    assert _run(scene, out) == 3
    err = _one_line(capsys)
    assert "made-up failure" in err and "heat.partial.h5" in err and "unchanged" in err
    assert out.read_bytes() == good and out.with_suffix(".xdmf").read_text() == sidecar  # earlier result intact
    partial = read_run(tmp_path / "heat.partial.h5")
    assert list(partial["time"]) == [0.0, 0.5, 1.0, 1.5]  # the frames before the failed step


def test_a_killed_run_keeps_the_earlier_result(tmp_path, scene):
    out = tmp_path / "heat.h5"
    assert _run(scene, out) == 0
    good = out.read_bytes()
    slow = tmp_path / "slow.toml"
    slow.write_text(SCENE.replace("end = 3.0", "end = 5000.0"))  # long enough to be killed mid-way
    proc = subprocess.Popen([sys.executable, "-m", "cosim.cli", "run", str(slow), "--no-progress", "-o", str(out)],
                            cwd=HERE.parents[1], stderr=subprocess.PIPE)
    partial = tmp_path / "heat.partial.h5"
    deadline = time.monotonic() + 120
    while time.monotonic() < deadline and not partial.exists():
        time.sleep(0.1)
    time.sleep(1.0)
    os.kill(proc.pid, signal.SIGKILL)
    proc.wait()
    assert partial.exists() and out.read_bytes() == good
    assert len(read_run(partial)["time"]) >= 1  # a readable partial file, for inspection


def test_derived_files_never_collide_with_the_run_file(tmp_path, scene):
    out = tmp_path / "run.hdf5"
    assert _run(scene, out) == 0
    names = sorted(p.name for p in tmp_path.iterdir())
    assert names == ["heat.toml", "run.hdf5", "run.xdmf"]
    assert "run.hdf5:/mesh/0/cells" in (tmp_path / "run.xdmf").read_text()  # names the final file


def test_postprocess_failure_is_one_line_after_the_run_file_is_closed(tmp_path, scene, capsys):
    out = tmp_path / "heat.h5"
    # json.loads exists (so validation passes) but fails when called with (run file, scene)
    assert _run(scene, out, "--set", "output.postprocess='json:loads'") == 4
    err = _one_line(capsys)
    assert "postprocess" in err and "json:loads" in err and "complete" in err
    assert len(read_run(out)["time"]) == 7  # the run file is whole and closed
    with h5py.File(out, "r"):
        pass


def test_frames_at_a_time_interval(tmp_path, scene):
    out = tmp_path / "heat.h5"
    assert _run(scene, out, "--set", "output.interval=1.0") == 0
    assert list(read_run(out)["time"]) == [0.0, 1.0, 2.0, 3.0]
    assert _run(scene, out, "--set", "output.interval=0.7") == 0
    # the coupler shortens its 0.5 s steps to land on each multiple of 0.7 s, and on the end
    assert np.allclose(read_run(out)["time"], [0.0, 0.7, 1.4, 2.1, 2.8, 3.0], rtol=0, atol=1e-12)  # sums of steps


def test_every_and_interval_together_are_refused(tmp_path, scene, capsys):
    assert _run(scene, tmp_path / "x.h5", "--set", "output.interval=1.0", "--set", "output.every=2") == 2
    assert "not both" in _one_line(capsys)


def test_interval_frames_land_exactly_on_stop_times_with_a_coupler_that_takes_them(tmp_path, scene):
    """A coupler whose run(end, on_step, stop_times) shortens steps to hit each stop time gets the
    multiples of [output] interval as stop times, and the frames fall exactly on them."""
    from couplers.sequential import SequentialCoupler

    from cosim.run import build, execute
    from cosim.scene import load_scene

    class StopTimeCoupler(SequentialCoupler):
        def run(self, end, on_step=None, stop_times=()):
            self.stop_times = list(stop_times)
            step = self.dt
            for target in sorted({*self.stop_times, end}):
                while self.time < target * (1 - 1e-12):
                    self.dt = min(step, target - self.time)
                    on_step(self, self.advance())
            return self.records

    s = load_scene(scene, ["output.interval=0.7"])
    run, coupler = build(s)
    coupler.__class__ = StopTimeCoupler
    execute(s, run, coupler, tmp_path / "stops.h5")
    # the multiples of 0.7 s up to time.end = 3 s; rel 1e-15: 0.7 * k rounds differently from the literals
    assert coupler.stop_times == pytest.approx([0.7, 1.4, 2.1, 2.8], rel=1e-15)
    times = read_run(tmp_path / "stops.h5")["time"]
    assert np.allclose(times, [0.0, 0.7, 1.4, 2.1, 2.8, 3.0], rtol=1e-14, atol=0)  # rounding of t + dt sums only


def test_the_run_file_records_each_frames_macro_step_dt_iterations_and_retries(tmp_path, scene):
    """/stats/coupling: the frame's macro step length, fixed-point iterations (1 for Lie) and retries."""
    out = tmp_path / "heat.h5"
    assert _run(scene, out) == 0
    with h5py.File(out) as f:
        n = len(f["time"])
        dt, iterations, retries = (f[f"stats/coupling/{k}"][:n] for k in ("dt", "iterations", "retries"))
    assert dt[0] == 0.0 and iterations[0] == 0 and retries[0] == 0  # the initial frame: no step
    np.testing.assert_array_equal(dt[1:], 0.5)  # the scene's coupling.dt, every step whole
    np.testing.assert_array_equal(iterations[1:], 1)  # Lie splitting: one pass per macro step
    np.testing.assert_array_equal(retries[1:], 0)
