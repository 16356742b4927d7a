"""The uniaxial tension scenario runs at a tiny size and writes its plot (STYLE: every scenario is a test)."""

import numpy as np

from scenarios import uniaxial_tension_bar


def test_tiny_tension_bar_runs_and_plots(tmp_path):
    result = uniaxial_tension_bar.run(width=3e-3, height=6e-3, radius_range=(0.4e-3, 0.6e-3), porosity=0.35,
                                      strain_rate=2.0)
    assert result["peak_stress"] > 0 and result["broken_tension"][-1] > 0
    assert np.all(np.diff(result["time"]) > 0) and len(result["strain"]) == len(result["stress"])
    uniaxial_tension_bar.plot(result, tmp_path / "curve.png")
    assert (tmp_path / "curve.png").stat().st_size > 1000
