"""The command line: run, validate, list; bad input exits 2 and writes nothing."""

from pathlib import Path

import h5py
import numpy as np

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
