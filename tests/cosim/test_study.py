"""``cosim study``: the grid, up-front validation, serial and dask runs, failed runs, errors and fitted orders."""

import csv
import math
import time
from pathlib import Path

import h5py
import numpy as np
import pytest

from cosim.cli import main
from cosim.scene import SceneError
from cosim.study import Plan, SceneMetrics, execute, parse_vary, plan_study, split_values
from cosim.study_report import Reference, attach_errors, finest_runs, fitted_orders, pareto_front, resolve_reference

SCENARIOS = Path(__file__).resolve().parents[2] / "scenarios"
PRESSURE = SCENARIOS / "pressure_diffusion_bar.toml"
TENSION = SCENARIOS / "uniaxial_tension_bar.toml"

#: the pressure bar shrunk to 10 macro steps (Dt/L^2 = 0.05); vpn_implicit with a Newton tolerance
#: no float reaches in 2 iterations fails on its first step (a genuine run failure, exit 1)
TINY = ["time.end=2.5e-10", "output.every=5", "hydraulics.newton_tolerance=1e-300", "hydraulics.max_newton_iterations=2"]
TINY_VARY = ["hydraulics.backend=vpn,vpn_implicit"]
#: what must match between two executions of the same run (the timings and memory need not)
DETERMINISTIC = ("run", "status", "max_error", "final_error", "diffusivity_m2_s", "substeps.hydraulics", "frames")


@pytest.fixture(scope="module")
def serial_cli(tmp_path_factory):
    out = tmp_path_factory.mktemp("serial")
    args = ["study", str(PRESSURE), "--serial", "--no-progress", "-o", str(out)]
    for item in TINY:
        args += ["--set", item]
    for item in TINY_VARY:
        args += ["--vary", item]
    code = main(args)
    with open(out / "study.csv") as f:
        return code, out, list(csv.DictReader(f))


def test_serial_study_writes_table_and_reports_the_failed_run(serial_cli):
    code, out, rows = serial_cli
    assert code == 0
    assert [r["hydraulics.backend"] for r in rows] == ["vpn", "vpn_implicit"]
    ok, failed = rows
    assert ok["status"] == "ok" and ok["reference"] == "analytic"
    # series of Carslaw & Jaeger 3.3 against the explicit VPN on 20 cells: the scene's report gives
    # 1.45 % at Dt/L^2 = 0.05 and ~2 % at 0.025; a metric on the wrong mesh or diffusivity gives > 10 %
    assert 0.0 < float(ok["error"]) < 0.03
    assert float(ok["error"]) == float(ok["max_error"])
    assert int(ok["substeps.hydraulics"]) > 10 and float(ok["time.hydraulics_s"]) > 0  # from /stats: sub-cycled
    assert float(ok["wall_time_s"]) > float(ok["time.hydraulics_s"]) and float(ok["peak_memory_MB"]) > 10
    # /stats records the written frames' macro steps only (2 of 10 here): the totals are scaled up
    assert float(ok["stats_sampled"]) == pytest.approx(0.2)
    every_step = out / "every_step.h5"
    args = ["run", str(PRESSURE), "--no-progress", "-o", str(every_step), "--set", "output.every=1", "--set", "output.postprocess=''"]
    for item in TINY[:1] + TINY[2:]:
        args += ["--set", item]
    assert main(args) == 0
    with h5py.File(every_step) as f:
        exact = int(f["stats/hydraulics/substeps"][:].sum())
    # sub-steps per macro step vary by about one as the pressures change (max_dt follows them)
    assert int(ok["substeps.hydraulics"]) == pytest.approx(exact, rel=0.15)
    assert failed["status"] == "failed" and "Newton did not converge" in failed["message"]
    assert failed["error"] == ""
    assert (out / "pareto.png").stat().st_size > 1000  # one ok run: a point on the Pareto plot


def test_dask_study_gives_the_serial_results(serial_cli):
    pytest.importorskip("distributed", reason="dask.distributed is in the test extra: pip install '.[test]'")
    _, _, serial_rows = serial_cli
    plan = plan_study(PRESSURE, TINY_VARY, TINY)
    rows = execute(plan, workers=2, progress=False)  # a LocalCluster of two processes
    for a, b in zip(rows, serial_rows):
        for key in DETERMINISTIC:
            if key in a:
                value = a[key]
                assert str(value) == b[key] or math.isclose(float(value), float(b[key]), rel_tol=0, abs_tol=0), key
    assert rows[1]["status"] == "failed" and rows[1]["message"] == serial_rows[1]["message"]


