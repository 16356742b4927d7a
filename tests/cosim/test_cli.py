"""The command line: run, validate, list; bad input exits 2 and writes nothing."""

from pathlib import Path

import h5py
import numpy as np
import pytest

from cosim.cli import main

SCENARIOS = Path(__file__).resolve().parents[2] / "scenarios"


def test_list_names_the_backends(capsys):
    assert main(["list"]) == 0
    assert "mechanics.dem" in capsys.readouterr().out


def test_validate_accepts_a_scenario(capsys):
    assert main(["validate", str(SCENARIOS / "uniaxial_tension_bar.toml")]) == 0
    assert "valid" in capsys.readouterr().out


def test_bad_override_exits_2_with_one_line_and_writes_nothing(tmp_path, capsys):
    out = tmp_path / "never.h5"
    code = main(["run", str(SCENARIOS / "uniaxial_tension_bar.toml"), "--set", "mechanics.dampin=0.1", "-o", str(out)])
    err = capsys.readouterr().err.strip()
    assert code == 2
    assert err.count("\n") == 0 and "dampin" in err
    assert not out.exists()
    code = main(["run", str(SCENARIOS / "uniaxial_tension_bar.toml"), "--set", "mechanics.backend=dme", "-o", str(out)])
    assert code == 2 and "unknown backend" in capsys.readouterr().err and not out.exists()


def test_mechanics_only_run_writes_frames_and_stats(tmp_path):
    out = tmp_path / "bar.h5"
    code = main(["run", str(SCENARIOS / "uniaxial_tension_bar.toml"), "--set", "time.end=2e-4",
                 "--set", "output.postprocess=''", "-o", str(out)])
    assert code == 0
    with h5py.File(out) as f:
        assert len(f["time"]) == 5  # the initial frame and 4 macro steps
        assert f["particles/position"].shape[0] == 5
        substeps = f["stats/mechanics/substeps"][:]
        assert substeps[0] == 0 and np.all(substeps[1:] >= 1)  # the initial frame took no step
        assert "mesh" not in f  # mechanics only: no mesh is built
        assert "[mechanics]" in f.attrs["scene"]


def test_a_read_with_no_writer_exits_2_naming_the_field(tmp_path, capsys):
    """Mechanics with thermal expansion forced on reads particle.temperature; nothing writes it."""
    out = tmp_path / "never.h5"
    code = main(["run", str(SCENARIOS / "uniaxial_tension_bar.toml"), "--set", "mechanics.thermal_expansion=true",
                 "-o", str(out)])
    err = capsys.readouterr().err
    assert code == 2 and "particle.temperature" in err and "no component writes" in err
    assert not out.exists()
    code = main(["run", str(SCENARIOS / "uniaxial_tension_bar.toml"), "--set", "time.end=1.23e-4", "-o", str(out)])
    assert code == 2 and "whole number of macro steps" in capsys.readouterr().err and not out.exists()


def _one_line_error(capsys):
    err = capsys.readouterr().err
    lines = [ln for ln in err.splitlines() if ln.startswith("cosim: ") and not ln.startswith("cosim: t = ")]
    assert "Traceback" not in err
    return lines[-1] if lines else err


def test_unreadable_scene_files_exit_2_with_one_line(tmp_path, capsys):
    """A latin-1 file, binary junk, a folder, a missing file: one line each, exit 2."""
    latin = tmp_path / "latin.toml"
    latin.write_bytes((SCENARIOS / "heat_diffusion_bar.toml").read_bytes() + "# \xb0C\n".encode("latin-1"))
    junk = tmp_path / "junk.toml"
    junk.write_bytes(bytes(range(256)))
    for path, message in [(latin, "not UTF-8"), (junk, "not UTF-8"), (tmp_path, "is a folder"),
                          (tmp_path / "none.toml", "does not exist")]:
        for command in ("validate", "run"):
            assert main([command, str(path), "-o", str(tmp_path / "x.h5")]) == 2
            line = _one_line_error(capsys)
            assert message in line and len(line) <= 170  # 160 + "cosim: "
    assert not (tmp_path / "x.h5").exists()


