"""Checkpoint and restart: N steps, SIGKILL, restart, N more steps equal 2N uninterrupted steps bit for bit.

The killed run is a subprocess (tests/cosim/restart_kill.py) that kills itself with SIGKILL right
after the checkpoint of step N is on disk; the restart is `cosim run SCENE --restart <partial file>`.
Compared bit for bit: every frame's fields and particles, the frame times, the mesh and the
checkpoint written at step 2N by both runs (clock, fields, mesh and every component's state).
"""

import os
import subprocess
import sys
from pathlib import Path

import h5py
import numpy as np
import pytest

from cosim.cli import main
from cosim.io import read_run, read_tree
from cosim.testing import states_equal

HERE = Path(__file__).resolve().parent
SCENARIOS = HERE.parents[1] / "scenarios"

THERMAL = """
[specimen]
size = [0.01, 0.01, 0.04]
[mesh]
structured = [2, 2, 6]
[thermal]
backend = "{backend}"
scheme = "implicit"
initial_temperature = 323.16
advection = false
fluid = {{ density = 1000.0, thermal_conductivity = 0.6, heat_capacity = 4180.0, liquid_fraction = 1.0 }}
[thermal.boundary]
zmin = {{ kind = "temperature", value = 293.16 }}
[coupling]
dt = 0.5
[time]
end = {end}
[output]
every = 3
checkpoint_every = {n}
"""


#: the compiled-kernel cache of the restart tests' processes: their own, written by the warm-up run
#: (not shared with the test process, whose in-process compilations would mix into it)
#: (beside the test run's own cache, in the run's temporary folder that tests/conftest.py removes)
#: and every process imports this checkout's modules (numba keys its cache on the source file's path: a
#: script run beside an installed copy of the package would otherwise compile that copy afresh)
_ENV = dict(os.environ, NUMBA_CACHE_DIR=os.path.join(os.path.dirname(os.environ["NUMBA_CACHE_DIR"]), "restart-numba"),
            PYTHONPATH=os.pathsep.join([str(HERE.parents[1]), *filter(None, [os.environ.get("PYTHONPATH")])]))


def _kill_after(scene, out, n, overrides=()):
    proc = subprocess.run([sys.executable, str(HERE / "restart_kill.py"), str(scene), str(out), str(n), *overrides],
                          capture_output=True, text=True, timeout=600, env=_ENV)
    assert proc.returncode == -9, proc.stderr[-2000:]  # killed by SIGKILL, as asked


def _compare(ref, got):
    a, b = read_run(ref), read_run(got)
    assert np.array_equal(a["time"], b["time"]) and np.array_equal(a["frame_epoch"], b["frame_epoch"])
    for group in ("fields", "particles"):
        assert sorted(a[group]) == sorted(b[group])
        for name in a[group]:
            assert np.array_equal(a[group][name], b[group][name], equal_nan=True), f"{group}/{name} differs"
    assert sorted(a["mesh"]) == sorted(b["mesh"])
    for e in a["mesh"]:
        for k in a["mesh"][e]:
            assert np.array_equal(a["mesh"][e][k], b["mesh"][e][k]), f"mesh {e} {k} differs"
    with h5py.File(ref) as f, h5py.File(got) as g:
        assert f["checkpoint"].attrs["frames"] == g["checkpoint"].attrs["frames"] == len(a["time"])
        ta, tb = read_tree(f["checkpoint"]), read_tree(g["checkpoint"])
        for t in (ta, tb):  # wall times are measured, not computed: the one part that may differ
            t["records"]["columns"].pop("wall")
        diff = states_equal(ta, tb, "checkpoint")
        assert diff is None, diff
        if "mesh/0/node_positions" in f:
            assert np.array_equal(f["mesh/0/node_positions"][()], g["mesh/0/node_positions"][()])


def _cli(*args):
    """``cosim`` in a process of its own (as a user's restart is)."""
    proc = subprocess.run([sys.executable, "-m", "cosim.cli", *args], capture_output=True, text=True, timeout=600,
                          env=_ENV)
    return proc.returncode


