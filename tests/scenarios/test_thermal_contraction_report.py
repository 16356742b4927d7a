"""The §4 report's crack opening (scenarios/thermal_contraction_bar.py ``crack_opening``) on a bar whose
motion is given in closed form.

A bar of length L between fixed ends, cut at z_c, each piece shrinking uniformly by the strain e towards
its own end: a sphere at z moves by -e z below the cut and by e (L - z) above it, so the pieces move
apart by e L at the cut, and the means over windows of width w on either side differ by
e L - e w (the -e z and e (L - z) slopes over each window's half width): the expected opening.
"""

import numpy as np
import pytest

from scenarios.thermal_contraction_bar import crack_opening

L, STRAIN, WIDTH = 0.05, 0.02, 0.003  # [m], [-], [m]
CUT = WIDTH + 203 * WIDTH / 20  # [m] 33.45 mm, on the function's grid of planes (width + k width / 20)


def test_the_opening_is_found_at_the_cut_with_its_size_and_time():
    rng = np.random.default_rng(3)
    z = np.sort(rng.uniform(0.0, L, 4000))
    x0 = np.column_stack([rng.uniform(0, 0.01, len(z)), rng.uniform(0, 0.01, len(z)), z])
    times = np.linspace(0.0, 1.0, 11)
    frames = []
    for t in times:  # the strain grows as t^2: half open at t = 0.707, first reached at the 0.8 frame
        x = x0.copy()
        e = STRAIN * t**2
        x[:, 2] += np.where(z < CUT, -e * z, e * (L - z))
        frames.append(x)
    box = np.array([[0.0, 0.0, 0.0], [0.01, 0.01, L]])
    got = crack_opening(np.array(frames), times, box, WIDTH)
    assert got["z"] == pytest.approx(CUT, abs=1e-9)  # the grid plane at the cut (round-off of the grid)
    assert got["from_end"] == pytest.approx(L - CUT, abs=1e-9)
    # e L - e w; 1% for the random sampling of the window means (~240 spheres each: ~0.1% measured scale)
    assert got["opening"] == pytest.approx(STRAIN * (L - WIDTH), rel=1e-2)
    assert got["time"] == pytest.approx(0.8, abs=1e-12)  # the first frame at half the final opening (exact grid)
