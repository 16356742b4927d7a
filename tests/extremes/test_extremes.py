"""The extremes matrix, fast cases: each shipped scene, shrunk, at an extreme value either runs
stably — every written value finite and inside the bounds its own data set — or is refused with
one line (exit 2, or exit 3 for a run refused at its first step). Never a NaN, never a traceback.
The outcomes are tabled in docs/extremes.md.

Bounds: the explicit pore network and the backward-Euler finite volumes are monotone (the
discrete maximum principle; DESIGN.md, heat: "monotone at any conductivity contrast"), so a pore
pressure stays between the initial and the held pressures and a temperature between the initial
and the held temperatures, to round-off.
"""

from pathlib import Path

import numpy as np
import pytest

from cosim.cli import main
from cosim.io import read_run

SCENARIOS = Path(__file__).resolve().parents[2] / "scenarios"
#: the pressure bar for 10 macro steps (Dt/L^2 = 0.05), frames every 5
PRESSURE = ["time.end=2.5e-10", "output.every=5"]
#: the heat bar shrunk to 6 x 6 x 20 mm and 10 s, as in tests/scenarios/test_heat_diffusion_bar.py
HEAT = ["specimen.size=[0.006, 0.006, 0.02]", "time.end=10.0", "output.every=5"]
#: relative round-off allowed beyond a bound: sums over a few hundred cells in float64
ROUND_OFF = 1e-9
#: the refusal lines of this process's runs, latest last
REFUSALS: list[str] = []


def run_or_refuse(scene: str, sets: list[str], tmp_path, capsys, refusals=(2,)):
    """``cosim run`` in this process; the run file's data, or None when refused with one line
    (exit 2, bad input; with ``refusals=(2, 3)`` also a run refused at its first step, exit 3)."""
    out = tmp_path / "run.h5"
    args = ["run", str(SCENARIOS / scene), "--set", "output.postprocess=''", "--no-progress", "-o", str(out)]
    for item in sets:
        args += ["--set", item]
    code = main(args)
    err = capsys.readouterr().err.strip()
    assert code in (0, *refusals), f"neither a run nor a refusal (exit {code}): {err[-300:]}"
    if code != 0:
        lines = [line for line in err.splitlines() if not line.startswith("estimate:")]  # the cost estimate's line
        assert len(lines) == 1 and lines[0], f"a refusal must be one line: {err}"
        REFUSALS.append(lines[0])
        return None
    return read_run(out)


def assert_within(values, low, high, what):
    values = np.asarray(values, dtype=float)
    assert np.isfinite(values).all(), f"{what}: non-finite values"
    span = ROUND_OFF * max(abs(low), abs(high))
    assert values.min() >= low - span and values.max() <= high + span, (
        f"{what} in [{values.min():.9g}, {values.max():.9g}], outside [{low}, {high}]")


@pytest.mark.parametrize("liquid_fraction", [0.0, 1e-12, 1.0 - 1e-12, 1.0])
def test_pore_pressure_stays_bounded_at_extreme_liquid_fractions(liquid_fraction, tmp_path, capsys):
    data = run_or_refuse("pressure_diffusion_bar.toml", PRESSURE + [f"hydraulics.initial_liquid_fraction={liquid_fraction!r}"],
                         tmp_path, capsys)
    if data is None:
        return
    assert_within(data["fields"]["vp.pressure"], 1e5, 2e5, "vp.pressure [Pa]")
    if "vp.liquid_fraction" in data["fields"]:
        assert_within(data["fields"]["vp.liquid_fraction"], 0.0, 1.0, "vp.liquid_fraction")


def test_supercritical_gas_pores_at_70_mpa(tmp_path, capsys):
    """Air at 70-71 MPa and 293 K (far above its critical point, 3.8 MPa / 132.5 K), Peng-Robinson."""
    sets = ["time.end=1.25e-10", "output.every=5", "hydraulics.initial_liquid_fraction=0.0", "hydraulics.initial_pressure=7.0e7",
                       "hydraulics.boundary.xmin.value=7.1e7"]
    data = run_or_refuse("pressure_diffusion_bar.toml", sets, tmp_path, capsys)
    if data is not None:
        assert_within(data["fields"]["vp.pressure"], 7.0e7, 7.1e7, "vp.pressure [Pa]")


@pytest.mark.parametrize("sets, low, high", [
    # temperatures near water's freezing and boiling points (the pore water's properties are constant)
    (["thermal.initial_temperature=373.0", "thermal.boundary.zmin.value=273.2", "thermal.boundary.zmax.value=273.2"],
     273.2, 373.0),
], ids=["273-373K"])
def test_heat_bar_stays_within_its_initial_and_held_temperatures(sets, low, high, tmp_path, capsys):
    data = run_or_refuse("heat_diffusion_bar.toml", HEAT + sets, tmp_path, capsys)
    if data is not None:
        assert_within(data["fields"]["cell.temperature"], low, high, "cell.temperature [K]")


@pytest.mark.parametrize("young_modulus", [pytest.param(11.0e12, marks=pytest.mark.slow, id="E-x1e3"),  # ~30x the sub-steps
                                           pytest.param(11.0e6, id="E-x1e-3")])