def _restart_equals_uninterrupted(tmp_path, scene, n, overrides=()):
    # Every run is a process of its own that loads the numba kernels from the run's cache, written by
    # a warm-up run first: numba's cached machine code can differ in the last bits from code compiled
    # in the process (measured: 6e-12 relative in the DEM's stress after one macro step), so
    # bit-identity holds between runs of the same compiled kernels, as a user's run and restart are.
    sets = [x for o in overrides for x in ("--set", o)]
    assert _cli("run", str(scene), "--no-progress", "-o", str(tmp_path / "warm_up.h5"), *sets) == 0
    ref = tmp_path / "ref.h5"
    assert _cli("run", str(scene), "--no-progress", "-o", str(ref), *sets) == 0
    out = tmp_path / "run.h5"
    _kill_after(scene, out, n, overrides)
    partial = tmp_path / "run.partial.h5"
    assert partial.exists() and not out.exists()  # the killed run left its partial file only
    with h5py.File(partial) as f:
        assert f["checkpoint"].attrs["frames"] <= len(f["time"])
    assert _cli("run", str(scene), "--no-progress", "--restart", str(partial), "-o", str(out), *sets) == 0
    assert not partial.exists()  # renamed onto the target
    _compare(ref, out)
    return ref, out


@pytest.mark.parametrize("backend", ["fvm", "fem"])
def test_thermal_restart_after_sigkill_is_bit_identical(tmp_path, backend):
    n = 4
    scene = tmp_path / "heat.toml"
    scene.write_text(THERMAL.format(backend=backend, end=2 * n * 0.5, n=n))
    ref, out = _restart_equals_uninterrupted(tmp_path, scene, n)
    with h5py.File(out) as f:
        assert list(f["time"][:]) == [0.0, 1.5, 3.0, 4.0]  # steps 0, 3, 6 (every = 3) and the last, 8
        assert f["checkpoint"].attrs["time"] == 4.0


def test_restart_of_a_finished_run_continues_it(tmp_path, capsys):
    """A finished run restarted with a later time.end carries on from its last checkpoint (a frame
    at every step, so that the first run's last frame is also one of the longer run's)."""
    n = 4
    scene = tmp_path / "heat.toml"
    scene.write_text(THERMAL.format(backend="fvm", end=2 * n * 0.5, n=n).replace("every = 3", "every = 1"))
    ref = tmp_path / "ref.h5"
    assert main(["run", str(scene), "--no-progress", "-o", str(ref), "--set", "time.end=4.0"]) == 0
    short = tmp_path / "short.h5"
    assert main(["run", str(scene), "--no-progress", "-o", str(short), "--set", "time.end=2.0"]) == 0
    assert main(["run", str(scene), "--no-progress", "--restart", str(short), "-o", str(short),
                 "--set", "time.end=4.0"]) == 0
    _compare(ref, short)


def test_restart_without_a_checkpoint_is_one_line(tmp_path, capsys):
    scene = tmp_path / "heat.toml"
    scene.write_text(THERMAL.format(backend="fvm", end=1.0, n=4).replace("checkpoint_every = 4", ""))
    out = tmp_path / "a.h5"
    assert main(["run", str(scene), "--no-progress", "-o", str(out)]) == 0
    capsys.readouterr()
    assert main(["run", str(scene), "--restart", str(out), "-o", str(tmp_path / "b.h5")]) == 2
    err = capsys.readouterr().err.strip()
    assert err.count("\n") == 0 and "no checkpoint" in err and "checkpoint_every" in err
    assert not (tmp_path / "b.h5").exists()
    assert main(["run", str(scene), "--restart", str(tmp_path / "missing.h5"), "-o", str(tmp_path / "b.h5")]) == 2
    assert "no such file" in capsys.readouterr().err


