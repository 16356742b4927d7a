"""Test configuration: a fresh compiled-code cache per run, no writes outside temporary folders,
and shared fixtures (small specimens and meshes built once per session).

numba's ``cache=True`` keys a cached function on its own source file only: a kernel that calls a
function of another module keeps the old machine code after that module is edited. Every test run
therefore compiles into its own new ``NUMBA_CACHE_DIR``, set here before anything imports numba
(pytest loads this file before collecting any test module). CoolProp's tabular backends write their
tables to ``~/.CoolProp`` and matplotlib its font cache to ``~/.cache``; both are redirected to the
run's temporary folder too.
"""

import os
import shutil
import tempfile
import time

#: when this run started (every file in its cache folder must be younger: tests/infrastructure)
RUN_STARTED = time.time()
#: this run's own folder for every cache a test run writes (removed at exit)
RUN_TEMP_DIR = tempfile.mkdtemp(prefix="thmcosim-tests-")
NUMBA_CACHE_DIR = os.path.join(RUN_TEMP_DIR, "numba")
os.environ["NUMBA_CACHE_DIR"] = NUMBA_CACHE_DIR  # before numba is imported (checked just below)
os.environ["MPLCONFIGDIR"] = os.path.join(RUN_TEMP_DIR, "matplotlib")

import numba  # noqa: E402  (after the environment above, on purpose)

if numba.config.CACHE_DIR != NUMBA_CACHE_DIR:  # numba was imported earlier, by a plugin: re-read the env
    numba.config.reload_config()

import pytest  # noqa: E402

from cosim.mesh import build_mesh  # noqa: E402
from cosim.specimen import random_packing  # noqa: E402


def _redirect_coolprop_tables() -> None:
    try:
        import CoolProp.CoolProp as CP
    except ImportError:  # CoolProp is a dependency; without it the tests needing it fail on their own
        return
    tables = os.path.join(RUN_TEMP_DIR, "coolprop")
    os.makedirs(tables, exist_ok=True)
    CP.set_config_string(CP.ALTERNATIVE_TABLES_DIRECTORY, tables)


_redirect_coolprop_tables()


def pytest_unconfigure(config):
    shutil.rmtree(RUN_TEMP_DIR, ignore_errors=True)


@pytest.fixture(scope="session")
def run_temp_dir():
    """The run's own temporary folder (holds the numba, CoolProp and matplotlib caches)."""
    return RUN_TEMP_DIR


@pytest.fixture(scope="session")
def run_started():
    """The time [s since the epoch] this run's conftest was loaded, before its temporary folder was made."""
    return RUN_STARTED


@pytest.fixture(scope="session")
def small_specimen():
    """About 180 spheres, radii 1-1.5 mm, in a 10 x 10 x 20 mm box, porosity 0.3 (concrete-like overlap)."""
    return random_packing([0.01, 0.01, 0.02], (0.001, 0.0015), porosity=0.3, overlap=0.4, seed=1)


@pytest.fixture(scope="session")
def small_mesh(small_specimen):
    return build_mesh(small_specimen)
