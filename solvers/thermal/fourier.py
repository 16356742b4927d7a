"""The analytical reference of the paper's §3: 1D cooling of a bar, Fourier series of eq. 11–12."""

from __future__ import annotations

import numpy as np


def bar_cooling_fourier_series(x, t, length, initial_temperature, boundary_temperature, diffusivity, n_terms: int = 2000):
    """Temperature [K] at positions ``x`` [m] (0 <= x <= L) and time ``t`` [s] of a bar of length
    ``length`` [m] initially at ``initial_temperature`` whose two ends are held at
    ``boundary_temperature`` (paper eq. 8–12, written for the excess temperature
    :math:`\\theta = T - T_b`, which obeys the homogeneous boundary conditions of eq. 11):

    .. math::

        T(x, t) = T_b + \\sum_{n=1}^{\\infty} D_n \\sin\\frac{n\\pi x}{L} e^{-\\alpha n^2\\pi^2 t / L^2},
        \\qquad D_n = \\frac{2}{L}\\int_0^L (T_0 - T_b) \\sin\\frac{n\\pi x}{L} dx
        = \\frac{4 (T_0 - T_b)}{n\\pi} \\; (n \\text{ odd}), \\; 0 \\; (n \\text{ even})

    ``diffusivity`` :math:`\\alpha` [m^2/s]. At t > 0 the terms decay like
    :math:`e^{-\\alpha n^2 \\pi^2 t/L^2}/n`, so ``n_terms`` odd terms are far more than enough.
    """
    x = np.asarray(x, dtype=np.float64)
    n = 2 * np.arange(n_terms)[:, None] + 1.0
    amplitude = 4.0 * (initial_temperature - boundary_temperature) / (np.pi * n)
    decay = np.exp(-diffusivity * (n * np.pi / length) ** 2 * t)
    series = np.sum(amplitude * decay * np.sin(n * np.pi * x.ravel()[None, :] / length), axis=0)
    return boundary_temperature + series.reshape(x.shape)