COUPLED = """
# thermal + hydraulics + mechanics on a tiny packing (dt small enough for the implicit pore network)
[specimen]
size = [0.004, 0.004, 0.008]
radius_range = [0.0008, 0.0011]
porosity = 0.35
overlap = 0.5
cut = true
seed = 3
[mesh]
resolution = 10
[mechanics]
backend = "dem"
mode = "dynamic"
damping = 0.08
thermal_expansion = false
[hydraulics]
backend = "vpn_implicit"
liquid = { backend = "linear", fluid = "water" }
initial_pressure = 1.0e5
boundary = { zmin = { kind = "pressure", value = 1.0e5 } }
[thermal]
backend = "fvm"
scheme = "implicit"
initial_temperature = 303.15
advection = false
fluid = { density = 1000.0, thermal_conductivity = 0.6, heat_capacity = 4180.0, liquid_fraction = 1.0 }
[thermal.boundary]
zmin = { kind = "temperature", value = 293.15 }
[coupling]
dt = 2e-7
[time]
end = 8e-7
[output]
checkpoint_every = 2
"""

# (scene file or text, overrides): each backend alone, then coupled; N = 2 steps, then 2 more
CASES = {
    "mechanics.dem": (SCENARIOS / "uniaxial_tension_bar.toml", ["time.end=2e-4", "output.checkpoint_every=2"]),
    "hydraulics.vpn": (SCENARIOS / "pressure_diffusion_bar.toml",
                       ["time.end=1e-10", "output.every=1", "output.checkpoint_every=2"]),
    "hydraulics.vpn_implicit": (SCENARIOS / "pressure_diffusion_bar.toml",
                                ["hydraulics.backend=vpn_implicit", "time.end=1e-10", "output.every=1",
                                 "output.checkpoint_every=2"]),
    "coupled": (COUPLED, []),
    "coupled thermal+mechanics": (COUPLED.split("[hydraulics]")[0] + "[thermal]" + COUPLED.split("[thermal]", 1)[1], []),
}


@pytest.mark.parametrize("case", list(CASES))
def test_restart_after_sigkill_is_bit_identical_for_each_backend_and_coupled(tmp_path, case):
    # every backend's state is data (tests/contract); a state that is not is refused in one line by
    # test_a_state_that_is_not_data_stops_the_run_in_one_line_naming_component_and_key
    scene, overrides = CASES[case]
    if isinstance(scene, str):
        path = tmp_path / "coupled.toml"
        path.write_text(scene)
        scene = path
    _restart_equals_uninterrupted(tmp_path, scene, 2, list(overrides) + ["output.postprocess=''"])


def test_restart_with_another_scene_is_refused_in_one_line(tmp_path, capsys):
    scene = tmp_path / "heat.toml"
    scene.write_text(THERMAL.format(backend="fvm", end=2.0, n=4))
    out = tmp_path / "a.h5"
    assert main(["run", str(scene), "--no-progress", "-o", str(out)]) == 0
    capsys.readouterr()
    for override, what in (("mesh.structured=[2,2,5]", "is not this scene's"),):
        code = main(["run", str(scene), "--no-progress", "--restart", str(out), "-o", str(tmp_path / "b.h5"),
                     "--set", override, "--set", "time.end=4.0"])
        err = capsys.readouterr().err.strip()
        assert code == 2 and err.count("\n") == 0 and what in err, err
        assert not (tmp_path / "b.h5").exists()
    code = main(["run", str(scene), "--no-progress", "--restart", str(out), "-o", str(tmp_path / "b.h5")])
    err = capsys.readouterr().err.strip()  # time.end = 2.0 is where its checkpoint already is
    assert code == 2 and err.count("\n") == 0 and "later end" in err, err


def test_a_state_that_is_not_data_stops_the_run_in_one_line_naming_component_and_key(tmp_path, capsys, monkeypatch):
    from solvers.thermal.component_base import ThermalComponentBase as Base

    original = Base.save_state
    monkeypatch.setattr(Base, "save_state", lambda self: {**original(self), "solver": object()})
    scene = tmp_path / "heat.toml"
    scene.write_text(THERMAL.format(backend="fvm", end=2.0, n=2))
    out = tmp_path / "a.h5"
    assert main(["run", str(scene), "--no-progress", "-o", str(out)]) == 3
    err = capsys.readouterr().err.strip()
    assert err.count("\n") == 0 and "['components']['thermal']['solver']" in err and "not data" in err, err
    assert not out.exists() and (tmp_path / "a.partial.h5").exists()
