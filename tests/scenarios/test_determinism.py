"""Two runs of the same scene give the same results bit for bit, in whatever process they run.

A user expects ``cosim run X.toml`` twice to write the same HDF5 file (wall times aside). What could
make two processes differ: Python's salted ``hash()`` of strings (the set and dict orders that
follow from it; ``PYTHONHASHSEED`` differs per process), memory read before it is written, and
compiled code that is not the same in both. The last one was real: the DEM kernels were compiled
with ``fastmath=True``, and numba's machine code for them differed between a process that compiled
them (a fresh ``NUMBA_CACHE_DIR``) and one that loaded them from the cache; after the §4 scene's
first macro step 60 of its 608 sphere positions differed (by 7e-25 m) and nearly all velocities (by
1e-18 m/s), 1e-8 m by 0.8 s, where the remesh policy then halved a step in one run and not in the
other (a different step sequence and crack from there). The kernels are now compiled with IEEE
arithmetic (solvers/mechanics/dem/kernels.py).

So each test runs twice in two subprocesses with different hash seeds, the first with an empty
numba cache (it compiles and writes the cache), the second with that cache (it loads the compiled
code), and compares every result with ``np.array_equal`` (NaN equal to NaN: the padding of frames
on a smaller mesh). The expected value is the first run itself: no tolerance, identical or not.
"""

import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[2]
SCENE = ROOT / "scenarios" / "thermal_contraction_bar.toml"
# the shrunk bar of tests/scenarios/test_thermal_contraction_bar.py, 6 macro steps (0.1 ms growing by 1.5 to 2 ms):
# the heat-flux ends, the quasi-static DEM in thermal sub-increments, the two-phase pore network
SHRUNK = ["specimen.size=[0.008, 0.008, 0.016]", "mesh.resolution=8", "coupling.dt_max=0.02", "time.end=2e-3",
          "output.postprocess=''"]

# a bonded packing pulled at its top face, 400 dynamic DEM steps: the kernels whose compiled and cached
# machine code differed (the whole DEM in ~2 s once compiled, ~15 s of CPU with its compilation)
DEM_SCRIPT = """
import sys, numpy as np
from cosim.fields import FieldStore
from cosim.specimen import random_packing
from solvers.mechanics.dem import DemMechanics
spec = random_packing([0.006] * 3, (0.5e-3, 0.8e-3), porosity=0.3, overlap=0.4, seed=1)
dem = DemMechanics(spec, options={"boundaries": [{"region": "zmin", "kind": "fixed"},
                                                 {"region": "zmax", "kind": "velocity", "velocity": [0.0, 0.0, 0.01]}]})
dem.initialize(None, FieldStore())
dt = dem.max_dt()
for _ in range(400):
    dem.step(dt)
np.savez(sys.argv[1], x=dem._x, v=dem._v, w=dem._w, q=dem._q, fn=dem._fn, shear=dem._shear, state=dem._state)
"""


def _env(cache: Path, hash_seed: int) -> dict:
    env = dict(os.environ, PYTHONHASHSEED=str(hash_seed), NUMBA_CACHE_DIR=str(cache), OPENBLAS_NUM_THREADS="1")
    env["PYTHONPATH"] = os.pathsep.join([str(ROOT), *filter(None, [os.environ.get("PYTHONPATH")])])
    return env


def _run(args, cache: Path, hash_seed: int) -> None:
    proc = subprocess.run([sys.executable, *args], cwd=ROOT, env=_env(cache, hash_seed), capture_output=True, text=True)
    assert proc.returncode == 0, proc.stderr[-2000:]


def _compiled(cache: Path) -> list[str]:
    """The index files numba wrote into ``cache`` (what the second run loads instead of compiling)."""
    return sorted(p.name for p in cache.rglob("*.nbi"))


def _differences(a: dict, b: dict) -> list[str]:
    bad = sorted(set(a) ^ set(b))
    for name in sorted(set(a) & set(b)):
        x, y = np.asarray(a[name]), np.asarray(b[name])
        if x.shape != y.shape or not np.array_equal(x, y, equal_nan=x.dtype.kind in "fc"):
            bad.append(name)
    return bad


def _datasets(path: Path) -> dict:
    """Every dataset of a run file but the wall times (which differ from run to run by nature)."""
    import h5py

    out = {}
    with h5py.File(path, "r") as f:
        f.visititems(lambda name, obj: out.__setitem__(name, obj[()])
                     if isinstance(obj, h5py.Dataset) and not name.endswith("wall_time") else None)
    return out


def test_dem_compiled_and_cached_kernels_step_alike(tmp_path):
    cache = tmp_path / "numba"
    _run(["-c", DEM_SCRIPT, str(tmp_path / "compiled.npz")], cache, 0)
    assert any("advance" in name for name in _compiled(cache)), _compiled(cache)  # the second run loads them
    _run(["-c", DEM_SCRIPT, str(tmp_path / "cached.npz")], cache, 1)
    a, b = np.load(tmp_path / "compiled.npz"), np.load(tmp_path / "cached.npz")
    assert np.any(a["v"] != 0.0) and np.any(a["fn"] != 0.0)  # the packing moved and its bonds carry load
    assert _differences(dict(a), dict(b)) == []


def _coupled_twice(tmp_path, cache: Path) -> tuple[dict, dict]:
    sets = [arg for s in SHRUNK for arg in ("--set", s)]
    for seed in (0, 1):
        _run(["-m", "cosim.cli", "run", str(SCENE), *sets, "-o", str(tmp_path / f"run{seed}.h5"), "--no-progress"],
             cache, seed)
        assert _compiled(cache)  # the second run loads the compiled code from the cache
    a, b = _datasets(tmp_path / "run0.h5"), _datasets(tmp_path / "run1.h5")
    assert len(a["time"]) == 7 and a["time"][-1] == pytest.approx(2e-3)  # 6 macro steps were taken and written
    moved = a["fields/particle.position"][-1] - a["fields/particle.position"][0]
    assert np.any(moved != 0.0)  # the spheres moved (the DEM stepped)
    return a, b


def test_coupled_run_is_bit_identical_in_two_processes(tmp_path):
    # the test run's own numba cache (tests/conftest.py), as a user's repeated runs share theirs: ~5 s of CPU
    # per run once compiled; the compiled-against-cached split is the DEM test above and the slow test below
    a, b = _coupled_twice(tmp_path, Path(os.environ["NUMBA_CACHE_DIR"]))
    assert _differences(a, b) == []


@pytest.mark.slow
def test_coupled_run_compiled_and_cached_alike(tmp_path):
    # the first run compiles every kernel (~45 s of CPU), the second loads them all
    cache = tmp_path / "numba"
    a, b = _coupled_twice(tmp_path, cache)
    assert _differences(a, b) == []