def test_a_step_that_fails_mid_run_exits_3_and_keeps_the_frames(tmp_path, capsys, monkeypatch):
    """StepFailed in the third macro step: exit 3, one line naming the time, the frames before it kept."""
    from cosim.component import StepFailed
    from solvers.mechanics.dem.component import DemMechanics

    original, calls = DemMechanics.step, {"n": 0}
    substeps = 542  # of the uniaxial scene per macro step (the estimate's figure, checked below)

    def failing(self, dt):
        calls["n"] += 1
        if calls["n"] > 2 + 2 * substeps:  # the probe takes two sub-steps; fail in the third macro step
            raise StepFailed("mechanics: a non-finite velocity at particle 3")
        original(self, dt)

    monkeypatch.setattr(DemMechanics, "step", failing)
    out = tmp_path / "bar.h5"
    code = main(["run", str(SCENARIOS / "uniaxial_tension_bar.toml"), "--set", "time.end=2.5e-4", "-o", str(out)])
    captured = capsys.readouterr()
    err = captured.err
    assert f"(mechanics {substeps})" in captured.out  # the estimate line, on standard output
    line = [ln for ln in err.splitlines() if "run failed" in ln]
    assert code == 3 and len(line) == 1 and "at t = 0.0001 s of 0.00025 s (after 2 macro steps)" in line[0] and "non-finite velocity" in line[0]
    assert "Traceback" not in err
    kept = list(tmp_path.glob("bar*.h5"))
    assert kept, "the frames written before the failure are kept"
    with h5py.File(kept[0]) as f:
        assert len(f["time"]) == 3  # the initial frame and two good macro steps


def test_unexpected_errors_give_one_line_and_debug_gives_the_traceback(tmp_path, capsys, monkeypatch):
    import cosim.build

    def broken(scene):
        raise IndexError("index 7 is out of bounds")

    monkeypatch.setattr(cosim.build, "build_run", broken)
    scene = str(SCENARIOS / "uniaxial_tension_bar.toml")
    assert main(["validate", scene]) == 1
    line = _one_line_error(capsys)
    assert "IndexError" in line and "run with --debug for the traceback" in line
    with pytest.raises(IndexError):
        main(["validate", scene, "--debug"])


def test_version(capsys):
    from cosim import __version__

    with pytest.raises(SystemExit) as stop:
        main(["--version"])
    assert stop.value.code == 0 and capsys.readouterr().out.strip() == f"cosim {__version__}"


def test_progress_lines_when_not_on_a_terminal():
    """Not a terminal: one line at most every interval, naming simulated time, fraction, step and time left."""
    import io

    from cosim.cli import Progress

    stream = io.StringIO()
    bar = Progress(start=0.0, end=10.0, name="x", interval=3600.0, stream=stream)
    for k in range(19):
        bar.update(0.5 * (k + 1))
    assert stream.getvalue() == ""  # within the interval: silent
    bar.update(10.0)
    line = stream.getvalue().strip()
    assert line.startswith("cosim: t = 10 s of 10 s (100%), macro step 20,") and "simulated s per s" in line and "left" in line


def test_progress_follows_simulated_time_on_adaptive_steps():
    """An adaptive run's steps grow: the fraction done is the simulated time's, not the step count's."""
    import io

    from cosim.cli import Progress

    stream = io.StringIO()
    bar = Progress(start=1.0, end=17.0, name="x", interval=0.0, stream=stream)  # interval 0: a line per step
    for t in (1.0001, 1.0004, 1.0013, 5.0):  # steps of 1e-4 s growing by 3 per step, then one long step
        bar.update(t)
    lines = stream.getvalue().strip().splitlines()
    assert len(lines) == 4 and lines[-1].startswith("cosim: t = 5 s of 17 s (25%), macro step 4,")
    assert bar.where() == "at t = 5 s of 17 s (after 4 macro steps)"


def test_a_failing_report_exits_4_after_a_complete_run(tmp_path, capsys):
    out = tmp_path / "heat.h5"
    code = main(["run", str(SCENARIOS / "heat_diffusion_bar.toml"), "--set", "time.end=1.0", "--set", "mesh.resolution=8",
                 "--set", "specimen.size=[0.01, 0.01, 0.02]", "--set", "output.fields=['particle.temperature']",
                 "-o", str(out)])
    line = _one_line_error(capsys)
    assert code == 4 and "cell.temperature" in line and "output.fields" in line
    with h5py.File(out) as f:
        assert len(f["time"]) == 2
