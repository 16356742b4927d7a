"""CoolProp's tabular densities against HEOS: BENCHMARKS' "CoolProp density(P, T); error vs HEOS".

Expected values: the maxima and medians of the relative error that ``python
benchmarks/bench_fluids.py`` prints, on the same 20,000 states (the bench's random generator,
seed 2024, replayed through the draws that come before its CoolProp rows), against CoolProp's own
HEOS (IAPWS-95 for water, Lemmon et al. 2000 for air). The tables are built once per test run (in
the run's temporary folder, tests/conftest.py): about 10 s per fluid on a quiet core, the cost of
this module.
"""

import numpy as np
import pytest

from solvers.fluids import fluid_model

#: BENCHMARKS: (max |rel err|, median |rel err|) per fluid and table, as printed (two digits)
PRINTED = {("water", "bicubic"): (1.8e-2, 8.3e-8), ("water", "ttse"): (3.0e-5, 4.1e-7),
           ("air", "bicubic"): (6.0e-6, 1.7e-7), ("air", "ttse"): (1.8e-4, 1.7e-6)}


def bench_states():
    """(P [Pa], T water [K], T air [K]) of bench_fluids.py's CoolProp rows: its generator after
    the Peng-Robinson and split benchmarks' draws at their default --points 1e6."""
    rng = np.random.default_rng(2024)
    n = 1_000_000
    for _ in range(2):  # liquid_states of bench_peng_robinson, then of bench_split
        rng.uniform(5.0, np.log10(7e7), n)
        rng.uniform(273.16, 373.15, n)
    rng.uniform(0.0, 1.0, n)  # bench_split's liquid fractions and volumes
    rng.uniform(-12, -1, n // 10)
    rng.uniform(-12, -1, n // 10)
    rng.uniform(-15, -9, n)
    m = 20_000  # --coolprop-points
    pressure = 10.0 ** rng.uniform(5.0, np.log10(7e7), m)
    return pressure, rng.uniform(273.16, 373.15, m), rng.uniform(250.0, 400.0, m)


@pytest.fixture(scope="module")
def errors():
    """|rel err| (20000,) of each table against HEOS, per (fluid, table)."""
    pressure, t_water, t_air = bench_states()
    out = {}
    for fluid, temperature in (("water", t_water), ("air", t_air)):
        heos = fluid_model("coolprop", fluid).density(pressure, temperature)
        for table in ("bicubic", "ttse"):
            out[fluid, table] = np.abs(fluid_model("coolprop", fluid, tabular=table).density(pressure, temperature)
                                       / heos - 1.0)
    return out


def half_last_digit(printed: float) -> float:
    """Half a unit of the second significant digit of a figure printed as ``%.1e``."""
    return 0.05 * 10.0 ** np.floor(np.log10(printed))


@pytest.mark.parametrize("fluid, table", sorted(PRINTED))
def test_table_errors_are_the_benchmarks_figures(errors, fluid, table):
    largest, median = PRINTED[fluid, table]
    error = errors[fluid, table]
    assert not np.isnan(error).any()  # every state within the tables' range (the bench's nanmax hides none)
    # as printed, to +-0.5 of the second digit; MEASURED gives this CoolProp's values
    assert error.max() == pytest.approx(largest, abs=half_last_digit(largest))
    assert np.median(error) == pytest.approx(median, abs=half_last_digit(median))