def test_bad_vary_key_or_value_exits_2_with_one_line_before_any_run(tmp_path, capsys):
    out = tmp_path / "never"
    cases = [("hydraulics.gama=1,2", "gama"), ("mesh.resolutio=16,24", "resolutio"),
             ("hydraulics.gamma=1,-1", "hydraulics.gamma = -1: allowed: a finite number (0, 1000]"), ("coupling.dt=2.5e-11,abc", "abc"),
             ("hydraulics.backend=vpn,vpm", "vpm"), ("mesh.resolution", "KEY=V1,V2")]
    for vary, named in cases:
        code = main(["study", str(PRESSURE), "--vary", vary, "--serial", "-o", str(out)])
        err = capsys.readouterr().err.strip()
        assert code == 2, vary
        assert err.count("\n") == 0 and named in err, err
        assert not out.exists()  # nothing ran, nothing was written
    assert main(["study", str(PRESSURE), "-o", str(out)]) == 2 and "--vary" in capsys.readouterr().err


def test_unreachable_scheduler_exits_2_before_any_run(tmp_path, capsys):
    out = tmp_path / "never"
    code = main(["study", str(PRESSURE), "--vary", "hydraulics.gamma=1.0", "--scheduler", "tcp://127.0.0.1:1",
                 "--connect-timeout", "1", "-o", str(out)])
    err = capsys.readouterr().err.strip()
    assert code == 2 and err.count("\n") == 0 and "tcp://127.0.0.1:1" in err and "no dask scheduler" in err
    assert not out.exists()


def test_analytic_reference_is_refused_for_a_scene_without_one(capsys):
    code = main(["study", str(TENSION), "--vary", "mechanics.safety=0.5,0.8", "--reference", "analytic", "--serial"])
    err = capsys.readouterr().err.strip()
    assert code == 2 and err.count("\n") == 0 and "no analytic solution" in err


def test_finest_needs_a_numeric_key_and_a_missing_reference_file_is_named(tmp_path):
    plan = plan_study(PRESSURE, ["hydraulics.backend=vpn,vpn_implicit"])
    with pytest.raises(SceneError, match="no varied key is numeric"):
        resolve_reference(plan, "finest")
    with pytest.raises(SceneError, match="nothing.h5"):
        resolve_reference(plan, str(tmp_path / "nothing.h5"))


def test_vary_values_split_outside_brackets():
    assert split_values("[10,1,1], [20, 1, 1],'a,b'") == ["[10,1,1]", "[20, 1, 1]", "'a,b'"]
    assert parse_vary(["mesh.structured=[10,1,1],[20,1,1]"]) == {"mesh.structured": ["[10,1,1]", "[20,1,1]"]}
    with pytest.raises(SceneError, match="given twice"):
        parse_vary(["coupling.dt=1", "coupling.dt=2"])


def _synthetic(dts, schemes, error):
    """A finished study of ``coupling.dt`` x ``thermal.scheme`` whose errors are ``error(dt, scheme)``."""
    points = [{"coupling.dt": repr(dt), "thermal.scheme": s} for s in schemes for dt in dts]
    values = [{"coupling.dt": dt, "thermal.scheme": s} for s in schemes for dt in dts]
    plan = Plan(Path("x.toml"), "x", "x", {}, ["coupling.dt", "thermal.scheme"], points, values, [{}] * len(points))
    rows = [{"run": k, "status": "ok", "error": error(v["coupling.dt"], v["thermal.scheme"]),
             "_profile": {"value": error(v["coupling.dt"], v["thermal.scheme"])}} for k, v in enumerate(values)]
    return plan, rows


def test_fitted_orders_recover_the_exponents_of_a_synthetic_table():
    """error = C dt^p with p = 1 (implicit) and 2 (crank_nicolson): np.polyfit on log-log gives p."""
    dts = [0.4, 0.2, 0.1, 0.05]
    plan, rows = _synthetic(dts, ["implicit", "crank_nicolson"], lambda dt, s: 3.0 * dt if s == "implicit" else 0.5 * dt**2)
    orders = {o["others"]: o for o in fitted_orders(plan, rows)}
    assert orders["thermal.scheme=implicit"]["order"] == pytest.approx(1.0, abs=1e-12)  # exact power law: round-off only
    assert orders["thermal.scheme=crank_nicolson"]["order"] == pytest.approx(2.0, abs=1e-12)
    assert orders["thermal.scheme=implicit"]["points"] == 4


