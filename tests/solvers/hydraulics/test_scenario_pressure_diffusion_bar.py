"""The pressure diffusion scenario runs at a tiny size, matches its series and writes its plot."""

import numpy as np
import pytest

from scenarios import pressure_diffusion_bar


@pytest.mark.parametrize("backend", ["vpn", "vpn_implicit"])
def test_tiny_pressure_diffusion_bar(tmp_path, backend):
    result = pressure_diffusion_bar.run(nx=8, backend=backend, taus=(0.2, 0.5), implicit_steps_per_tau=200)
    # 8 cells: the O(dx) held-face boundary layer of the mesh; measured 1.8 % (tau 0.2) and 0.8 % (0.5)
    # for both backends; the 2 % is checked at 20 cells in test_vpn_bar.py
    assert np.all(result["max_error"] < 0.03)
    pressure_diffusion_bar.plot(result, tmp_path / "profile.png")
    assert (tmp_path / "profile.png").stat().st_size > 1000


def test_series_solution_limits():
    # t = 0: the initial pressure inside (Gibbs ringing aside, away from x = 0); t -> inf: the held pressure
    x = np.linspace(0.2, 1.0, 5) * 1e-2
    assert np.allclose(pressure_diffusion_bar.series_solution(x, 0.0, 1.0, 1e-2, 1e5, 2e5, terms=4000), 1e5, rtol=2e-3)
    assert np.allclose(pressure_diffusion_bar.series_solution(x, 1e3, 1.0, 1e-2, 1e5, 2e5), 2e5, rtol=1e-12)
