"""Two rules of the coupler that no result of a converged run shows, each pinned by its definition.

* Aitken's first relaxation factor of a macro step (couplers/acceleration.py, after preCICE's
  AitkenAcceleration): :math:`\\omega_0 = \\mathrm{sign}(\\omega)\\,\\min(\\omega_{init}, |\\omega|)`
  with ω the factor the previous macro step ended with; the first update is then
  :math:`x + \\omega_0 (H(x) - x)`.
* The adaptive macro step (couplers/base.py ``advance``): after a step that needed retries, the
  next macro step starts from the step size that worked (it is not tried at the failed size again,
  and does not grow at once).
"""


import numpy as np
import pytest

from cosim.mesh import SharedMesh
from couplers import SequentialCoupler
from couplers.acceleration import AitkenAcceleration
from couplers.linear_toys import Fragile




@pytest.mark.parametrize("previous, first", [(0.9, 0.5), (0.2, 0.2), (-0.9, -0.5), (-0.2, -0.2)],
                         ids=["capped", "kept", "negative capped", "negative kept"])
def test_aitken_first_factor_of_a_macro_step(previous, first):
    aitken = AitkenAcceleration(relaxation=0.5)
    aitken.start({"aitken.omega": previous})
    x, h = np.array([1.0, 2.0, 3.0]), np.array([2.0, 0.0, 4.0])
    # the update is x + omega_0 r exactly (one multiply and one add per entry)
    np.testing.assert_array_equal(aitken.update(x, h, np.ones(3)), x + first * (h - x))
    state = {}
    aitken.finish(state)
    assert state["aitken.omega"] == first  # carried to the next macro step as it was used


def test_the_macro_step_after_a_retry_starts_from_the_step_that_worked():
    mesh = SharedMesh.structured_box([[0, 0, 0], [1, 1, 1]], (1, 1, 1), solid=False)
    fragile = Fragile(breaks_above=0.3)
    coupler = SequentialCoupler([fragile], dt=1.0, mesh=mesh, adaptive=True, dt_min=0.01, dt_max=1.0, growth=1.5)
    first = coupler.advance()
    assert (first.dt, first.retries) == (0.25, 2)  # 1.0 and 0.5 refused
    assert coupler.dt == 0.25  # the size that worked, not the nominal 1.0
    second = coupler.advance()
    assert (second.dt, second.retries) == (0.25, 0)  # taken at once, no refusal
    assert fragile.refusals == 2
    assert coupler.dt == 0.25 * 1.5  # grows after a success