def test_tension_bar_with_a_stiff_or_soft_solid(young_modulus, tmp_path, capsys):
    """Young's modulus x1e3 and x1e-3 of the default 11 GPa: the DEM step follows sqrt(m/K), so both
    run (the stiff one with ~30x the sub-steps) with finite stresses and a consistent bond count."""
    sets = ["coupling.dt=1e-5", "time.end=1e-5", f"materials.concrete.young_modulus={young_modulus!r}"]
    data = run_or_refuse("uniaxial_tension_bar.toml", sets, tmp_path, capsys)
    if data is None:
        return
    f = data["fields"]
    assert np.isfinite(f["assembly.stress"]).all() and np.isfinite(data["particles"]["position"]).all()
    broken = f["assembly.broken_bonds_tension"] + f["assembly.broken_bonds_shear"]
    assert 0 <= broken.min() and broken.max() <= f["bond.state"].shape[1]


@pytest.mark.parametrize("factor", [0.99, 1.01])
def test_explicit_heat_step_at_its_limit(factor):
    """Explicit finite volumes at 0.99x and 1.01x of max_dt (the Fourier limit): 0.99x stays within
    the initial and held temperatures; 1.01x either does too or is refused (StepFailed, state kept)."""
    from cosim.component import BuildContext, StepFailed
    from cosim.fields import FieldStore
    from cosim.materials import Material
    from cosim.mesh import SharedMesh
    from solvers.thermal import create_fvm

    mesh = SharedMesh.structured_box([[0, 0, 0], [2e-3, 2e-3, 1e-2]], (1, 1, 6))
    fields = FieldStore(mesh.entity_sizes())
    fields.set_size("particle", 1)
    comp = create_fvm({"initial_temperature": 323.16, "scheme": "explicit",
                       "boundary": {"zmin": {"kind": "temperature", "value": 293.16}}}, BuildContext(None, [Material()]))
    comp.initialize(mesh, fields)
    for _ in range(50):
        before = comp.cell_temperature().copy()
        try:
            comp.step(factor * comp.max_dt())
        except StepFailed as err:
            assert factor > 1 and str(err).count("\n") == 0
            assert np.array_equal(comp.cell_temperature(), before)  # a refused step changes nothing
            return
        assert_within(comp.cell_temperature(), 293.16, 323.16, "cell.temperature [K]")


# --- cases found failing before, re-checked ------------------------------------------------------

def test_conductivity_contrast_1e4_stays_within_its_temperatures(tmp_path, capsys):
    """Solid 6000 W/(m K) against water 0.6 (contrast 1e4) on the packing mesh: once 1.25 K below the
    held 293.16 K with backward Euler; the monotone correction (limited_correction.py) bounds it."""
    sets = HEAT + ["materials.solid.thermal_conductivity=6000.0"]
    data = run_or_refuse("heat_diffusion_bar.toml", sets, tmp_path, capsys)
    assert data is not None  # it must run: the limiter makes the case stable, not refused
    assert_within(data["fields"]["cell.temperature"], 293.16, 323.16, "cell.temperature [K]")


def test_a_1e13_pa_pressure_step_is_refused_naming_the_key(tmp_path, capsys):
    """A held pressure of 1e13 Pa (once: no refusal, 10 macro steps not done after 60 s) is refused
    by the option model, above its 1e10 Pa limit; 1e10 Pa itself runs, bounded."""
    assert run_or_refuse("pressure_diffusion_bar.toml", PRESSURE + ["hydraulics.boundary.xmin.value=1e13"],
                         tmp_path, capsys) is None
    assert REFUSALS[-1].startswith("cosim: hydraulics.boundary.xmin.value = 10000000000000.0: "), REFUSALS[-1]
    data = run_or_refuse("pressure_diffusion_bar.toml", PRESSURE + ["hydraulics.boundary.xmin.value=1e10"], tmp_path, capsys)
    assert data is not None
    assert_within(data["fields"]["vp.pressure"], 1e5, 1e10, "vp.pressure [Pa]")


def test_a_macro_step_1e8_times_the_explicit_network_limit_is_refused(tmp_path, capsys):
    """coupling.dt = 2.5e-3 s on the pressure bar: ~1e10 explicit sub-steps of 2.8e-13 s. Once it ran
    on (stopped by hand); now refused at its first step, more than coupling.max_substeps = 1e6, in one
    sentence that names the key and the implicit backend (exit 2, bad input: refused before the run)."""
    sets = ["coupling.dt=2.5e-3", "time.end=2.5e-3"]
    assert run_or_refuse("pressure_diffusion_bar.toml", sets, tmp_path, capsys, refusals=(2,)) is None
    assert "coupling.max_substeps" in REFUSALS[-1] and "vpn_implicit" in REFUSALS[-1], REFUSALS[-1]
    assert REFUSALS[-1].startswith("cosim: hydraulics.backend = 'vpn'"), REFUSALS[-1]
    assert not (tmp_path / "run.h5").exists()
