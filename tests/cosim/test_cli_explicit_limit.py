"""An explicit step that the coupling cannot sub-cycle within ``coupling.max_substeps`` is bad input:
``validate`` and ``run`` refuse it before any file is written, with one line naming the key
(``thermal.scheme``), the sub-steps needed and the limit (issue 12: exit 2)."""

import re
from pathlib import Path

from cosim.cli import main

HEAT_BAR = Path(__file__).resolve().parents[2] / "scenarios" / "heat_diffusion_bar.toml"
# the heat bar shrunk: its explicit Fourier limit (dx^2 / (6 alpha) on the smallest cells) still needs
# thousands of sub-steps per 1 s macro step
SMALL = ["specimen.size=[0.006, 0.006, 0.012]", "mesh.resolution=8", "time.end=2", "thermal.scheme=explicit"]


def _args(*extra):
    return [arg for kv in (*SMALL, *extra) for arg in ("--set", kv)]


def _error_line(capsys) -> str:
    err = capsys.readouterr().err
    assert "Traceback" not in err
    lines = [ln for ln in err.splitlines() if ln.strip()]
    assert len(lines) == 1, err
    return lines[0]


def test_validate_and_run_refuse_an_explicit_step_over_max_substeps(tmp_path, capsys):
    code = main(["validate", str(HEAT_BAR), *_args("coupling.max_substeps=100"), "--no-probe"])
    line = _error_line(capsys)
    assert code == 2, line
    m = re.search(r"thermal\.scheme = 'explicit': ([\d,]+) sub-steps per macro step of 1 s, over "
                  r"coupling\.max_substeps = 100;", line)
    assert m, line
    need = int(m.group(1).replace(",", ""))
    assert need > 100
    out = tmp_path / "never.h5"
    code = main(["run", str(HEAT_BAR), *_args("coupling.max_substeps=100"), "-o", str(out), "--no-progress"])
    assert code == 2 and "thermal.scheme = 'explicit'" in _error_line(capsys)
    assert not out.exists() and not list(tmp_path.iterdir())  # refused before any file was written
    # the limit is the coupler's: a max_substeps at the sub-steps needed is valid (same count in the estimate)
    assert main(["validate", str(HEAT_BAR), *_args(f"coupling.max_substeps={need}"), "--no-probe"]) == 0
    assert f"thermal {need:,}" in capsys.readouterr().out
