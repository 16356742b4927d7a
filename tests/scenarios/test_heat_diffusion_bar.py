"""The paper's §3 scenario (heat_diffusion_bar) at a tiny size: it runs, reproduces the eq. 14
targets, compares with the Fourier series (eq. 11-12) and writes its plot."""

import numpy as np
import pytest

from cosim.mesh import FLUID, SharedMesh
from scenarios.heat_diffusion_bar import (
    PAPER_EFFECTIVE,
    T_ENDS,
    T_INITIAL,
    mesh_porosity,
    paper_solid,
    run_heat_diffusion_bar,
)


def porous_bar(porosity=0.05, seed=0):
    """A 4 x 4 x 50 mm bar of 1 mm cubes (six tetrahedra each), a random ``porosity`` of them water."""
    mesh = SharedMesh.structured_box([[0, 0, 0], [0.004, 0.004, 0.05]], (4, 4, 50))
    rng = np.random.default_rng(seed)
    pore = rng.random(mesh.n_cells) < porosity
    kind, particle = mesh.cell_kind.copy(), mesh.cell_particle.copy()
    kind[pore], particle[pore] = FLUID, -1
    return SharedMesh(mesh.nodes, mesh.cells, kind, particle, mesh.box)


@pytest.fixture(scope="module")
def result(tmp_path_factory):
    png = tmp_path_factory.mktemp("heat_diffusion_bar") / "bar.png"
    return run_heat_diffusion_bar(porous_bar(), png=png)


def test_properties_reproduce_the_paper_averages(result):
    # the solid is solved from eq. 14 at the mesh's porosity, so the averages are the paper's to round-off
    for name in ("thermal_conductivity", "heat_capacity", "density"):
        assert getattr(result.effective, name) == pytest.approx(getattr(PAPER_EFFECTIVE, name), rel=1e-12)
    assert 0.03 < result.porosity < 0.07


def test_centre_line_follows_the_fourier_series(result):
    assert result.z.min() < 0.001 and result.z.max() > 0.049  # centroids of the cells on the line, end to end
    assert np.all((result.temperature > T_ENDS - 0.5) & (result.temperature < T_INITIAL + 0.5))
    # single-cell 1 mm pores at 5% scatter the cells on the line: measured 0.84 K with the scene file's backward
    # Euler (0.87 K with tr_bdf2; the paper reports 0.98 K);
    # 1.6 K still catches a 20% error in the diffusivity (which moves the profile by 2.3-2.5 K)
    assert result.max_deviation < 1.6, result.max_deviation
    assert result.png.exists() and result.png.stat().st_size > 10_000


def test_an_impossible_porosity_is_refused():
    with pytest.raises(ValueError, match="porosity < 0.2224"):
        paper_solid(0.3)


def test_mesh_porosity_is_the_fluid_volume_fraction():
    mesh = porous_bar()
    assert mesh_porosity(mesh) == pytest.approx(mesh.volumes[mesh.cell_kind == FLUID].sum() / mesh.volumes.sum())


def test_the_scene_runs_through_the_command_line_at_a_small_size(tmp_path, capsys):
    """Every scenario is also a test: the TOML scene, shrunk (6 x 6 x 20 mm bar, 10 s), through
    ``cosim run`` with its report: HDF5, XDMF, PNG, and both deviations printed."""
    from pathlib import Path

    from cosim.cli import main

    scene = Path(__file__).resolve().parents[2] / "scenarios" / "heat_diffusion_bar.toml"
    out = tmp_path / "bar.h5"
    code = main(["run", str(scene), "--set", "specimen.size=[0.006, 0.006, 0.02]", "--set", "time.end=10.0",
                 "--set", "output.every=5", "-o", str(out)])
    assert code == 0
    printed = capsys.readouterr().out
    assert "largest deviation from the Fourier series" in printed
    assert out.exists() and out.with_suffix(".xdmf").exists() and out.with_suffix(".png").stat().st_size > 10_000


@pytest.mark.parametrize("backend", ["fvm", "fem"])
def test_effective_conductivity_of_layers_is_the_wiener_bound(backend):
    """The steady-state conductivity of the discrete operator: layers across the flow give the
    harmonic mean (lower Wiener bound), layers along it the arithmetic mean of eq. 14 (upper)."""
    from scenarios.heat_diffusion_bar import effective_conductivity

    mesh = SharedMesh.structured_box([[0, 0, 0], [0.004, 0.004, 0.01]], (4, 4, 10))
    series = np.where(mesh.centroids[:, 2] < 0.005, 1.0, 4.0)  # two slabs in series along z
    parallel = np.where(mesh.centroids[:, 0] < 0.002, 1.0, 4.0)  # two slabs side by side
    # measured 1.599995 (fvm: the correction's least-squares gradient across the jump) and 1.6 to
    # 1e-13 (fem); 1e-5 relative covers the former
    assert effective_conductivity(mesh, series, backend) == pytest.approx(1.0 / (0.5 / 1.0 + 0.5 / 4.0), rel=1e-5)
    assert effective_conductivity(mesh, parallel, backend) == pytest.approx(2.5, rel=1e-12)  # exact: linear field
    assert effective_conductivity(mesh, np.full(mesh.n_cells, 3.0), backend) == pytest.approx(3.0, rel=1e-12)


def test_the_report_gives_the_mesh_own_diffusivity(result):
    own = result.own
    # Wiener bounds: harmonic <= lambda_mesh <= arithmetic (eq. 14) for any arrangement of the phases
    assert own.harmonic <= own.conductivity <= own.arithmetic
    assert own.arithmetic == pytest.approx(PAPER_EFFECTIVE.thermal_conductivity, rel=1e-12)
    # the series with the mesh's own diffusivity fits the mesoscale bar better than eq. 13-14's
    assert result.max_deviation_own < result.max_deviation, (result.max_deviation_own, result.max_deviation)


def test_the_python_entry_point_runs_the_scene_file_as_written():
    """run_heat_diffusion_bar builds its run from scenarios/heat_diffusion_bar.toml: the time scheme
    is the file's (backward Euler, chosen there because Crank-Nicolson rings), not a default of its
    own, and only the mesh-dependent entries differ (box, solid, step count)."""
    from cosim.scene import load_scene
    from scenarios.heat_diffusion_bar import bar_scene
    from scenarios.runner import SCENARIOS

    file_scene = load_scene(SCENARIOS / "heat_diffusion_bar.toml")
    mesh = porous_bar()
    scene = bar_scene(mesh, dt=3.0, duration=10.0)
    assert scene.thermal.options()["scheme"] == file_scene.thermal.options()["scheme"] == "implicit"
    assert scene.thermal.options()["boundary"] == file_scene.thermal.options()["boundary"]
    assert scene.specimen.size == pytest.approx([0.004, 0.004, 0.05], rel=1e-15)  # the mesh's box [m]
    assert scene.coupling.dt == pytest.approx(2.5) and scene.time.end == 10.0  # 4 whole steps of at most 3 s
    assert bar_scene(mesh, scheme="tr_bdf2").thermal.options()["scheme"] == "tr_bdf2"