def test_finest_reference_is_the_smallest_dt_of_each_scheme_and_is_left_out_of_the_fit():
    dts = [0.4, 0.2, 0.1]
    # a "solution" u(dt) = 1 + dt^p: against the finest run (dt = 0.1) the error is dt^p - 0.1^p
    plan, rows = _synthetic(dts, ["implicit", "crank_nicolson"], lambda dt, s: 1.0 + dt ** (1 if s == "implicit" else 2))
    metrics = SceneMetrics(None, lambda p, ref: {"diff": abs(p["value"] - ref["value"])}, None, "diff")
    attach_errors(plan, rows, Reference("finest", metrics, "diff"))
    best = finest_runs(plan, rows)
    assert sorted(best.values()) == [2, 5]  # dt = 0.1 in each scheme
    assert rows[2]["error"] == 0.0 and rows[2]["is_reference"] and rows[0]["reference"] == "run 2"
    assert rows[3]["error"] == pytest.approx(0.4**2 - 0.1**2)
    orders = fitted_orders(plan, rows)
    assert all(o["points"] == 2 for o in orders)  # the reference run (error 0) is not fitted


def test_pareto_front_keeps_only_the_undominated_runs():
    times = [1.0, 2.0, 3.0, 4.0, 2.5]
    errors = [0.5, 0.2, 0.3, 0.1, 0.2]
    assert pareto_front(times, errors).tolist() == [0, 1, 3]  # run 2 and 4 are beaten by run 1
    assert np.array_equal(pareto_front([1.0], [0.1]), [0])


def test_a_run_past_its_timeout_is_a_timeout_row():
    plan = plan_study(PRESSURE, ["hydraulics.gamma=1.0"])
    start = time.perf_counter()
    (row,) = execute(plan, serial=True, timeout=0.5, progress=False)
    assert row["status"] == "timeout" and "--timeout" in row["message"]
    assert time.perf_counter() - start < 10  # the child was killed, not waited for (the run takes longer)


def test_a_run_file_as_reference_gives_zero_error_against_itself(tmp_path):
    """--reference RUN.h5: the file's own scene is read back and summarised by the scene's metrics."""
    run = tmp_path / "reference.h5"
    args = ["run", str(PRESSURE), "--no-progress", "-o", str(run), "--set", "output.postprocess=''"]
    for item in TINY[:2]:
        args += ["--set", item]
    assert main(args) == 0
    plan = plan_study(PRESSURE, ["hydraulics.gamma=1.0"], TINY[:2])
    reference = resolve_reference(plan, str(run))
    assert reference.kind == "file" and reference.error_name == "max_difference"
    rows = [{"run": 0, "status": "ok", "_profile": reference.profile}]
    attach_errors(plan, rows, reference)
    assert rows[0]["error"] == 0.0 and rows[0]["reference"].startswith("file ")
    shifted = dict(reference.profile, pressure=reference.profile["pressure"] + 0.01 * reference.profile["step"])
    rows = [{"run": 0, "status": "ok", "_profile": shifted}]
    attach_errors(plan, rows, reference)
    assert rows[0]["error"] == pytest.approx(0.01)  # a uniform 1% shift of the step: exactly that, to round-off


def test_tension_modulus_is_the_slope_of_a_linear_pre_peak_curve():
    """scenarios.metrics.secant_modulus on a synthetic curve: linear (E = 5 GPa) to the peak at
    strain 1e-3, then softening; the fit uses only stress <= 40% of the peak, so E exactly."""
    from scenarios.metrics import secant_modulus

    strain = np.linspace(0, 2.5e-3, 51)
    stress = np.where(strain <= 1e-3, 5e9 * strain, 5e6 - 4e9 * (strain - 1e-3))
    assert secant_modulus(strain, stress) == pytest.approx(5e9, rel=1e-12)  # exact line through 0: round-off
    bent = np.where(strain <= 1e-3, 5e9 * strain * (1 - 200 * strain), stress)  # curving before the peak
    assert secant_modulus(strain, bent) < 5e9


def test_profiles_of_different_durations_are_not_compared():
    from scenarios.metrics import heat_compare

    a = {"time": 100.0, "temperature": np.zeros(3)}
    with pytest.raises(ValueError, match="ends at t = 50"):
        heat_compare(dict(a, time=50.0), a)
    assert heat_compare(dict(a, temperature=np.array([0.0, -0.5, 0.25])), a) == {"max_difference_K": 0.5}


def test_tension_metrics_read_a_real_run_file(tmp_path):
    """scenarios.metrics.tension_summarise on a two-step run of the tension bar: the run file's
    assembly fields are (frames, 1) and (frames, 3, 3); the values come out as plain numbers."""
    from cosim.scene import load_scene
    from scenarios.metrics import tension_summarise

    run = tmp_path / "tension.h5"
    assert main(["run", str(TENSION), "--no-progress", "-o", str(run), "--set", "output.postprocess=''",
                 "--set", "time.end=1e-4"]) == 0
    values, profile = tension_summarise(run, load_scene(TENSION))
    assert isinstance(values["broken_bonds"], int) and values["broken_bonds"] == 0  # 1e-4 s: far below the peak
    assert values["peak_stress_Pa"] > 0 and profile["peak_stress"] == values["peak_stress_Pa"]
