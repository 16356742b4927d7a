"""The pressure_diffusion_bar scene through ``cosim run`` (every scenario is also a test)."""

from pathlib import Path

import numpy as np

from cosim.cli import main
from cosim.scene import load_scene
from scenarios.pressure_diffusion_bar import report

SCENE = Path(__file__).resolve().parents[2] / "scenarios" / "pressure_diffusion_bar.toml"


def test_scene_matches_the_series_within_two_percent(tmp_path):
    out = tmp_path / "p.h5"
    assert main(["run", str(SCENE), "--set", "output.postprocess=''", "-o", str(out)]) == 0
    result = report(out, load_scene(SCENE))
    # issue 6: within 2% of the pressure step (Carslaw & Jaeger series); measured 1.45% at Dt/L^2 = 0.05
    assert np.all(result["max_error"] < 0.02)
    assert np.allclose(result["taus"], [0.05, 0.1, 0.2, 0.5], rtol=0.01)
    assert out.with_suffix(".png").exists()
