"""The published flux averages in one compiled pass (:func:`solvers.hydraulics.vpn.exchange.averaged_fluxes`)
against the numpy expressions they replace (``sum / t`` per phase and their sum, the former
``PoreExchange.publish``): the same division and sum per element, so bit for bit."""

import numpy as np

from solvers.hydraulics.vpn.exchange import averaged_fluxes


def test_averaged_fluxes_equal_the_numpy_divisions_and_sum():
    rng = np.random.default_rng(7)
    n = 5000
    liquid = rng.normal(size=n) * 10.0 ** rng.uniform(-20, -3, n)  # masses [kg] of either sign over many scales
    gas = rng.normal(size=n) * 10.0 ** rng.uniform(-20, -3, n)
    liquid[:50], gas[50:100] = 0.0, 0.0  # a phase that moved nothing through some channels
    t = 1.1523e-7  # [s], one DEM step
    a, b, total = averaged_fluxes(liquid, gas, t)
    assert np.array_equal(a, liquid / t) and np.array_equal(b, gas / t)
    assert np.array_equal(total, liquid / t + gas / t)
    assert not np.array_equal(total, (liquid + gas) / t)  # another rounding: the order is what is pinned
