"""The test run compiles into a numba cache of its own and writes its caches into its own temporary folder.

numba's ``cache=True`` does not notice an edit in a module that a cached kernel calls into, so a
cache kept between runs can run stale machine code (tests/conftest.py explains the set-up).
"""

import importlib
import os
import tempfile

import numba
import numpy as np
from numba.core.registry import CPUDispatcher

#: modules holding the project's cached kernels (a module that has moved is skipped, not an error)
KERNEL_MODULES = ["solvers.fluids.cubic_roots", "solvers.mechanics.dem.kernels", "solvers.mechanics.dem.contact_law",
                  "solvers.hydraulics.vpn.network", "cosim.mesh.geometry"]


def _cached_dispatchers():
    found = []
    for name in KERNEL_MODULES:
        try:
            module = importlib.import_module(name)
        except ImportError:
            continue
        found += [f for f in vars(module).values() if isinstance(f, CPUDispatcher) and f._cache is not None]
    return found


def test_numba_cache_is_this_runs_own_temporary_folder(run_temp_dir):
    cache = numba.config.CACHE_DIR
    assert cache == os.environ["NUMBA_CACHE_DIR"]
    assert os.path.commonpath([cache, run_temp_dir]) == run_temp_dir
    assert os.path.commonpath([run_temp_dir, tempfile.gettempdir()]) == tempfile.gettempdir()
    assert os.path.basename(run_temp_dir).startswith("thmcosim-tests-")
    # made by this process's conftest: no other run can have left machine code in it
    assert os.stat(run_temp_dir).st_uid == os.getuid()


def test_every_cached_kernel_compiles_into_the_runs_cache_and_never_loads_an_older_one(run_temp_dir, run_started):
    from solvers.fluids import fluid_model

    fluid_model("peng_robinson", "water").density(np.array([1e6]), np.array([300.0]))  # compiles (or loads) a kernel
    kernels = _cached_dispatchers()
    assert len(kernels) >= 5, [k.__name__ for k in kernels]
    for kernel in kernels:
        assert kernel.stats.cache_path.startswith(numba.config.CACHE_DIR), (kernel.__name__, kernel.stats.cache_path)
    # the density kernel went through the cache: compiled here (a miss) or read back (a hit) from what a scene
    # this run started in a subprocess compiled into the same folder (the environment passes it down)
    assert any(sum(k.stats.cache_misses.values()) + sum(k.stats.cache_hits.values()) > 0 for k in kernels)
    written = [os.path.join(root, f) for root, _, files in os.walk(numba.config.CACHE_DIR) for f in files
               if f.endswith((".nbi", ".nbc"))]
    assert written, "compiled kernels left no index in the run's cache folder"
    # a hit is machine code read from disk: every file it can come from was written by this run, none earlier
    # (1 s: the coarsest file-time resolution of the file systems the suite runs on)
    stale = [f for f in written if os.path.getmtime(f) < run_started - 1.0]
    assert not stale, stale[:3]


def test_coolprop_tables_go_to_the_runs_folder(run_temp_dir):
    import CoolProp.CoolProp as CP

    tables = CP.get_config_string(CP.ALTERNATIVE_TABLES_DIRECTORY)
    assert os.path.commonpath([tables, run_temp_dir]) == run_temp_dir
